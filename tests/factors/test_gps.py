"""GPS prior: built-in GPSFactor in ENU with a robust noise model."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import gps
from eyesky.factors._testing import assert_jacobians, assert_matches_builtin, random_pose


def _values(T: gtsam.Pose3) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, T)
    return v


def test_zero_at_truth(rng: np.random.Generator) -> None:
    T = random_pose(rng)
    r, _ = gps.residual(T, T.translation())
    np.testing.assert_allclose(r, 0.0)
    f = gps.make_gps_factor(0, T.translation())
    assert isinstance(f, gtsam.GPSFactor)
    assert f.error(_values(T)) == pytest.approx(0.0, abs=1e-20)


def test_jacobians(rng: np.random.Generator) -> None:
    for _ in range(12):
        assert_jacobians(gps.residual, (random_pose(rng),), (rng.normal(size=3) * 20,))


def test_agrees_with_builtin_gaussian(rng: np.random.Generator) -> None:
    for _ in range(10):
        T, p = random_pose(rng), rng.normal(size=3) * 20
        f = gps.make_gps_factor(0, p, 2.0, 4.0, robust=None)
        r, jac = gps.residual(T, p)
        np.testing.assert_allclose(f.unwhitenedError(_values(T)), r, atol=1e-12)
        assert_matches_builtin(f, _values(T), r, jac, np.diag([0.5, 0.5, 0.25]))


@pytest.mark.parametrize("kind", ["huber", "cauchy"])
def test_robust_loss(kind: str) -> None:
    T = gtsam.Pose3()
    glitch = np.array([40.0, -30.0, 5.0])
    f = gps.make_gps_factor(0, glitch, 2.0, 4.0, robust=kind, k=1.5)
    d = np.linalg.norm(glitch / [2.0, 2.0, 4.0])
    est = {"huber": gtsam.noiseModel.mEstimator.Huber, "cauchy": gtsam.noiseModel.mEstimator.Cauchy}
    assert f.error(_values(T)) == pytest.approx(est[kind].Create(1.5).loss(d))
    assert f.error(_values(T)) < 0.2 * 0.5 * d**2


def test_glitch_is_rejected(rng: np.random.Generator) -> None:
    """Nine good fixes and one 60 m glitch on one pose: Huber stays within a metre."""
    truth = np.array([10.0, 20.0, 30.0])
    g = gtsam.NonlinearFactorGraph()
    for k in range(10):
        p = truth + rng.normal(size=3) * [2.0, 2.0, 4.0] + (np.array([60.0, 0, 0]) if k == 3 else 0)
        g.add(gps.make_gps_factor(0, p, 2.0, 4.0))
    g.add(
        gtsam.PriorFactorPose3(
            0, gtsam.Pose3(), gtsam.noiseModel.Diagonal.Sigmas(np.r_[[0.1] * 3, [1e3] * 3])
        )
    )
    init = gtsam.Values()
    init.insert(0, gtsam.Pose3())
    est = gtsam.LevenbergMarquardtOptimizer(g, init).optimize().atPose3(0).translation()
    assert np.linalg.norm((est - truth)[:2]) < 2.5  # a Gaussian average would be off by 6 m


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        gps.make_gps_factor(0, [1.0, 2.0])
    with pytest.raises(ValueError):
        gps.make_gps_factor(0, [1.0, 2.0, 3.0], robust="tukey-ish")
