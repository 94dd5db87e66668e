"""Footpoint projection: GenericProjectionFactorCal3_S2 in OpenCV optical conventions."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import footpoint
from eyesky.factors._testing import assert_jacobians, assert_matches_builtin, random_pose

K = footpoint.calibration(640.0, 650.0, 639.5, 359.5)
KM = np.array([[640.0, 0.0, 639.5], [0.0, 650.0, 359.5], [0.0, 0.0, 1.0]])
NADIR = np.diag([1.0, -1.0, -1.0])


def _values(T: gtsam.Pose3, p: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, T)
    v.insert(1, np.asarray(p, dtype=float))
    return v


def _project(T: gtsam.Pose3, p: np.ndarray) -> np.ndarray:
    """Plain numpy pinhole: K · Rᵀ (p − t), divided by depth."""
    q = KM @ (T.rotation().matrix().T @ (p - T.translation()))
    return q[:2] / q[2]


def _in_front(rng: np.random.Generator, T: gtsam.Pose3, depth: float = 30.0) -> np.ndarray:
    cam_p = np.array([rng.uniform(-1, 1), rng.uniform(-0.6, 0.6), 1.0]) * rng.uniform(2, depth)
    return T.transformFrom(cam_p)


def test_opencv_convention() -> None:
    T = gtsam.Pose3()  # optical axes = world axes
    f = footpoint.make_footpoint_factor(0, 1, [639.5, 359.5], K)
    assert isinstance(f, gtsam.GenericProjectionFactorCal3_S2)
    assert f.error(_values(T, np.array([0.0, 0.0, 10.0]))) == pytest.approx(0.0, abs=1e-20)
    r, _ = footpoint.residual(T, np.array([1.0, 1.0, 10.0]), [639.5, 359.5], K)
    np.testing.assert_allclose(r, [64.0, 65.0])  # x right, y down, 0-based centre pixel


def test_zero_at_truth_and_numpy_projection(rng: np.random.Generator) -> None:
    for _ in range(10):
        T = random_pose(rng)
        p = _in_front(rng, T)
        uv = _project(T, p)
        r, _ = footpoint.residual(T, p, uv, K)
        np.testing.assert_allclose(r, 0.0, atol=1e-9)
        f = footpoint.make_footpoint_factor(0, 1, uv, K)
        np.testing.assert_allclose(f.unwhitenedError(_values(T, p)), 0.0, atol=1e-9)


def _cases(rng: np.random.Generator) -> list[tuple[gtsam.Pose3, np.ndarray, np.ndarray]]:
    out = []
    for _ in range(12):
        T = random_pose(rng)
        out.append((T, _in_front(rng, T), rng.uniform([0, 0], [1280, 720])))
    nadir = gtsam.Pose3(gtsam.Rot3(NADIR), np.array([0.0, 0.0, 60.0]))
    out.append((nadir, np.array([3.0, -2.0, 0.0]), np.array([700.0, 300.0])))
    grazing = gtsam.Pose3(gtsam.Rot3(gtsam.Rot3.Ry(-1.45).matrix() @ NADIR), np.array([0, 0, 2.0]))
    out.append(
        (grazing, grazing.transformFrom(np.array([0.5, 0.1, 0.05])), np.array([10.0, 400.0]))
    )
    return out


def test_jacobians(rng: np.random.Generator) -> None:
    for T, p, uv in _cases(rng):
        assert_jacobians(footpoint.residual, (T, p), (uv, K), atol=1e-5, rtol=1e-5)


def test_agrees_with_builtin(rng: np.random.Generator) -> None:
    for T, p, uv in _cases(rng):
        f = footpoint.make_footpoint_factor(0, 1, uv, K, sigma_px=(2.0, 4.0))
        r, jac = footpoint.residual(T, p, uv, K)
        assert_matches_builtin(f, _values(T, p), r, jac, np.diag([0.5, 0.25]), atol=1e-8)


def test_behind_camera_does_not_throw(rng: np.random.Generator) -> None:
    T = random_pose(rng)
    behind = T.transformFrom(np.array([1.0, 2.0, -15.0]))
    f = footpoint.make_footpoint_factor(0, 1, [600.0, 300.0], K, sigma_px=2.0)
    assert f.throwCheirality() is False
    v = _values(T, behind)
    e = f.unwhitenedError(v)
    A, _ = f.linearize(v).jacobian()
    r, jac = footpoint.residual(T, behind, [600.0, 300.0], K)
    np.testing.assert_allclose(e, [2 * 640.0, 2 * 640.0])
    np.testing.assert_allclose(r, e)
    assert not A.any() and not np.hstack(jac).any()


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        footpoint.make_footpoint_factor(0, 1, [1.0, np.nan], K)
    with pytest.raises(ValueError):
        footpoint.make_footpoint_factor(0, 1, [1.0, 2.0], K, sigma_px=0.0)
    with pytest.raises(ValueError):
        footpoint.calibration(0.0, 1.0, 0.0, 0.0)
