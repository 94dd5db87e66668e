"""Footpoint observation: the bottom-centre pixel of a tracked box is the image of the
object's ground point (paper Sec. 3.4, the back-projection, as a factor).

Variables: ``world_T_cam`` (``gtsam.Pose3``, optical axes: x right, y down, z forward) and
``world_p_obj`` (Point3 [m], the ground point beneath the object).  Measurement: ``uv`` (2,)
[px], 0-based OpenCV pixel coordinates (``Boxes.footpoints``), *undistorted* (``Cal3_S2`` has
no distortion: undistort with ``Camera.undistort_points`` first), and the intrinsics
``K = Cal3_S2(fx, fy, 0, cx, cy)`` in the same pixel coordinates.

Residual (2,) [px]::

    cam_p = R^T (world_p_obj − t) = (x, y, z),    r = [fx·x/z + s·y/z + cx, fy·y/z + cy] − uv

    ∂π/∂cam_p = (1/z) [[fx, s, −(fx·x + s·y)/z], [0, fy, −fy·y/z]]
    res_D_world_T_cam = ∂π/∂cam_p · [[cam_p]× | −I]     (right perturbation [ω; v])
    res_D_world_p_obj = ∂π/∂cam_p · Rᵀ

Built-in: ``GenericProjectionFactorCal3_S2`` (no ``body_P_sensor``: the pose *is* the optical
frame, gtsam's camera convention is OpenCV's — checked against numpy in the tests).  It is
built with ``throwCheirality=False``: a point at or behind the camera (z ≤ 0) then gives the
constant residual ``(2·fx, 2·fx)`` with zero Jacobians instead of a ``CheiralityException``
mid-optimisation; :func:`residual` mirrors that.  Near z = 0⁺ the residual is huge and
ill-conditioned (a property of projection, not a bug): the robust option bounds its pull.

Alone this factor fixes only the ray through the pixel; with :mod:`.point_on_plane` (the
object is on the ground plane) the ray's depth is fixed too, which is what lets one camera
localise the object in 3D.
"""

from __future__ import annotations

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array, skew

__all__ = ["calibration", "make_footpoint_factor", "residual"]


def calibration(fx: float, fy: float, cx: float, cy: float, skew_px: float = 0.0) -> gtsam.Cal3_S2:
    """``Cal3_S2`` from pinhole intrinsics [px] (0-based OpenCV principal point)."""
    if not (fx > 0.0 and fy > 0.0):
        raise ValueError(f"focal lengths must be > 0, got {fx}, {fy}")
    return gtsam.Cal3_S2(fx, fy, skew_px, cx, cy)


def residual(
    world_T_cam: gtsam.Pose3,
    world_p_obj: ArrayLike,
    uv: ArrayLike,
    K: gtsam.Cal3_S2,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array] | None]:
    """``r = π(K, world_T_cam⁻¹ · world_p_obj) − uv`` (2,) [px]; Jacobians (2, 6), (2, 3)."""
    R = world_T_cam.rotation().matrix()
    cam_p = R.T @ (np.asarray(world_p_obj, dtype=float) - np.asarray(world_T_cam.translation()))
    x, y, z = cam_p
    fx, fy, s = K.fx(), K.fy(), K.skew()
    if z <= 0.0:  # gtsam's throwCheirality=False behaviour
        r = np.array([2.0 * fx, 2.0 * fx])
        return r, ((np.zeros((2, 6)), np.zeros((2, 3))) if compute_jacobians else None)
    u, v = x / z, y / z
    r = np.array([fx * u + s * v + K.px(), fy * v + K.py()]) - np.asarray(uv, dtype=float)
    if not compute_jacobians:
        return r, None
    pi_D_camp = np.array([[fx, s, -(fx * u + s * v)], [0.0, fy, -fy * v]]) / z
    res_D_pose = np.hstack([pi_D_camp @ skew(cam_p), -pi_D_camp])
    res_D_point = pi_D_camp @ R.T
    return r, (res_D_pose, res_D_point)


def make_footpoint_factor(
    pose_key: int,
    point_key: int,
    uv: ArrayLike,
    K: gtsam.Cal3_S2,
    sigma_px: float | tuple[float, float] = 2.0,
    robust_k: float | None = None,
) -> gtsam.GenericProjectionFactorCal3_S2:
    """Built-in ``GenericProjectionFactorCal3_S2`` on (``world_T_cam``, ``world_p_obj``).

    ``sigma_px``: pixel sigma, or ``(σ_u, σ_v)`` (a box's bottom edge jitters more than its
    centre column).  ``robust_k``: Huber threshold (whitened units) or None.
    """
    uv_arr, noise = pixel_noise(uv, sigma_px, robust_k)
    return gtsam.GenericProjectionFactorCal3_S2(uv_arr, noise, pose_key, point_key, K, False, False)


def pixel_noise(
    uv: ArrayLike, sigma_px: float | tuple[float, float], robust_k: float | None
) -> tuple[Array, gtsam.noiseModel.Base]:
    """A footpoint pixel checked (finite, (2,)) and its noise model: diagonal ``sigma_px``
    [px] (or ``(σ_u, σ_v)``), Huber-robust at ``robust_k`` (whitened) unless None."""
    uv_arr = np.asarray(uv, dtype=float)
    if uv_arr.shape != (2,) or not np.all(np.isfinite(uv_arr)):
        raise ValueError(f"footpoint must be a finite (2,) pixel, got {uv_arr!r}")
    sig = np.broadcast_to(np.asarray(sigma_px, dtype=float), (2,)).copy()
    if not np.all(sig > 0.0):
        raise ValueError(f"pixel sigmas must be > 0, got {sig}")
    noise: gtsam.noiseModel.Base = gtsam.noiseModel.Diagonal.Sigmas(sig)
    if robust_k is not None:
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(robust_k), noise
        )
    return uv_arr, noise
