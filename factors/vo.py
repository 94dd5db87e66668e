"""Visual-odometry relative pose between two camera keyframes: gtsam's ``BetweenFactorPose3``.

Variables: ``world_T_cam_i``, ``world_T_cam_j`` (``gtsam.Pose3``; rotation maps optical-frame
vectors to the ENU world, translation is the camera centre in world [m]).
Measurement: ``cami_T_camj`` (``gtsam.Pose3``), the pose of keyframe j in keyframe i's
optical frame, as the VO frontend reports it, with its 6×6 covariance.

Residual (6,), the tangent of the measurement-to-prediction error::

    E = cami_T_camj⁻¹ · world_T_cam_i⁻¹ · world_T_cam_j,     r = Log(E)   [rad; m]

in gtsam's ``[ω; v]`` order, expressed in camera j's frame (the right tangent at the
measurement): the covariance must be given in the same order and frame.

Jacobians (right perturbations ``T · Exp(ξ)``)::

    res_D_world_T_cam_j =  J_r⁻¹(r)
    res_D_world_T_cam_i = −J_r⁻¹(r) · Ad(world_T_cam_j⁻¹ · world_T_cam_i)

with ``J_r⁻¹`` the SE(3) inverse right Jacobian.  gtsam 4.3's ``BetweenFactorPose3`` has the
same exact Jacobians (checked in the tests), so the built-in is used as is.

A monocular VO's translation is up to scale; a frontend that cannot fix the scale should
give the translation a large variance rather than a made-up value.  ``robust_k`` wraps the
noise in a Huber M-estimator (units of whitened residual) for VO failures.
"""

from __future__ import annotations

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array, se3_log_derivative

__all__ = ["make_vo_factor", "residual"]


def residual(
    world_T_cam_i: gtsam.Pose3,
    world_T_cam_j: gtsam.Pose3,
    cami_T_camj: gtsam.Pose3,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array] | None]:
    """``r = Log(cami_T_camj⁻¹ · world_T_cam_i⁻¹ · world_T_cam_j)`` (6,) [rad, m].

    Returns ``(r, (res_D_world_T_cam_i, res_D_world_T_cam_j))`` (each 6×6), or ``(r, None)``.
    """
    camj_meas_T_camj = cami_T_camj.between(world_T_cam_i.between(world_T_cam_j))
    r = np.asarray(gtsam.Pose3.Logmap(camj_meas_T_camj), dtype=float)
    if not compute_jacobians:
        return r, None
    Jl = se3_log_derivative(r)
    res_D_j = Jl
    res_D_i = -Jl @ world_T_cam_j.between(world_T_cam_i).AdjointMap()
    return r, (res_D_i, res_D_j)


def make_vo_factor(
    key_i: int,
    key_j: int,
    cami_T_camj: gtsam.Pose3,
    covariance: ArrayLike,
    robust_k: float | None = None,
) -> gtsam.BetweenFactorPose3:
    """Built-in ``BetweenFactorPose3`` on two ``world_T_cam`` keys.

    ``covariance``: (6, 6) in ``[rot (rad²); trans (m²)]`` order, tangent at the measurement
    (camera j's frame); symmetric positive definite.  ``robust_k``: Huber threshold or None.
    """
    cov = np.asarray(covariance, dtype=float)
    if cov.shape != (6, 6) or not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-15):
        raise ValueError(f"VO covariance must be a symmetric (6, 6) matrix, got {cov.shape}")
    if not np.all(np.isfinite(cov)) or np.linalg.eigvalsh(cov).min() <= 0.0:
        raise ValueError("VO covariance must be finite and positive definite")
    noise: gtsam.noiseModel.Base = gtsam.noiseModel.Gaussian.Covariance(cov)
    if robust_k is not None:
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(robust_k), noise
        )
    return gtsam.BetweenFactorPose3(key_i, key_j, cami_T_camj, noise)
