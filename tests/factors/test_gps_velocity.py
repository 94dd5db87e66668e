"""GPS velocity between two keyframes: world-frame displacement over dt (CustomFactor)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import gps_velocity
from eyesky.factors._testing import assert_jacobians, random_pose


def _values(a: gtsam.Pose3, b: gtsam.Pose3) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, a)
    v.insert(1, b)
    return v


def test_zero_at_truth(rng: np.random.Generator) -> None:
    a = random_pose(rng)
    v = rng.normal(size=3) * 4.0
    dt = 0.1
    b = gtsam.Pose3(random_pose(rng).rotation(), a.translation() + v * dt)
    np.testing.assert_allclose(gps_velocity.residual(a, b, dt, v)[0], 0.0, atol=1e-12)
    f = gps_velocity.make_gps_velocity_factor(0, 1, dt, v)
    assert f.error(_values(a, b)) == pytest.approx(0.0, abs=1e-18)


def test_jacobians(rng: np.random.Generator) -> None:
    for _ in range(12):
        a, b = random_pose(rng), random_pose(rng)
        dt = float(rng.uniform(0.02, 1.0))
        assert_jacobians(gps_velocity.residual, (a, b), (dt, rng.normal(size=3) * 5.0))
    a = gtsam.Pose3(gtsam.Rot3(np.diag([1.0, -1.0, -1.0])), np.zeros(3))
    assert_jacobians(gps_velocity.residual, (a, a), (0.1, np.zeros(3)))  # hovering, nadir


def test_factor_whitens_and_linearises_as_the_residual(rng: np.random.Generator) -> None:
    for up in (1.5, np.nan):
        a, b = random_pose(rng), random_pose(rng)
        v = np.array([2.0, -1.0, up])
        f = gps_velocity.make_gps_velocity_factor(0, 1, 0.2, v, 0.1, 0.4)
        r, (Ja, Jb) = gps_velocity.residual(a, b, 0.2, v)
        S = np.diag([10.0, 10.0, 0.0 if np.isnan(up) else 2.5])
        assert f.error(_values(a, b)) == pytest.approx(0.5 * np.sum((S @ r) ** 2), rel=1e-9)
        A, rhs = f.linearize(_values(a, b)).jacobian()
        np.testing.assert_allclose(A, S @ np.hstack([Ja, Jb]), atol=1e-9)
        np.testing.assert_allclose(rhs, -(S @ r), atol=1e-9)


def test_velocity_and_vo_fix_the_heading() -> None:
    """Two cameras: a known relative pose (VO, camera frame) and the world velocity fix the
    second camera's heading, which a position prior alone leaves free."""
    dt, v = 0.5, np.array([3.0, 0.0, 0.0])  # flying east
    yaw_true = 0.3
    R = gtsam.Rot3.Rz(yaw_true)
    a = gtsam.Pose3(R, np.zeros(3))
    b = gtsam.Pose3(R, v * dt)
    g = gtsam.NonlinearFactorGraph()
    tight = gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)
    g.add(gtsam.GPSFactor(0, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)))
    g.add(gtsam.BetweenFactorPose3(0, 1, a.between(b), tight))
    # tilt known, heading free: an attitude prior with no weight on yaw
    g.add(
        gtsam.PriorFactorPose3(
            0, a, gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e3, 1e3, 1e3, 1e3]))
        )
    )
    g.add(gps_velocity.make_gps_velocity_factor(0, 1, dt, v, 0.01, 0.01))
    init = _values(gtsam.Pose3(gtsam.Rot3.Rz(0.0), np.zeros(3)), gtsam.Pose3())
    est = gtsam.LevenbergMarquardtOptimizer(g, init).optimize()
    assert est.atPose3(0).rotation().yaw() == pytest.approx(yaw_true, abs=1e-4)


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        gps_velocity.make_gps_velocity_factor(0, 1, 0.0, np.zeros(3))
    with pytest.raises(ValueError):
        gps_velocity.make_gps_velocity_factor(0, 1, 0.1, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError):
        gps_velocity.make_gps_velocity_factor(0, 1, 0.1, np.zeros(2))
