"""An object's ground point lies on the ground plane: the one custom factor of this package.

Variables: ``world_p_obj`` (Point3 [m], the point on the ground beneath the object's centre,
FORMATS.md) and ``world_plane`` (``gtsam.OrientedPlane3``, ``n · x + d = 0``, see
:mod:`.plane`).

Residual (1,) [m], the signed distance of the point from the plane::

    r = n_w · world_p_obj + d_w
    res_D_world_p_obj   = n_wᵀ                         (1, 3)
    res_D_world_plane   = [world_p_objᵀ B(n_w) | 1]    (1, 3)  (plane tangent: normal ξ₀₁, d ξ₂)

With the footpoint projection (:mod:`.footpoint`) this is the paper's back-projection
(Sec. 3.4) as factors: the pixel fixes the ray, the plane fixes where on the ray.

Why custom: gtsam has no point-to-``OrientedPlane3`` factor, and the constraint is bilinear in
(normal, point), so no exact linear or built-in rewrite exists without changing the variables
(e.g. objects as ``Pose3`` so that ``OrientedPlane3Factor``'s distance row applies).  It is
cheap (a 1-D residual, a few flops) but it is a Python callback: inside gtsam's own optimisers
each call receives a copy of the optimiser's whole ``Values``, so its cost grows with the
graph.  Keep it to one per object *state* (not per observation), and prefer
:func:`make_linear_point_on_plane_factor` — the same residual linearised once, a
``LinearContainerFactor`` that gtsam evaluates in C++ — wherever the plane is already well
estimated; re-make it when the plane estimate moves (its error is second order in the plane
and point changes, ≈ ‖δn‖·‖δp‖ [m]).
"""

from __future__ import annotations

from typing import cast

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array

__all__ = ["make_linear_point_on_plane_factor", "make_point_on_plane_factor", "residual"]


def residual(
    world_p_obj: ArrayLike, world_plane: gtsam.OrientedPlane3, compute_jacobians: bool = True
) -> tuple[Array, tuple[Array, Array] | None]:
    """``r = n_w · p + d_w`` (1,) [m]; Jacobians ``(res_D_world_p_obj, res_D_world_plane)``."""
    p = np.asarray(world_p_obj, dtype=float)
    normal = world_plane.normal()
    n = normal.point3()
    r = np.array([n @ p + world_plane.distance()])
    if not compute_jacobians:
        return r, None
    B = normal.basis()  # gtsam's own (C++) basis: the same as _geometry.unit3_basis, cheaper
    res_D_plane = np.array([[p @ B[:, 0], p @ B[:, 1], 1.0]])
    return r, (n.reshape(1, 3), res_D_plane)


def _error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[Array] | None) -> Array:
    keys = this.keys()
    r, jac = residual(
        values.atPoint3(keys[0]), values.atOrientedPlane3(keys[1]), compute_jacobians=H is not None
    )
    if H is not None and jac is not None:
        H[0], H[1] = jac
    return r


def _noise(sigma: float) -> gtsam.noiseModel.Base:
    if not sigma > 0.0:
        raise ValueError(f"point-on-plane sigma must be > 0, got {sigma}")
    return gtsam.noiseModel.Isotropic.Sigma(1, sigma)


def make_point_on_plane_factor(
    point_key: int, plane_key: int, sigma: float = 0.2
) -> gtsam.CustomFactor:
    """Custom factor ``n · p + d = 0 ± sigma`` [m] on a Point3 key and an OrientedPlane3 key.

    ``sigma`` is how far off the plane a ground point may be: the ground is not flat (kerbs,
    cambered roads) and the box bottom is not exactly the contact point.
    """
    return gtsam.CustomFactor(_noise(sigma), [point_key, plane_key], _error)


def make_linear_point_on_plane_factor(
    point_key: int, plane_key: int, values: gtsam.Values, sigma: float = 0.2
) -> gtsam.LinearContainerFactor:
    """The residual linearised at ``values`` (which must hold both keys), as a C++ factor.

    ``LinearContainerFactor`` evaluates ``½‖(J·Local(x₀, x) + r₀)/σ‖²``: exact at ``x₀`` and to
    first order around it.
    """
    r, jac = residual(values.atPoint3(point_key), values.atOrientedPlane3(plane_key))
    J_p, J_plane = cast(tuple[Array, Array], jac)
    s = 1.0 / _noise(sigma).sigmas()[0]
    unit = gtsam.noiseModel.Unit.Create(1)
    jf = gtsam.JacobianFactor(point_key, s * J_p, plane_key, s * J_plane, -s * r, unit)
    lin = gtsam.Values()
    lin.insert(point_key, values.atPoint3(point_key))
    lin.insert(plane_key, values.atOrientedPlane3(plane_key))
    return gtsam.LinearContainerFactor(jf, lin)
