"""GPS position prior on the camera in the local ENU world: gtsam's ``GPSFactor``, robust.

Variable: ``world_T_cam`` (``gtsam.Pose3``).  Measurement: ``world_p_gps`` (3,) [m], the fix
converted to local ENU by the I/O layer (``eyesky.frames.geodetic_to_enu``; nothing here sees
degrees).  GPS is optional input: a flight without it simply has no such factors.

Residual (3,) [m]::

    r = world_T_cam.translation() − world_p_gps
    res_D_world_T_cam = [0₃ₓ₃ | R]      (right perturbation: δt_world = R · δv)

The antenna is taken to sit at the camera centre (lever arm ignored: well below GPS noise).
This is exactly gtsam's ``GPSFactor`` (its "navigation frame" is our world), so the built-in
is used.  GPS glitches (multipath, re-acquisition jumps of tens of metres) are handled by a
robust M-estimator on top of the Gaussian ``diag(σ_h, σ_h, σ_v)``: Huber by default (convex,
safe from a poor start), Cauchy on request (down-weights large outliers more), thresholds in
units of whitened residual.
"""

from __future__ import annotations

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array

__all__ = ["make_gps_factor", "residual"]

_ROBUST = {
    "huber": gtsam.noiseModel.mEstimator.Huber,
    "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
}


def residual(
    world_T_cam: gtsam.Pose3, world_p_gps: ArrayLike, compute_jacobians: bool = True
) -> tuple[Array, tuple[Array] | None]:
    """``r = t − world_p_gps`` (3,) [m]; Jacobian ``(res_D_world_T_cam (3, 6),)``."""
    r = np.asarray(world_T_cam.translation(), dtype=float) - np.asarray(world_p_gps, float)
    if not compute_jacobians:
        return r, None
    res_D_pose = np.zeros((3, 6))
    res_D_pose[:, 3:] = world_T_cam.rotation().matrix()
    return r, (res_D_pose,)


def make_gps_factor(
    pose_key: int,
    world_p_gps: ArrayLike,
    sigma_horizontal: float = 2.5,
    sigma_vertical: float = 5.0,
    robust: str | None = "huber",
    k: float = 1.345,
) -> gtsam.GPSFactor:
    """Built-in ``GPSFactor`` with noise ``diag(σ_h, σ_h, σ_v)`` [m] under an M-estimator.

    ``robust``: ``"huber"``, ``"cauchy"`` or None (plain Gaussian); ``k``: its threshold.
    """
    p = np.asarray(world_p_gps, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"GPS position must be a finite (3,) ENU vector, got {p!r}")
    if not (sigma_horizontal > 0.0 and sigma_vertical > 0.0):
        raise ValueError("GPS sigmas must be > 0")
    base = gtsam.noiseModel.Diagonal.Sigmas(
        np.array([sigma_horizontal, sigma_horizontal, sigma_vertical])
    )
    noise: gtsam.noiseModel.Base = base
    if robust is not None:
        if robust not in _ROBUST:
            raise ValueError(f"robust must be one of {sorted(_ROBUST)} or None, not {robust!r}")
        noise = gtsam.noiseModel.Robust.Create(_ROBUST[robust].Create(k), base)
    return gtsam.GPSFactor(pose_key, p, noise)
