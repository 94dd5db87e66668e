"""Ground-plane observation from the depth frontend: gtsam's ``OrientedPlane3Factor``.

Variables: ``world_T_cam`` (``gtsam.Pose3``) and the ground plane ``world_plane``
(``gtsam.OrientedPlane3``).  Measurement: ``cam_plane``, the plane the depth frontend fitted,
in the camera optical frame, as an ``OrientedPlane3`` or coefficients ``(a, b, c, d)``.

Plane convention (gtsam's): ``n · x + d = 0`` with unit normal ``n``.  Orient the ground's
normal *up*, towards the camera: then ``world_plane ≈ (0, 0, 1, −ground_z)`` and the measured
``cam_plane`` has ``d > 0`` equal to the camera's height above the ground [m].  A plane with the
opposite orientation is a different ``OrientedPlane3`` (the error is then ~2 rad).

Prediction, the world plane seen from the camera (``OrientedPlane3.transform``)::

    n_c = Rᵀ n_w,      d_c = d_w + n_w · t          (R, t of world_T_cam)

Residual (3,), ``predicted.errorVector(measured)`` as the built-in computes it::

    r = [ B(n_c)ᵀ n_meas ;  d_c − d_meas ]          [~rad, ~rad, m]

with ``B(n)`` gtsam's Unit3 tangent basis.  Jacobians (right perturbations; the plane's
tangent is ``(ξ₀, ξ₁)`` on its normal, ``n_w ≈ n_w + B(n_w) ξ``, and ``ξ₂`` on ``d``)::

    ∂r_i/∂n_c = n_measᵀ ∂b_i/∂n_c,   ∂n_c/∂ω = [n_c]×,    ∂d_c/∂v = n_cᵀ
    ∂n_c/∂ξ₀₁ = Rᵀ B(n_w),   ∂d_c/∂ξ₀₁ = tᵀ B(n_w),   ∂d_c/∂ξ₂ = 1

Pitfalls of the built-in, kept here so the residual agrees with it: the normal error lives in
the basis of the *predicted* normal, and that basis jumps where the smallest component of
``n_c`` changes axis, so the two normal components rotate (their norm does not): give the
normal an isotropic sigma (this constructor only allows that).  gtsam differentiates
``errorVector`` numerically, so the built-in Jacobians agree with these to ~1e-6.
"""

from __future__ import annotations

from typing import cast

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array, as_plane, skew, unit3_basis

__all__ = ["make_plane_factor", "residual"]


def residual(
    world_T_cam: gtsam.Pose3,
    world_plane: gtsam.OrientedPlane3,
    cam_plane: gtsam.OrientedPlane3 | ArrayLike,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array] | None]:
    """``r = [B(n_c)ᵀ n_meas; d_c − d_meas]`` (3,); Jacobians (3, 6) and (3, 3)."""
    meas = as_plane(cam_plane)
    m = np.asarray(meas.normal().point3(), dtype=float)
    R = world_T_cam.rotation().matrix()
    t = np.asarray(world_T_cam.translation(), dtype=float)
    n_w = np.asarray(world_plane.normal().point3(), dtype=float)
    n_c = R.T @ n_w
    d_c = world_plane.distance() + float(n_w @ t)
    B_c, dB = unit3_basis(n_c, jacobian=compute_jacobians)
    r = np.array([B_c[:, 0] @ m, B_c[:, 1] @ m, d_c - meas.distance()])
    if not compute_jacobians:
        return r, None
    dB = cast(Array, dB)
    r_D_nc = np.stack([m @ dB[0], m @ dB[1]])  # (2, 3)
    B_w, _ = unit3_basis(n_w)
    res_D_pose = np.zeros((3, 6))
    res_D_pose[:2, :3] = r_D_nc @ skew(n_c)
    res_D_pose[2, 3:] = n_c
    res_D_plane = np.zeros((3, 3))
    res_D_plane[:2, :2] = r_D_nc @ R.T @ B_w
    res_D_plane[2, :2] = t @ B_w
    res_D_plane[2, 2] = 1.0
    return r, (res_D_pose, res_D_plane)


def make_plane_factor(
    pose_key: int,
    plane_key: int,
    cam_plane: gtsam.OrientedPlane3 | ArrayLike,
    sigma_normal: float,
    sigma_distance: float,
) -> gtsam.OrientedPlane3Factor:
    """Built-in ``OrientedPlane3Factor``: normal ± ``sigma_normal`` [rad], offset ± [m]."""
    if not (sigma_normal > 0.0 and sigma_distance > 0.0):
        raise ValueError("plane sigmas must be > 0")
    meas = as_plane(cam_plane)
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_normal, sigma_normal, sigma_distance]))
    return gtsam.OrientedPlane3Factor(meas.planeCoefficients(), noise, pose_key, plane_key)
