"""Constant-velocity motion: the built-in WnoaMotionFactorPoint3 is our residual and Q(dt)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import motion
from eyesky.factors._testing import assert_jacobians, assert_matches_builtin

Q = (2.0, 3.0, 0.01)


def _values(*xs: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    for k, x in enumerate(xs):
        v.insert(k, np.asarray(x, dtype=float))
    return v


def test_zero_at_truth(rng: np.random.Generator) -> None:
    p0, v0, dt = rng.normal(size=3), rng.normal(size=3), 0.4
    r, _ = motion.residual(p0, v0, p0 + dt * v0, v0, dt)
    np.testing.assert_allclose(r, 0.0, atol=1e-15)
    f = motion.make_motion_factor(0, 1, 2, 3, 10.0, 10.0 + dt, Q)
    assert isinstance(f, gtsam.WnoaMotionFactorPoint3)
    assert f.error(_values(p0, v0, p0 + dt * v0, v0)) == pytest.approx(0.0, abs=1e-20)


def test_covariance_is_white_acceleration() -> None:
    dt = 0.5
    f = motion.make_motion_factor(0, 1, 2, 3, 0.0, dt, Q)
    C = motion.process_covariance(Q, dt)
    np.testing.assert_allclose(f.noiseModel().covariance(), C, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(C[0, 0], Q[0] * dt**3 / 3)
    np.testing.assert_allclose(C[1, 4], Q[1] * dt**2 / 2)
    np.testing.assert_allclose(C[5, 5], Q[2] * dt)


@pytest.mark.parametrize("dt", [motion.MIN_DT, 1 / 30, 0.5, 5.0])
def test_exact_at_arbitrary_values(rng: np.random.Generator, dt: float) -> None:
    """Linear residual: error = ½ rᵀ Q⁻¹ r anywhere, and linearize() is the exact system."""
    f = motion.make_motion_factor(0, 1, 2, 3, 1.0, 1.0 + dt, Q)
    Qinv = np.linalg.inv(motion.process_covariance(Q, dt))
    for _ in range(10):
        xs = [rng.normal(size=3) * 50 for _ in range(4)]
        r, jac = motion.residual(*xs, dt)
        np.testing.assert_allclose(f.unwhitenedError(_values(*xs)), r, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(f.error(_values(*xs)), 0.5 * r @ Qinv @ r, rtol=1e-7)
        assert_matches_builtin(f, _values(*xs), r, jac, f.noiseModel().R(), atol=1e-6)


def test_jacobians(rng: np.random.Generator) -> None:
    for dt in [motion.MIN_DT, *rng.uniform(0.01, 3.0, size=11)]:
        xs = tuple(rng.normal(size=3) * 10 for _ in range(4))
        assert_jacobians(motion.residual, xs, (float(dt),))


def _track(n: int, dt: float) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, np.ndarray]:
    """A car at constant velocity with noisy position fixes."""
    rng = np.random.default_rng(7)
    vel = np.array([8.0, -3.0, 0.0])
    g = gtsam.NonlinearFactorGraph()
    init = gtsam.Values()
    for k in range(n):
        truth = np.array([1.0, 2.0, 0.0]) + vel * k * dt
        g.add(
            gtsam.PriorFactorPoint3(
                2 * k, truth + rng.normal(size=3) * 0.3, gtsam.noiseModel.Isotropic.Sigma(3, 0.3)
            )
        )
        init.insert(2 * k, truth + 2.0)
        init.insert(2 * k + 1, np.zeros(3))
        if k:
            g.add(
                motion.make_motion_factor(
                    2 * k - 2,
                    2 * k - 1,
                    2 * k,
                    2 * k + 1,
                    (k - 1) * dt,
                    k * dt,
                    motion.q_for("car"),
                )
            )
    return g, init, vel


def test_in_lm_isam2_and_fixed_lag() -> None:
    n, dt = 30, 0.2
    g, init, vel = _track(n, dt)
    lm = gtsam.LevenbergMarquardtOptimizer(g, init).optimize()
    np.testing.assert_allclose(lm.atPoint3(2 * n - 1), vel, atol=0.5)
    isam = gtsam.ISAM2()
    isam.update(g, init)
    est = isam.calculateEstimate()  # linear: one update is the solution
    np.testing.assert_allclose(est.atPoint3(2 * n - 1), lm.atPoint3(2 * n - 1), atol=1e-6)
    smoother = gtsam.IncrementalFixedLagSmoother(1.0)
    for k in range(n):
        new_f = gtsam.NonlinearFactorGraph()
        new_v = gtsam.Values()
        stamps = {}
        for i in range(g.size()):
            fk = g.at(i)
            if max(fk.keys()) in (2 * k, 2 * k + 1) and max(fk.keys()) // 2 == k:
                new_f.add(fk)
        for key in (2 * k, 2 * k + 1):
            new_v.insert(key, init.atPoint3(key))
            stamps[key] = k * dt
        smoother.update(new_f, new_v, stamps)
    np.testing.assert_allclose(smoother.calculateEstimate().atPoint3(2 * n - 1), vel, atol=0.5)


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        motion.make_motion_factor(0, 1, 2, 3, 1.0, 1.0, Q)
    with pytest.raises(ValueError):
        motion.make_motion_factor(0, 1, 2, 3, 1.0, 2.0, (1.0, -1.0, 1.0))
    assert motion.q_for("no-such-class") == motion.Q_DEFAULTS["default"]
    assert set(motion.Q_DEFAULTS) >= {"pedestrian", "car", "bus"}
