"""Object motion between consecutive object states: constant velocity, white acceleration.

Variables: ``world_p_k``, ``world_v_k``, ``world_p_k1``, ``world_v_k1`` — all Point3 values
(``values.insert(key, np.array([x, y, z]))``): ground-point position [m] and velocity [m/s]
in the ENU world at times ``t_k`` and ``t_k1 = t_k + dt``.

Residual (6,)::

    r = [ world_p_k1 − world_p_k − dt · world_v_k ;  world_v_k1 − world_v_k ]

    res_D_world_p_k = [−I; 0]   res_D_world_v_k = [−dt·I; −I]
    res_D_world_p_k1 = [I; 0]   res_D_world_v_k1 = [0; I]

Noise: white acceleration of power spectral density ``q = (q_e, q_n, q_u)`` [m²/s³] per axis
gives the exact discrete covariance (correlated, full)::

    Q(dt) = [[dt³/3 · diag(q), dt²/2 · diag(q)], [dt²/2 · diag(q), dt · diag(q)]]

Built-in: gtsam 4.3's ``WnoaMotionFactorPoint3`` ("white noise on acceleration") is exactly
this residual with exactly this ``Q(dt)`` (checked in the tests), as a C++ factor.  The residual
is linear in the variables, so its error ``½ rᵀ Q⁻¹ r`` is exact at any values, not only at a
linearisation point, and it works unchanged in LM, ISAM2 and the fixed-lag smoothers.

``Q(dt)`` has condition number ~ ``12/dt²``; below ~1 ms steps (``MIN_DT``) the whitening loses
digits, so states that close together should be merged, and ``dt`` must be > 0.
Vertical ``q_u`` is small: objects on the ground barely accelerate vertically (slopes only).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array

__all__ = ["MIN_DT", "Q_DEFAULTS", "make_motion_factor", "process_covariance", "q_for", "residual"]

MIN_DT = 1e-3  # [s]

# White-acceleration PSD (q_east, q_north, q_up) [m²/s³] per VisDrone category name.
# sqrt(q · 1 s) is the velocity change expected over one second: ~0.7 m/s for a walker,
# ~1.7 m/s for a car in traffic, ~1 m/s for a bus.
Q_DEFAULTS: dict[str, tuple[float, float, float]] = {
    "pedestrian": (0.5, 0.5, 0.01),
    "people": (0.5, 0.5, 0.01),
    "bicycle": (1.0, 1.0, 0.01),
    "motor": (2.0, 2.0, 0.01),
    "tricycle": (1.0, 1.0, 0.01),
    "awning-tricycle": (1.0, 1.0, 0.01),
    "car": (3.0, 3.0, 0.01),
    "van": (3.0, 3.0, 0.01),
    "truck": (1.5, 1.5, 0.01),
    "bus": (1.0, 1.0, 0.01),
    "default": (2.0, 2.0, 0.01),
}


def q_for(category: str) -> tuple[float, float, float]:
    """The default PSD for a category name, or ``Q_DEFAULTS["default"]`` for unknown ones."""
    return Q_DEFAULTS.get(category, Q_DEFAULTS["default"])


def _q_vector(q: float | ArrayLike) -> Array:
    qv = np.broadcast_to(np.asarray(q, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(qv)) or not np.all(qv > 0.0):
        raise ValueError(f"motion PSD q must be finite and > 0, got {qv}")
    return qv


def _check_dt(dt: float) -> float:
    if not (math.isfinite(dt) and dt >= MIN_DT * (1.0 - 1e-9)):
        raise ValueError(f"motion dt must be >= {MIN_DT} s, got {dt}")
    return float(dt)


def process_covariance(q: float | ArrayLike, dt: float) -> Array:
    """``Q(dt)`` (6, 6) [m², m²/s, m²/s²] for PSD ``q`` (scalar or (3,)) [m²/s³]."""
    qd = np.diag(_q_vector(q))
    dt = _check_dt(dt)
    return np.block([[dt**3 / 3.0 * qd, dt**2 / 2.0 * qd], [dt**2 / 2.0 * qd, dt * qd]])


def residual(
    world_p_k: ArrayLike,
    world_v_k: ArrayLike,
    world_p_k1: ArrayLike,
    world_v_k1: ArrayLike,
    dt: float,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array, Array, Array] | None]:
    """``r = [p₁ − p₀ − dt·v₀; v₁ − v₀]`` (6,); four (6, 3) Jacobians in argument order."""
    p0, v0, p1, v1 = (
        np.asarray(a, dtype=float) for a in (world_p_k, world_v_k, world_p_k1, world_v_k1)
    )
    r = np.concatenate([p1 - p0 - dt * v0, v1 - v0])
    if not compute_jacobians:
        return r, None
    I, Z = np.eye(3), np.zeros((3, 3))
    return r, (
        np.vstack([-I, Z]),
        np.vstack([-dt * I, -I]),
        np.vstack([I, Z]),
        np.vstack([Z, I]),
    )


def make_motion_factor(
    p_key_k: int,
    v_key_k: int,
    p_key_k1: int,
    v_key_k1: int,
    t_k: float,
    t_k1: float,
    q: float | ArrayLike,
) -> gtsam.WnoaMotionFactorPoint3:
    """Built-in ``WnoaMotionFactorPoint3`` between states at ``t_k`` and ``t_k1`` [s].

    ``q``: PSD [m²/s³], scalar or per axis (east, north, up); see :data:`Q_DEFAULTS`.
    """
    _check_dt(t_k1 - t_k)
    return gtsam.WnoaMotionFactorPoint3(
        gtsam.StateData(p_key_k, v_key_k, float(t_k)),
        gtsam.StateData(p_key_k1, v_key_k1, float(t_k1)),
        _q_vector(q),
    )
