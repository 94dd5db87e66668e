"""The extent-aware footpoint: a box's bottom edge images the footprint's near edge."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import extent_footpoint, footpoint
from eyesky.factors._testing import assert_jacobians, random_pose

K = footpoint.calibration(640.0, 650.0, 639.5, 359.5)
# An oblique camera 10 m up looking north-east and down 35°.
OBLIQUE = gtsam.Pose3(
    gtsam.Rot3.Ypr(np.radians(-45.0), 0.0, 0.0).compose(
        gtsam.Rot3(np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])).compose(
            gtsam.Rot3.Rx(np.radians(-35.0))
        )
    ),
    np.array([0.0, 0.0, 10.0]),
)


def _values(T: gtsam.Pose3, p: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, T)
    v.insert(1, np.asarray(p, dtype=float))
    return v


def _cases(rng: np.random.Generator) -> list[tuple[gtsam.Pose3, np.ndarray, np.ndarray]]:
    out = []
    for _ in range(12):
        T = random_pose(rng)
        cam_p = np.array([rng.uniform(-1, 1), rng.uniform(-0.6, 0.6), 1.0]) * rng.uniform(3, 40)
        out.append((T, T.transformFrom(cam_p), rng.uniform([0, 0], [1280, 720])))
    # Nearly beneath the camera (|h| ~ 2 cm): û is defined but changes fast.
    nadir = gtsam.Pose3(gtsam.Rot3(np.diag([1.0, -1.0, -1.0])), np.array([0.0, 0.0, 20.0]))
    out.append((nadir, np.array([0.02, 0.01, 0.0]), np.array([650.0, 360.0])))
    return out


@pytest.mark.parametrize("radius", [0.25, 2.0])
def test_jacobians(rng: np.random.Generator, radius: float) -> None:
    for T, p, uv in _cases(rng):
        assert_jacobians(extent_footpoint.residual, (T, p), (uv, K, radius), atol=1e-5, rtol=1e-5)


def test_zero_at_the_near_edge_and_the_point_model_at_radius_zero(rng):
    T = OBLIQUE
    centre = np.array([12.0, 14.0, 0.0])
    q = extent_footpoint.near_edge(centre, T.translation(), 2.0)
    # The near edge is 2 m from the centre, towards the camera, on the ground.
    assert np.linalg.norm(q - centre) == pytest.approx(2.0)
    assert np.linalg.norm(q[:2]) < np.linalg.norm(centre[:2]) and q[2] == 0.0
    uv_edge = footpoint.residual(T, q, np.zeros(2), K)[0]  # the near edge's pixel
    r, _ = extent_footpoint.residual(T, centre, uv_edge, K, 2.0)
    np.testing.assert_allclose(r, 0.0, atol=1e-9)
    # The point model sees the same pixel as a ground point nearer than the centre: the
    # bias this factor removes (over a metre for a car).
    r_point, _ = footpoint.residual(T, centre, uv_edge, K)
    assert np.linalg.norm(r_point) > 10.0
    for T, p, uv in _cases(rng):
        np.testing.assert_array_equal(
            extent_footpoint.residual(T, p, uv, K, 0.0)[0], footpoint.residual(T, p, uv, K)[0]
        )


def test_the_factor_is_its_residual_whitened(rng):
    for T, p, uv in _cases(rng)[:5]:
        f = extent_footpoint.make_extent_footpoint_factor(0, 1, uv, K, 1.5, sigma_px=(2.0, 4.0))
        r, J = extent_footpoint.residual(T, p, uv, K, 1.5)
        v = _values(T, p)
        np.testing.assert_allclose(f.unwhitenedError(v), r, atol=1e-9)
        A, b = f.linearize(v).jacobian()
        W = np.diag([0.5, 0.25])
        np.testing.assert_allclose(A, W @ np.hstack(J), atol=1e-8 * max(1, np.abs(A).max()))
        np.testing.assert_allclose(b, -(W @ r), atol=1e-8 * max(1, np.abs(b).max()))
    # Radius 0: the built-in point footpoint (C++, no callback).
    f0 = extent_footpoint.make_extent_footpoint_factor(0, 1, [1.0, 2.0], K, 0.0)
    assert isinstance(f0, gtsam.GenericProjectionFactorCal3_S2)


def test_an_optimiser_recovers_the_centre_from_near_edge_pixels():
    """Three views of a car-sized footprint (r = 2 m) from a moving camera, its centre held on
    the ground: the extent factor recovers the centre; the point factor lands ~2 m short."""
    centre = np.array([10.0, 15.0, 0.0])
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for i, dx in enumerate((-4.0, 0.0, 4.0)):
        T = gtsam.Pose3(OBLIQUE.rotation(), OBLIQUE.translation() + np.array([dx, 0.0, 0.0]))
        q = extent_footpoint.near_edge(centre, T.translation(), 2.0)
        uv = footpoint.residual(T, q, np.zeros(2), K)[0]
        graph.add(gtsam.PriorFactorPose3(10 + i, T, gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
        graph.add(extent_footpoint.make_extent_footpoint_factor(10 + i, 1, uv, K, 2.0, 1.0))
        values.insert(10 + i, T)
    graph.add(
        gtsam.PriorFactorPoint3(1, np.zeros(3), gtsam.noiseModel.Diagonal.Sigmas([1e3, 1e3, 1e-3]))
    )
    values.insert(1, centre + np.array([3.0, -2.0, 0.0]))
    est = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    np.testing.assert_allclose(est.atPoint3(1), centre, atol=1e-4)


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        extent_footpoint.make_extent_footpoint_factor(0, 1, [1.0, 2.0], K, -1.0)
    with pytest.raises(ValueError):
        extent_footpoint.make_extent_footpoint_factor(0, 1, [1.0, np.nan], K, 1.0)
    with pytest.raises(ValueError):
        extent_footpoint.make_extent_footpoint_factor(0, 1, [1.0, 2.0], K, 1.0, sigma_px=0.0)
