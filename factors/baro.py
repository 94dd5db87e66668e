"""Barometer height of the camera, with a slowly drifting bias: gtsam's ``BarometricFactor``.

Variables: ``world_T_cam`` (``gtsam.Pose3``) and the barometer bias ``b`` [m], a ``double``
key (``values.insert(key, 0.0)``; its priors and random walk are ``PriorFactorDouble`` and
``BetweenFactorDouble``, made by :func:`make_bias_prior` and :func:`make_bias_walk`).
Measurement: ``h`` [m], the barometric height above the barometer's zero (world z = 0, the
ground at take-off, FORMATS.md), converted from pressure by the I/O layer.

Residual (1,) [m]::

    r = z + b − h,       z = world_T_cam.translation().z   (world ENU up)

    res_D_world_T_cam = [0 0 0 | R[2, :]]   (right perturbation: δt_world = R · δv)
    res_D_bias        = [1]

The barometer is taken to sit at the camera centre (a lever arm of a few cm is far below the
barometer's noise).

Why the built-in: gtsam's ``BarometricFactor(pose_key, bias_key, pressure_kPa, noise)`` has
exactly this residual, ``z − heightOut(p) + b``, with ``heightOut`` its fixed standard-
atmosphere formula ``(( p / 101.29)^(1/5.256) · 288.08 − 273.1 − 15.04) / −0.00649``.  We hand it
the pressure that this formula maps back to our height, :func:`pressure_kpa_for_height`
(the round trip is exact to ~1e-9 m), so the reference pressure and weather offset never
enter: they are the I/O layer's and the bias's business.  It is a C++ factor, so it costs what
a built-in costs (no Python callback).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from ._geometry import Array

__all__ = [
    "make_baro_factor",
    "make_bias_prior",
    "make_bias_walk",
    "pressure_kpa_for_height",
    "residual",
]


def pressure_kpa_for_height(height: float) -> float:
    """The pressure [kPa] that ``BarometricFactor.heightOut`` turns into ``height`` [m]."""
    return 101.29 * ((height * -0.00649 + 273.1 + 15.04) / 288.08) ** 5.256


def residual(
    world_T_cam: gtsam.Pose3, bias: float, height: float, compute_jacobians: bool = True
) -> tuple[Array, tuple[Array, Array] | None]:
    """``r = z + b − h`` (1,) [m]; Jacobians ``(res_D_world_T_cam (1, 6), res_D_bias (1, 1))``."""
    r = np.array(
        [world_T_cam.translation()[2] + np.asarray(bias, dtype=float).item() - float(height)]
    )
    if not compute_jacobians:
        return r, None
    res_D_pose = np.zeros((1, 6))
    res_D_pose[0, 3:] = world_T_cam.rotation().matrix()[2, :]
    return r, (res_D_pose, np.ones((1, 1)))


def make_baro_factor(
    pose_key: int, bias_key: int, height: float, sigma: float
) -> gtsam.BarometricFactor:
    """Built-in ``BarometricFactor``: camera height ``height`` [m] ± ``sigma`` [m], with bias."""
    if not (math.isfinite(height) and math.isfinite(sigma) and sigma > 0.0):
        raise ValueError(f"baro height and sigma must be finite, sigma > 0: {height}, {sigma}")
    noise = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
    return gtsam.BarometricFactor(pose_key, bias_key, pressure_kpa_for_height(height), noise)


def make_bias_prior(bias_key: int, sigma: float, bias: float = 0.0) -> gtsam.PriorFactorDouble:
    """``PriorFactorDouble`` on the bias [m]: zero at take-off, ± ``sigma`` [m]."""
    if not sigma > 0.0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    return gtsam.PriorFactorDouble(
        bias_key, float(bias), gtsam.noiseModel.Isotropic.Sigma(1, sigma)
    )


def make_bias_walk(
    bias_key_i: int, bias_key_j: int, dt: float, sigma_rate: float
) -> gtsam.BetweenFactorDouble:
    """Random walk ``b_j − b_i ~ N(0, sigma_rate² · dt)`` (``sigma_rate`` [m/√s], ``dt`` [s])."""
    if not (dt > 0.0 and sigma_rate > 0.0):
        raise ValueError(f"dt and sigma_rate must be > 0, got {dt}, {sigma_rate}")
    noise = gtsam.noiseModel.Isotropic.Sigma(1, sigma_rate * math.sqrt(dt))
    return gtsam.BetweenFactorDouble(bias_key_i, bias_key_j, 0.0, noise)
