"""Attitude through a compass frame: the yaw bias as a state (built-in BetweenFactorPose3)."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from eyesky.factors import attitude, compass
from eyesky.factors._testing import assert_jacobians, assert_matches_builtin, random_pose
from eyesky.frames import world_R_cam

NADIR = np.diag([1.0, -1.0, -1.0])
ST, SY = math.radians(0.5), math.radians(1.0)


def _values(C: gtsam.Pose3, T: gtsam.Pose3) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, C)
    v.insert(1, T)
    return v


def _random_compass(rng: np.random.Generator) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.3), rng.normal(size=3))


def test_a_logged_yaw_bias_is_the_compass_frame() -> None:
    """The log's yaw is the true yaw + b: world_R_cam_true = Rz(b) · compass_R_cam."""
    b = math.radians(2.3)
    for roll, pitch, yaw, mount_pitch in [(0.02, -0.05, 1.0, -0.7), (0.1, 0.03, -2.9, -1.5)]:
        true = world_R_cam(roll, pitch, yaw, 0.0, mount_pitch, 0.0)
        logged = world_R_cam(roll, pitch, yaw + b, 0.0, mount_pitch, 0.0)
        C = compass.compass_frame(b)
        np.testing.assert_allclose(C.rotation().matrix() @ logged, true, atol=1e-12)
        assert compass.yaw_bias_of(C) == pytest.approx(b, abs=1e-12)
        r, _ = compass.residual(C, gtsam.Pose3(gtsam.Rot3(true), np.zeros(3)), logged)
        np.testing.assert_allclose(r, 0.0, atol=1e-12)
        # without the compass frame, the bias is a heading (world up) error only
        r0, _ = attitude.residual(gtsam.Pose3(gtsam.Rot3(true), np.zeros(3)), logged)
        np.testing.assert_allclose(r0, [0.0, 0.0, b], atol=1e-9)


def test_zero_at_truth_and_identity_is_the_attitude_factor(rng: np.random.Generator) -> None:
    for _ in range(5):
        C, T = _random_compass(rng), random_pose(rng)
        Rm = C.rotation().between(T.rotation())
        np.testing.assert_allclose(compass.residual(C, T, Rm)[0], 0.0, atol=1e-12)
        f = compass.make_compass_attitude_factor(0, 1, Rm, ST, SY)
        assert isinstance(f, gtsam.BetweenFactorPose3)
        assert f.error(_values(C, T)) == pytest.approx(0.0, abs=1e-16)
        Rm2 = T.rotation().retract(rng.normal(size=3) * 0.2)
        r_att, _ = attitude.residual(T, Rm2)
        r_cmp, _ = compass.residual(gtsam.Pose3(), T, Rm2)
        np.testing.assert_allclose(r_cmp, r_att, atol=1e-12)


def test_jacobians(rng: np.random.Generator) -> None:
    cases = [
        (_random_compass(rng), random_pose(rng), gtsam.Rot3.Expmap(rng.normal(size=3)))
        for _ in range(12)
    ]
    pose = gtsam.Pose3(gtsam.Rot3(NADIR), np.array([1.0, 2.0, 40.0]))
    cases.append((compass.compass_frame(0.03), pose, gtsam.Rot3(NADIR)))  # near truth
    cases.append((gtsam.Pose3(), pose, gtsam.Rot3(NADIR)))  # exactly at truth: e = 0
    near_pi = gtsam.Rot3(gtsam.Rot3.Rz(math.pi - 0.02).matrix() @ NADIR)
    cases.append((gtsam.Pose3(), pose, near_pi))  # a heading error near ±π
    for C, T, Rm in cases:
        assert_jacobians(compass.residual, (C, T), (Rm,), atol=1e-5)


def test_agrees_with_builtin(rng: np.random.Generator) -> None:
    S = np.diag([1 / ST, 1 / ST, 1 / SY])
    for _ in range(10):
        C, T = _random_compass(rng), random_pose(rng)
        Rm = C.rotation().between(T.rotation()).retract(rng.normal(size=3) * 0.2)
        f = compass.make_compass_attitude_factor(0, 1, Rm, ST, SY)
        r, jac = compass.residual(C, T, Rm)
        assert_matches_builtin(f, _values(C, T), r, jac, S, atol=1e-8, up_to_rotation=True)
        A, _ = f.linearize(_values(C, T)).jacobian()
        assert np.all(A[:, 3:6] == 0.0) and np.all(A[:, 9:] == 0.0)  # no position information


def test_bias_is_recovered_when_headings_are_known() -> None:
    """Cameras whose true heading is known (here: tight priors) and a compass biased by b."""
    b = math.radians(-1.7)
    g = gtsam.NonlinearFactorGraph()
    init = gtsam.Values()
    g.add(compass.make_compass_prior(0, math.radians(10.0)))
    init.insert(0, gtsam.Pose3())
    for k in range(1, 6):
        true = gtsam.Rot3(gtsam.Rot3.Rz(0.5 * k).matrix() @ NADIR)
        logged = gtsam.Rot3.Rz(-b).compose(true)
        g.add(compass.make_compass_attitude_factor(0, k, logged, ST, SY))
        T = gtsam.Pose3(true, np.array([k, 0.0, 30.0]))
        g.add(gtsam.PriorFactorPose3(k, T, gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
        init.insert(k, T)
    est = gtsam.LevenbergMarquardtOptimizer(g, init).optimize()
    assert compass.yaw_bias_of(est.atPose3(0)) == pytest.approx(b, abs=1e-4)
    cov = gtsam.Marginals(g, est).marginalCovariance(0)
    assert cov[2, 2] == pytest.approx(SY**2 / 5, rel=0.05)  # five headings average


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        compass.make_compass_attitude_factor(0, 1, np.eye(3), 0.0, SY)
    with pytest.raises(ValueError):
        compass.make_compass_prior(0, 0.0)
