"""Attitude prior on the camera from the logged roll/pitch/yaw and the gimbal mount.

Variable: ``world_T_cam`` (``gtsam.Pose3``).  Measurement: ``world_R_cam`` (``gtsam.Rot3`` or
(3, 3)), the camera orientation the flight log and the mount give, e.g. from
``eyesky.frames.world_R_cam(roll, pitch, yaw, mount_roll, mount_pitch, mount_yaw, mode)``
(this package stays free of eyesky imports, so the caller does that composition).

Roll and pitch come from the autopilot's gravity-referenced filter and are good to a degree or
two; yaw comes from a compass, which motors, steel and power lines bend by tens of degrees.
So the residual is taken about the *world* axes, where one axis is up::

    r = Log(world_R_cam · world_R_cam_meas⁻¹)      (3,) [rad], about world east, north, up

``r[0:2]`` is the tilt error, ``r[2]`` the heading (yaw) error, weighted ``1/sigma_tilt`` and
``1/sigma_yaw``.  ``r`` is the meas-frame residual rotated into the world:
``r = R_meas · Log(R_measᵀ R)`` (``R Rmᵀ = Rm (Rmᵀ R) Rmᵀ``), so

    res_D_world_T_cam = [R_meas · J_r⁻¹(Log(R_measᵀ R)) | 0₃ₓ₃]   (right perturbation, [ω; v])

The tilt/yaw split holds to second order: a yaw error ψ scales the tilt components by about
``(ψ/2)·cot(ψ/2)`` (0.98 at 30°), which the isotropic tilt noise does not care about in
direction.  The residual is a rotation log, so yaw wraps at ±π by construction.

Built-in: a ``PriorFactorPose3`` at ``Pose3(world_R_cam_meas, 0)``, whose error is
``Log(prior⁻¹ · T)`` with rotation part ``Log(R_measᵀ R)`` (gtsam 4.3 gives it the exact
Jacobian).  Its noise model is the rank-3 square-root information

    W = [[U, 0], [0, 0]],   Q·U = diag(1/σ_tilt, 1/σ_tilt, 1/σ_yaw) · R_meas   (QR)

so ``‖W e‖ = ‖diag(1/σ) · r‖`` (the whitened error is that vector rotated by ``Qᵀ``) and the
translation rows are exactly zero: no fake position information.  gtsam's LM, ISAM2 and
Marginals accept the singular W (tested).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array, as_rot3, so3_log_derivative

__all__ = ["DEFAULT_SIGMA_TILT", "DEFAULT_SIGMA_YAW", "make_attitude_factor", "residual"]

DEFAULT_SIGMA_TILT = math.radians(2.0)  # [rad] logged roll/pitch + gimbal
DEFAULT_SIGMA_YAW = math.radians(15.0)  # [rad] compass heading: weak on purpose


def residual(
    world_T_cam: gtsam.Pose3,
    world_R_cam_meas: gtsam.Rot3 | ArrayLike,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array] | None]:
    """``r = Log(R · R_measᵀ)`` (3,) [rad] about world (east, north, up).

    Returns ``(r, (res_D_world_T_cam (3, 6),))`` or ``(r, None)``.
    """
    Rm = as_rot3(world_R_cam_meas)
    r_cam = np.asarray(gtsam.Rot3.Logmap(Rm.between(world_T_cam.rotation())), dtype=float)
    Rm_mat = Rm.matrix()
    r = Rm_mat @ r_cam
    if not compute_jacobians:
        return r, None
    res_D_pose = np.zeros((3, 6))
    res_D_pose[:, :3] = Rm_mat @ so3_log_derivative(r_cam)
    return r, (res_D_pose,)


def sqrt_information(
    world_R_cam_meas: gtsam.Rot3 | ArrayLike, sigma_tilt: float, sigma_yaw: float
) -> Array:
    """The rank-3 (6, 6) square-root information of the attitude prior (module docstring)."""
    if not (sigma_tilt > 0.0 and sigma_yaw > 0.0):
        raise ValueError(f"attitude sigmas must be > 0, got {sigma_tilt}, {sigma_yaw}")
    A = np.diag([1.0 / sigma_tilt, 1.0 / sigma_tilt, 1.0 / sigma_yaw]) @ (
        as_rot3(world_R_cam_meas).matrix()
    )
    # gtsam documents (and unwhitens with) an upper-triangular R: A = Q·U, keep U (same
    # error, whitened error rotated by Qᵀ), signs fixed so that diag(U) > 0.
    U = np.linalg.qr(A, mode="r")
    U = np.diag(np.sign(np.diag(U))) @ U
    W = np.zeros((6, 6))
    W[:3, :3] = U
    return W


def make_attitude_factor(
    pose_key: int,
    world_R_cam_meas: gtsam.Rot3 | ArrayLike,
    sigma_tilt: float = DEFAULT_SIGMA_TILT,
    sigma_yaw: float = DEFAULT_SIGMA_YAW,
) -> gtsam.PriorFactorPose3:
    """Built-in ``PriorFactorPose3`` constraining only the rotation of ``world_T_cam``.

    ``sigma_tilt``: roll/pitch (about world east/north) [rad]; ``sigma_yaw``: heading [rad].
    """
    Rm = as_rot3(world_R_cam_meas)
    W = sqrt_information(Rm, sigma_tilt, sigma_yaw)
    noise = gtsam.noiseModel.Gaussian.SqrtInformation(W, False)
    return gtsam.PriorFactorPose3(pose_key, gtsam.Pose3(Rm, np.zeros(3)), noise)
