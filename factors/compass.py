"""Attitude prior through a compass frame: the logged heading has a constant bias, a state.

Variables: ``world_T_compass`` (``gtsam.Pose3``, one for the flight; only its rotation means
anything) and ``world_T_cam`` (``gtsam.Pose3``).  Measurement: ``compass_R_cam`` (``gtsam.Rot3``
or (3, 3)), the camera orientation that the log's roll/pitch/yaw and the mount give
(:mod:`eyesky.factors.attitude`'s ``world_R_cam_meas``).

A magnetometer's heading is off by a bias that motors, steel and the local field set, constant
over minutes: the log's yaw is ``ψ_true + b``.  As a rotation, adding ``b`` to the (NED, Z-Y-X)
yaw rotates the attitude about world down by ``b``, i.e. about world up (ENU) by ``−b``::

    compass_R_cam = Rz(−b) · world_R_cam            so   world_R_compass = Rz(b)

The log's attitude is the camera's orientation in a *compass frame* turned by the bias.  This
module's factor ties each keyframe's attitude to that one frame, so the heading noise per
keyframe is the compass's white noise, and the bias is estimated from whatever else sees the
heading (VO with GPS velocity: :mod:`eyesky.factors.gps_velocity`).

Residual, about the compass frame's axes (≈ world east, north, up: it is a small yaw)::

    E = R_measᵀ · world_R_compassᵀ · world_R_cam,     e = Log(E)
    r = R_meas · e                                     (3,) [rad]: tilt (2), heading (1)

    res_D_world_T_cam     = [R_meas · J_r⁻¹(e)        | 0₃ₓ₃]   (right perturbation, [ω; v])
    res_D_world_T_compass = [−R_meas · J_r⁻¹(e) · Eᵀ · R_measᵀ | 0₃ₓ₃]

(the second from ``R_C·Exp(δ)`` -> ``E·Exp(−Eᵀ R_measᵀ δ)``).  With ``world_R_compass = I``
this is :func:`eyesky.factors.attitude.residual`.

Built-in: ``BetweenFactorPose3(world_T_compass, world_T_cam, Pose3(R_meas, 0))``, whose error
``Log(Z⁻¹ · C⁻¹ · X)`` has rotation part ``e``, with the attitude factor's rank-3 square-root
information (:func:`eyesky.factors.attitude.sqrt_information`): ``‖W e‖ = ‖diag(1/σ) r‖`` and
no weight on the translations of either pose.

The compass frame's translation and tilt are gauges no factor here sees: :func:`make_compass_prior`
pins them, and puts the prior on the bias (``σ_bias``, the spread of compass biases).
:func:`yaw_bias_of` reads the bias ``b`` [rad] back, in the log's sense (the logged yaw is the
true yaw plus ``b``).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array, as_rot3, so3_log_derivative
from .attitude import DEFAULT_SIGMA_TILT, sqrt_information

__all__ = [
    "compass_frame",
    "make_compass_attitude_factor",
    "make_compass_prior",
    "residual",
    "yaw_bias_of",
]

#: [rad] pins the compass frame's tilt: roll/pitch come from gravity, not the compass.
GAUGE_SIGMA_TILT = 1e-4
#: [m] pins the compass frame's translation, which nothing measures.
GAUGE_SIGMA_TRANS = 1.0


def residual(
    world_T_compass: gtsam.Pose3,
    world_T_cam: gtsam.Pose3,
    compass_R_cam_meas: gtsam.Rot3 | ArrayLike,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array] | None]:
    """``r = R_meas · Log(R_measᵀ R_Cᵀ R)`` (3,) [rad] about the compass axes.

    Returns ``(r, (res_D_world_T_compass (3, 6), res_D_world_T_cam (3, 6)))`` or ``(r, None)``.
    """
    Rm = as_rot3(compass_R_cam_meas)
    E = Rm.between(world_T_compass.rotation().between(world_T_cam.rotation()))
    e = np.asarray(gtsam.Rot3.Logmap(E), dtype=float)
    Rm_mat = Rm.matrix()
    r = Rm_mat @ e
    if not compute_jacobians:
        return r, None
    J = Rm_mat @ so3_log_derivative(e)
    res_D_cam = np.zeros((3, 6))
    res_D_cam[:, :3] = J
    res_D_compass = np.zeros((3, 6))
    res_D_compass[:, :3] = -J @ E.matrix().T @ Rm_mat.T
    return r, (res_D_compass, res_D_cam)


def compass_frame(yaw_bias: float = 0.0) -> gtsam.Pose3:
    """``world_T_compass`` for a compass whose logged yaw is the true yaw plus ``yaw_bias``
    [rad]: ``Rz(yaw_bias)`` about world up, at the origin."""
    return gtsam.Pose3(gtsam.Rot3.Rz(float(yaw_bias)), np.zeros(3))


def yaw_bias_of(world_T_compass: gtsam.Pose3) -> float:
    """The compass's yaw bias [rad] (logged yaw − true yaw), wrapped to (−π, π]."""
    R = world_T_compass.rotation().matrix()
    return float(math.atan2(R[1, 0], R[0, 0]))


def make_compass_attitude_factor(
    compass_key: int,
    pose_key: int,
    compass_R_cam_meas: gtsam.Rot3 | ArrayLike,
    sigma_tilt: float = DEFAULT_SIGMA_TILT,
    sigma_yaw: float = math.radians(1.0),
) -> gtsam.BetweenFactorPose3:
    """Built-in ``BetweenFactorPose3`` (compass frame -> camera) on the rotations only.

    ``sigma_tilt``: roll/pitch [rad]; ``sigma_yaw``: the compass's heading noise about its bias
    [rad] (white, not the bias: that is the compass frame's).
    """
    Rm = as_rot3(compass_R_cam_meas)
    W = sqrt_information(Rm, sigma_tilt, sigma_yaw)
    noise = gtsam.noiseModel.Gaussian.SqrtInformation(W, False)
    return gtsam.BetweenFactorPose3(compass_key, pose_key, gtsam.Pose3(Rm, np.zeros(3)), noise)


def make_compass_prior(
    compass_key: int,
    sigma_bias: float,
    yaw_bias: float = 0.0,
    sigma_tilt: float = GAUGE_SIGMA_TILT,
    sigma_trans: float = GAUGE_SIGMA_TRANS,
) -> gtsam.PriorFactorPose3:
    """``PriorFactorPose3`` on ``world_T_compass``: the bias ``yaw_bias ± sigma_bias`` [rad]
    (about the frame's own z, world up), its tilt and translation pinned (gauges)."""
    if not (sigma_bias > 0.0 and sigma_tilt > 0.0 and sigma_trans > 0.0):
        raise ValueError(f"compass prior sigmas must be > 0, got {sigma_bias}, {sigma_tilt}")
    sig = np.array([sigma_tilt, sigma_tilt, sigma_bias, sigma_trans, sigma_trans, sigma_trans])
    return gtsam.PriorFactorPose3(
        compass_key, compass_frame(yaw_bias), gtsam.noiseModel.Diagonal.Sigmas(sig)
    )
