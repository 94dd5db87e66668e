"""GPS velocity on the camera's motion between two keyframes: a world-frame displacement.

Variables: ``world_T_cam`` at keyframes a and b (``gtsam.Pose3``), ``dt = t_b − t_a`` [s].
Measurement: ``world_v`` (3,) [m/s] in the ENU world, one GPS velocity fix taken between the
two keyframes (the I/O layer has turned the log's NED cm/s or speed/course into ENU m/s).

Why it matters: VO measures the camera's motion in the *camera* frame; GPS velocity measures
it in the *world*.  Together they see the camera's heading, which the compass gets wrong by a
bias (:mod:`eyesky.factors.compass`); GPS positions alone see it only over long baselines and
through their slowly wandering error.

Residual (3,) [m/s], the mean velocity over [t_a, t_b] against the fix::

    r = (t_b − t_a) / dt − world_v
    res_D_world_T_cam_a = [0₃ₓ₃ | −R_a / dt],   res_D_world_T_cam_b = [0₃ₓ₃ | R_b / dt]

(right perturbation: ``δt_world = R · δv``).  The fix is instantaneous, the factor a mean: the
caller adds to the noise the velocity change between the fix time and the interval's middle
(an acceleration times their distance).  The antenna is taken to be at the camera (a lever
arm times the turn rate, ~cm/s, is ignored).  A missing vertical velocity (NaN) gets no weight.

gtsam has no built-in for a world-frame difference of two ``Pose3`` translations, so this is a
``CustomFactor`` (one per GPS fix, 5-10 Hz, not per object).
"""

from __future__ import annotations

import functools

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array

__all__ = ["make_gps_velocity_factor", "residual"]


def residual(
    world_T_cam_a: gtsam.Pose3,
    world_T_cam_b: gtsam.Pose3,
    dt: float,
    world_v: ArrayLike,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array] | None]:
    """``r = (t_b − t_a)/dt − world_v`` (3,) [m/s]; ``(res_D_a, res_D_b)`` (3, 6) each."""
    ta = np.asarray(world_T_cam_a.translation(), dtype=float)
    tb = np.asarray(world_T_cam_b.translation(), dtype=float)
    r = (tb - ta) / dt - np.nan_to_num(np.asarray(world_v, dtype=float))
    if not compute_jacobians:
        return r, None
    res_D_a = np.zeros((3, 6))
    res_D_b = np.zeros((3, 6))
    res_D_a[:, 3:] = -world_T_cam_a.rotation().matrix() / dt
    res_D_b[:, 3:] = world_T_cam_b.rotation().matrix() / dt
    return r, (res_D_a, res_D_b)


def _error(
    dt: float, world_v: Array, this: gtsam.CustomFactor, values: gtsam.Values, H: list | None
) -> Array:
    keys = this.keys()
    r, jac = residual(values.atPose3(keys[0]), values.atPose3(keys[1]), dt, world_v, H is not None)
    if H is not None and jac is not None:
        H[0], H[1] = jac
    return r


def make_gps_velocity_factor(
    pose_key_a: int,
    pose_key_b: int,
    dt: float,
    world_v: ArrayLike,
    sigma_horizontal: float = 0.1,
    sigma_vertical: float = 0.2,
    robust_k: float | None = None,
) -> gtsam.CustomFactor:
    """``CustomFactor``: the camera moved from ``pose_key_a`` to ``pose_key_b`` in ``dt`` [s] at
    ``world_v`` ± (``sigma_horizontal``, ``sigma_vertical``) [m/s]; with ``robust_k``, a Huber
    kernel at that many (whitened) sigmas.  ``world_v[2]`` NaN: no vertical weight."""
    v = np.asarray(world_v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v[:2])):
        raise ValueError(f"GPS velocity must be a (3,) ENU vector, finite east/north: {v!r}")
    if not (dt > 0.0 and sigma_horizontal > 0.0 and sigma_vertical > 0.0):
        raise ValueError(
            f"dt and sigmas must be > 0, got {dt}, {sigma_horizontal}, {sigma_vertical}"
        )
    w_up = 0.0 if np.isnan(v[2]) else 1.0 / sigma_vertical
    noise: gtsam.noiseModel.Base = gtsam.noiseModel.Gaussian.SqrtInformation(
        np.diag([1.0 / sigma_horizontal, 1.0 / sigma_horizontal, w_up]), False
    )
    if robust_k is not None:
        if not robust_k > 0:
            raise ValueError(f"robust_k must be > 0, got {robust_k}")
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(robust_k), noise
        )
    return gtsam.CustomFactor(
        noise, [pose_key_a, pose_key_b], functools.partial(_error, float(dt), v.copy())
    )
