"""VO relative-pose factor: residual, Jacobians, agreement with BetweenFactorPose3."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import vo
from eyesky.factors._testing import assert_jacobians, assert_matches_builtin, random_pose

COV = np.diag([1e-4, 2e-4, 3e-4, 0.01, 0.02, 0.04])


def _values(Ti: gtsam.Pose3, Tj: gtsam.Pose3) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, Ti)
    v.insert(1, Tj)
    return v


def test_zero_at_truth(rng: np.random.Generator) -> None:
    Ti, Tj = random_pose(rng), random_pose(rng)
    r, _ = vo.residual(Ti, Tj, Ti.between(Tj))
    np.testing.assert_allclose(r, 0.0, atol=1e-10)
    f = vo.make_vo_factor(0, 1, Ti.between(Tj), COV)
    assert isinstance(f, gtsam.BetweenFactorPose3)
    assert f.error(_values(Ti, Tj)) == pytest.approx(0.0, abs=1e-16)


def test_jacobians_random_and_degenerate(rng: np.random.Generator) -> None:
    cases = [(random_pose(rng), random_pose(rng), random_pose(rng)) for _ in range(12)]
    T = random_pose(rng)
    cases.append((T, T, gtsam.Pose3()))  # identical keyframes
    # measurement error close to a half-turn: Log's derivative is near its singularity
    cases.append((T, T, gtsam.Pose3(gtsam.Rot3.Rx(np.pi - 0.05), np.array([1.0, 2.0, 3.0]))))
    for Ti, Tj, Z in cases:
        assert_jacobians(vo.residual, (Ti, Tj), (Z,), atol=1e-5)


def test_agrees_with_builtin(rng: np.random.Generator) -> None:
    for _ in range(10):
        Ti, Tj = random_pose(rng), random_pose(rng)
        Z = Ti.between(Tj).retract(rng.normal(size=6) * 0.3)
        f = vo.make_vo_factor(0, 1, Z, COV)
        r, jac = vo.residual(Ti, Tj, Z)
        np.testing.assert_allclose(f.unwhitenedError(_values(Ti, Tj)), r, atol=1e-10)
        assert_matches_builtin(f, _values(Ti, Tj), r, jac, f.noiseModel().R(), atol=1e-7)


def test_rejects_bad_covariance() -> None:
    with pytest.raises(ValueError):
        vo.make_vo_factor(0, 1, gtsam.Pose3(), np.eye(3))
    with pytest.raises(ValueError):
        vo.make_vo_factor(0, 1, gtsam.Pose3(), -np.eye(6))


def test_robust_option() -> None:
    f = vo.make_vo_factor(0, 1, gtsam.Pose3(), COV, robust_k=1.0)
    T = gtsam.Pose3(gtsam.Rot3(), np.array([10.0, 0.0, 0.0]))
    gauss = vo.make_vo_factor(0, 1, gtsam.Pose3(), COV)
    v = _values(gtsam.Pose3(), T)
    assert f.error(v) < 0.1 * gauss.error(v)
