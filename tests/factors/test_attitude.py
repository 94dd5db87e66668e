"""Attitude prior: world-axis residual (tilt, yaw), rank-3 PriorFactorPose3."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from eyesky.factors import attitude
from eyesky.factors._testing import assert_jacobians, assert_matches_builtin, random_pose

NADIR = np.diag([1.0, -1.0, -1.0])  # optical z down, x east: a nadir camera, yaw 0
ST, SY = math.radians(2.0), math.radians(20.0)


def _values(T: gtsam.Pose3) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, T)
    return v


def _rz(a: float) -> np.ndarray:
    return gtsam.Rot3.Rz(a).matrix()


def test_zero_at_truth_and_axes(rng: np.random.Generator) -> None:
    T = random_pose(rng)
    r, _ = attitude.residual(T, T.rotation())
    np.testing.assert_allclose(r, 0.0, atol=1e-12)
    f = attitude.make_attitude_factor(0, T.rotation(), ST, SY)
    assert isinstance(f, gtsam.PriorFactorPose3)
    assert f.error(_values(T)) == pytest.approx(0.0, abs=1e-18)
    # a heading error shows on the world up axis only, a tilt about east on axis 0 only,
    # whatever the camera's own orientation
    Rm = gtsam.Rot3(NADIR)
    yawed = gtsam.Pose3(gtsam.Rot3(_rz(0.1) @ NADIR), np.zeros(3))
    np.testing.assert_allclose(attitude.residual(yawed, Rm)[0], [0, 0, 0.1], atol=1e-12)
    tilted = gtsam.Pose3(gtsam.Rot3(gtsam.Rot3.Rx(0.02).matrix() @ NADIR), np.zeros(3))
    np.testing.assert_allclose(attitude.residual(tilted, Rm)[0], [0.02, 0, 0], atol=1e-12)


def test_yaw_wraps_at_pi() -> None:
    base = gtsam.Rot3.Ry(0.5).matrix()
    Rm = gtsam.Rot3(_rz(math.radians(179.0)) @ base)
    T = gtsam.Pose3(gtsam.Rot3(_rz(math.radians(-179.0)) @ base), np.zeros(3))
    np.testing.assert_allclose(attitude.residual(T, Rm)[0], [0, 0, math.radians(2.0)], atol=1e-9)


def test_jacobians(rng: np.random.Generator) -> None:
    cases = [(random_pose(rng), gtsam.Rot3.Expmap(rng.normal(size=3))) for _ in range(12)]
    pose = gtsam.Pose3(gtsam.Rot3(NADIR), np.array([1.0, 2.0, 40.0]))
    cases.append((pose, gtsam.Rot3(NADIR)))  # nadir, at truth
    cases.append((pose, gtsam.Rot3(_rz(math.pi - 0.02) @ NADIR)))  # yaw error near ±π
    for T, Rm in cases:
        assert_jacobians(attitude.residual, (T,), (Rm,), atol=1e-5)


def test_agrees_with_builtin(rng: np.random.Generator) -> None:
    for k in range(10):
        T = random_pose(rng)
        Rm = gtsam.Rot3(NADIR) if k == 0 else T.rotation().retract(rng.normal(size=3) * 0.3)
        f = attitude.make_attitude_factor(0, Rm, ST, SY)
        r, jac = attitude.residual(T, Rm)
        S = np.diag([1 / ST, 1 / ST, 1 / SY])
        assert_matches_builtin(f, _values(T), r, jac, S, atol=1e-8, up_to_rotation=True)
        A, _ = f.linearize(_values(T)).jacobian()
        assert np.all(A[:, 3:] == 0.0) and np.all(A[3:] == 0.0)  # no position information


def test_singular_noise_in_lm_isam2_marginals(rng: np.random.Generator) -> None:
    """The rank-3 noise works in gtsam's solvers; the marginal is anisotropic in world axes."""
    truth = gtsam.Pose3(gtsam.Rot3(gtsam.Rot3.Ry(-0.7).matrix() @ NADIR), np.array([1, 2, 30.0]))
    g = gtsam.NonlinearFactorGraph()
    g.add(attitude.make_attitude_factor(0, truth.rotation(), ST, SY))
    g.add(gtsam.GPSFactor(0, truth.translation(), gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    init = gtsam.Values()
    init.insert(0, truth.retract(rng.normal(size=6) * 0.2))
    est = gtsam.LevenbergMarquardtOptimizer(g, init).optimize()
    assert est.atPose3(0).equals(truth, 1e-6)
    params = gtsam.ISAM2Params()
    params.relinearizeSkip = 1
    params.setRelinearizeThreshold(1e-9)
    isam = gtsam.ISAM2(params)
    isam.update(g, init)
    for _ in range(4):
        isam.update()
    assert isam.calculateEstimate().atPose3(0).equals(truth, 1e-6)
    cov = gtsam.Marginals(g, est).marginalCovariance(0)[:3, :3]
    R = truth.rotation().matrix()
    np.testing.assert_allclose(R @ cov @ R.T, np.diag([ST**2, ST**2, SY**2]), atol=1e-9)


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        attitude.make_attitude_factor(0, np.eye(3), 0.0, SY)
    with pytest.raises(ValueError):
        attitude.make_attitude_factor(0, np.ones((3, 3)), ST, SY)
