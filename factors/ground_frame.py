"""The ground as a frame: plane observations from a camera, and objects standing on it.

Variable ``ground_T_world`` (``gtsam.Pose3``): a frame whose x-y plane is a local piece of the
ground and whose z axis is its up-normal.  Its in-plane position and heading are a gauge (no
measurement sees them): fix them with :func:`make_gauge_prior`.

Why a frame and not an ``OrientedPlane3``: objects must lie on the ground, and the point-on-plane
residual ``n·p + d`` has no gtsam built-in (a Python ``CustomFactor`` per object state costs
~18× a built-in and grows with the graph).  With a frame, "object on the ground" is two
built-ins per object state — :func:`make_on_ground_factors`:

- ``ReferenceFrameFactorPoint3Pose3(world_p_obj, ground_T_world, ground_p_obj)``:
  ``ground_p_obj = ground_T_world · world_p_obj`` (a change of variables, 3 rows);
- a rank-1 ``PriorFactorPoint3`` on ``ground_p_obj``: its z (height above the plane) is 0 ± σ.

Only the plane *observations* (one or a few per keyframe) need a custom factor, :func:`residual`:

Measurement (from the depth frontend, in the camera frame): the ground's up-normal ``cam_n``
(unit (3,)) and the camera's height above the plane along it, ``h`` [m].  With
``ground_T_cam = ground_T_world · world_T_cam`` (rotation ``R_C``, translation ``t_C``)::

    n̂ = R_Cᵀ e_z          (the ground normal seen from the camera)
    ĥ = e_zᵀ t_C          (camera height above the plane)
    r = [Bᵀ n̂ ;  ĥ − h]   (3,): B (3, 2) an orthonormal basis of the tangent plane at cam_n,
                            fixed at construction (no basis switching); [rad, rad, m]

Jacobians with gtsam's right perturbation ``C·Exp([ω; ν])``: ``∂n̂/∂ω = [n̂]×``, ``∂ĥ/∂ν = n̂ᵀ``
(``e_zᵀ R_C``), zero elsewhere; ``C = G·X`` gives ``∂C/∂G = Ad(X⁻¹)``, ``∂C/∂X = I``.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array

__all__ = [
    "make_gauge_prior",
    "make_ground_observation_factor",
    "make_on_ground_factors",
    "residual",
    "tangent_basis",
]


def _skew(v: Array) -> Array:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def tangent_basis(n: ArrayLike) -> Array:
    """(3, 2) orthonormal basis of the plane perpendicular to the unit vector ``n``."""
    n = np.asarray(n, dtype=float)
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(n, b1)
    return np.stack([b1, b2], axis=1)


def residual(
    world_T_cam: gtsam.Pose3,
    ground_T_world: gtsam.Pose3,
    cam_n: ArrayLike,
    height: float,
    basis: Array | None = None,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array] | None]:
    """Plane-observation residual (3,) and ``(res_D_world_T_cam, res_D_ground_T_world)`` (3, 6)."""
    B = tangent_basis(cam_n) if basis is None else basis
    C = ground_T_world.compose(world_T_cam)
    R_C = C.rotation().matrix()
    n_hat = R_C[2, :].copy()  # R_Cᵀ e_z
    h_hat = float(C.translation()[2])
    r = np.r_[B.T @ n_hat, h_hat - height]
    if not compute_jacobians:
        return r, None
    res_D_C = np.zeros((3, 6))
    res_D_C[:2, :3] = B.T @ _skew(n_hat)
    res_D_C[2, 3:] = n_hat
    res_D_X = res_D_C
    res_D_G = res_D_C @ world_T_cam.inverse().AdjointMap()
    return r, (res_D_X, res_D_G)


def _error(
    cam_n: Array, height: float, basis: Array, this: gtsam.CustomFactor, v: gtsam.Values, H: list
) -> Array:
    X = v.atPose3(this.keys()[0])
    G = v.atPose3(this.keys()[1])
    r, jac = residual(X, G, cam_n, height, basis, compute_jacobians=H is not None)
    if H is not None and jac is not None:
        H[0], H[1] = jac
    return r


def make_ground_observation_factor(
    pose_key: int,
    ground_key: int,
    cam_n: ArrayLike,
    height: float,
    covariance: ArrayLike | None = None,
    sigma_normal: float = 0.02,
    sigma_height: float = 0.1,
) -> gtsam.CustomFactor:
    """Custom factor: the camera ``pose_key`` sees ground frame ``ground_key`` as (cam_n, h).

    ``covariance``: (3, 3) of (normal tangent 1, tangent 2 [rad], height [m]) in the basis of
    :func:`tangent_basis` (cam_n); else isotropic ``sigma_normal`` [rad] and ``sigma_height`` [m].
    """
    n = np.asarray(cam_n, dtype=float)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
        raise ValueError(f"cam_n must be a finite non-zero 3-vector, got {cam_n!r}")
    n = n / np.linalg.norm(n)
    if covariance is not None:
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(covariance, dtype=float))
    else:
        if not (sigma_normal > 0 and sigma_height > 0):
            raise ValueError("ground observation sigmas must be > 0")
        noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([sigma_normal, sigma_normal, sigma_height])
        )
    basis = tangent_basis(n)
    return gtsam.CustomFactor(
        noise, [pose_key, ground_key], partial(_error, n, float(height), basis)
    )


def make_on_ground_factors(
    world_point_key: int, ground_key: int, ground_point_key: int, sigma_height: float = 0.05
) -> tuple[gtsam.ReferenceFrameFactorPoint3Pose3, gtsam.PriorFactorPoint3]:
    """Two built-ins putting ``world_p_obj`` on the ground frame's x-y plane (± sigma_height [m]).

    The ground-frame point ``ground_point_key`` is an extra Point3 variable; initialise it as
    ``ground_T_world.transformFrom(world_p_obj)``.
    """
    if not sigma_height > 0:
        raise ValueError(f"sigma_height must be > 0, got {sigma_height}")
    link = gtsam.ReferenceFrameFactorPoint3Pose3(
        world_point_key, ground_key, ground_point_key, gtsam.noiseModel.Isotropic.Sigma(3, 1e-2)
    )
    R = np.zeros((3, 3))
    R[2, 2] = 1.0 / sigma_height
    on_plane = gtsam.PriorFactorPoint3(
        ground_point_key, np.zeros(3), gtsam.noiseModel.Gaussian.SqrtInformation(R)
    )
    return link, on_plane


def make_gauge_prior(
    ground_key: int,
    ground_T_world: gtsam.Pose3,
    sigma_heading: float = 1.0,
    sigma_along: float = 10.0,
    sigma_tilt: float | None = None,
    sigma_height: float | None = None,
) -> gtsam.PriorFactorPose3:
    """Prior on the unobservable in-plane DOF of a ground frame (heading about world up [rad],
    position along the ground [m]); optionally also on its tilt [rad] and height [m] (the
    take-off ground: the barometer's zero is the ground there).

    Tangent order of the right perturbation of ``ground_T_world``: [ω (world axes); ν (world)].
    """
    d = np.zeros(6)
    d[2] = 1.0 / sigma_heading
    d[3] = d[4] = 1.0 / sigma_along
    if sigma_tilt is not None:
        d[0] = d[1] = 1.0 / sigma_tilt
    if sigma_height is not None:
        d[5] = 1.0 / sigma_height
    return gtsam.PriorFactorPose3(
        ground_key, ground_T_world, gtsam.noiseModel.Gaussian.SqrtInformation(np.diag(d))
    )
