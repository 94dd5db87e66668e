from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import ground_frame
from eyesky.factors._testing import assert_jacobians, random_pose, random_unit


def _observe(X: gtsam.Pose3, G: gtsam.Pose3) -> tuple[np.ndarray, float]:
    C = G.compose(X)
    return C.rotation().matrix()[2, :], float(C.translation()[2])


def test_zero_at_truth_and_jacobians(rng):
    for _ in range(15):
        X, G = random_pose(rng), random_pose(rng)
        n, h = _observe(X, G)
        r, _ = ground_frame.residual(X, G, n, h)
        np.testing.assert_allclose(r, 0.0, atol=1e-9)
        # Off the truth as well.
        assert_jacobians(ground_frame.residual, [X, G], [n + rng.normal(0, 0.05, 3), h + 0.3])


def test_nadir_camera_over_level_ground(rng):
    from eyesky.frames import world_R_cam

    X = gtsam.Pose3(
        gtsam.Rot3(world_R_cam(0, 0, 0.3, 0, -np.pi / 2, 0)), np.array([3.0, 4.0, 20.0])
    )
    G = gtsam.Pose3()
    n, h = _observe(X, G)
    np.testing.assert_allclose(n, [0, 0, -1], atol=1e-12)  # up is -z (towards the camera)
    assert h == pytest.approx(20.0)
    assert_jacobians(ground_frame.residual, [X, G], [n, h])


def test_factor_matches_residual_and_skips_jacobians(rng):
    X, G = random_pose(rng), random_pose(rng)
    n, h = _observe(X, G)
    n_meas = n + 0.01 * random_unit(rng)
    f = ground_frame.make_ground_observation_factor(
        1, 2, n_meas, h + 0.2, sigma_normal=0.5, sigma_height=2.0
    )
    v = gtsam.Values()
    v.insert(1, X)
    v.insert(2, G)
    r, (JX, JG) = ground_frame.residual(X, G, n_meas / np.linalg.norm(n_meas), h + 0.2)
    np.testing.assert_allclose(f.unwhitenedError(v), r, atol=1e-12)
    assert r[2] == pytest.approx(-0.2)
    A, b = f.linearize(v).jacobian()
    W = np.diag([1 / 0.5, 1 / 0.5, 1 / 2.0])
    np.testing.assert_allclose(A, W @ np.hstack([JX, JG]), atol=1e-9)
    np.testing.assert_allclose(b, -W @ r, atol=1e-9)
    # error() asks for no Jacobians: the residual is called with H None.
    assert f.error(v) == pytest.approx(0.5 * float(np.sum((W @ r) ** 2)))


def test_on_ground_factors_are_builtin_and_pin_the_height(rng):
    G = random_pose(rng, 5.0)
    p = G.inverse().transformFrom(np.array([2.0, -1.0, 0.0]))  # on the plane
    link, on_plane = ground_frame.make_on_ground_factors(10, 20, 30, sigma_height=0.1)
    v = gtsam.Values()
    v.insert(10, p)
    v.insert(20, G)
    v.insert(30, G.transformFrom(p))
    assert link.error(v) < 1e-12 and on_plane.error(v) < 1e-12
    v.update(30, G.transformFrom(p) + np.array([5.0, -3.0, 0.0]))  # in-plane: free
    assert on_plane.error(v) < 1e-12
    v.update(30, G.transformFrom(p) + np.array([0.0, 0.0, 0.2]))  # 2 sigma off the plane
    assert on_plane.error(v) == pytest.approx(0.5 * 4.0)


def test_end_to_end_object_on_a_slope(rng):
    """A camera, a sloped ground frame seen once, one object's footpoint: LM finds the object."""
    from eyesky.factors import calibration, make_footpoint_factor
    from eyesky.frames import world_R_cam

    K = calibration(600.0, 600.0, 479.5, 269.5)
    X = gtsam.Pose3(gtsam.Rot3(world_R_cam(0, 0, 0.4, 0, -0.7, 0)), np.array([0.0, 0.0, 25.0]))
    # ground_T_world of a plane tilted 8 deg whose frame origin is 1 m up
    G = gtsam.Pose3(gtsam.Rot3.Rx(np.radians(8.0)), np.array([0.0, 0.0, 1.0])).inverse()
    truth = G.inverse().transformFrom(np.array([7.0, 20.0, 0.0]))
    cam = gtsam.PinholeCameraCal3_S2(X, K)
    uv = cam.project(truth)
    n, h = _observe(X, G)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose3(1, X, gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)))
    graph.add(
        ground_frame.make_ground_observation_factor(
            1, 2, n, h, sigma_normal=1e-3, sigma_height=0.02
        )
    )
    graph.add(ground_frame.make_gauge_prior(2, G))
    graph.add(make_footpoint_factor(1, 3, uv + rng.normal(0, 0.5, 2), K, sigma_px=1.0))
    for f in ground_frame.make_on_ground_factors(3, 2, 4, sigma_height=0.02):
        graph.add(f)
    v = gtsam.Values()
    v.insert(1, X)
    v.insert(2, gtsam.Pose3())  # start from level ground at z=0
    v.insert(3, truth + np.array([3.0, -4.0, 2.0]))
    v.insert(4, np.zeros(3))
    est = gtsam.LevenbergMarquardtOptimizer(graph, v).optimize()
    assert np.linalg.norm(est.atPoint3(3) - truth) < 0.15
    n_est = est.atPose3(2).rotation().matrix()[2, :]  # ground up-axis in world
    n_true = G.rotation().matrix()[2, :]
    assert np.degrees(np.arccos(np.clip(n_est @ n_true, -1, 1))) < 0.5
