"""The one-way footpoint: objects localised given the camera and the ground, informing neither."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import extent_footpoint, footpoint, standing_footpoint
from eyesky.factors._testing import numerical_jacobians, random_pose

K = footpoint.calibration(640.0, 650.0, 639.5, 359.5)
NADIR = gtsam.Pose3(gtsam.Rot3(np.diag([1.0, -1.0, -1.0])), np.array([1.0, 2.0, 12.0]))
TILTED = gtsam.Pose3(gtsam.Rot3.Rx(0.08).compose(gtsam.Rot3.Ry(-0.05)), np.array([3.0, -4.0, 0.7]))


def test_the_object_jacobian_is_exact_and_the_camera_and_ground_ones_are_zero(rng):
    for _ in range(10):
        T = random_pose(rng)
        cam_p = np.array([rng.uniform(-1, 1), rng.uniform(-0.6, 0.6), 1.0]) * rng.uniform(3, 40)
        p = T.transformFrom(cam_p)
        W = random_pose(rng)
        uv = rng.uniform([0, 0], [1280, 720])
        r, J = standing_footpoint.residual(T, p, W, uv, K, 0.8)
        num = numerical_jacobians(
            lambda a, b, c, uv=uv: standing_footpoint.residual(a, b, c, uv, K, 0.8, False)[0],
            (T, p, W),
        )
        np.testing.assert_allclose(J, num[1], atol=1e-5 * max(1.0, np.abs(num[1]).max()))
        # The residual does depend on the camera and the ground: the zero blocks are a choice.
        assert np.abs(num[0]).max() > 1e-3 and np.abs(num[2]).max() > 1e-3
        f = standing_footpoint.make_standing_footpoint_factor(0, 1, 2, uv, K, 0.8, 2.0, 0.1)
        v = gtsam.Values()
        v.insert(0, T), v.insert(1, p), v.insert(2, W)
        lin = f.linearize(v)
        A, _ = lin.jacobian()
        assert np.allclose(A[:, :6], 0.0) and np.allclose(A[:, 9:], 0.0)
        assert np.allclose(A[:, 6:9], np.diag([0.5, 0.5, 10.0]) @ J)


def test_the_residual_is_the_extent_footpoint_and_the_height_above_the_plane(rng):
    p = np.array([4.0, 6.0, 1.5])
    uv = np.array([700.0, 400.0])
    r, _ = standing_footpoint.residual(NADIR, p, TILTED, uv, K, 0.5)
    r2, _ = extent_footpoint.residual(NADIR, p, uv, K, 0.5)
    n = TILTED.rotation().matrix()[:, 2]
    assert np.allclose(r[:2], r2)
    assert r[2] == pytest.approx(n @ (p - TILTED.translation()))


def test_objects_do_not_move_the_camera_or_the_ground():
    """A graph of camera and ground priors plus objects pulling elsewhere: the camera and the
    ground stay at their priors, the objects go where the rays meet the ground."""
    graph = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    X, G = gtsam.symbol("x", 0), gtsam.symbol("g", 0)
    graph.add(gtsam.PriorFactorPose3(X, NADIR, gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    graph.add(gtsam.PriorFactorPose3(G, TILTED, gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    v.insert(X, NADIR.retract(np.full(6, 0.01)))
    v.insert(G, TILTED)
    rng = np.random.default_rng(3)
    for i in range(30):
        uv = rng.uniform([100, 100], [1180, 620])
        graph.add(
            standing_footpoint.make_standing_footpoint_factor(
                X, gtsam.symbol("p", i), G, uv, K, 0.0, 1.0, 0.05
            )
        )
        v.insert(gtsam.symbol("p", i), np.array([1.0, 2.0, 0.5]))
    isam = gtsam.ISAM2()
    isam.update(graph, v)
    for _ in range(5):
        isam.update()
    est = isam.calculateEstimate()
    assert est.atPose3(X).equals(NADIR, 1e-6) and est.atPose3(G).equals(TILTED, 1e-6)
    # Each object is on the ray and on the plane.
    for i in range(30):
        p = est.atPoint3(gtsam.symbol("p", i))
        r, _ = standing_footpoint.residual(NADIR, p, TILTED, np.zeros(2), K, 0.0)
        assert abs(r[2]) < 1e-4


def test_hit_sensitivity_is_the_ray_plane_intersection_and_its_jacobians(rng):
    for _ in range(10):
        T = gtsam.Pose3(
            gtsam.Rot3(np.diag([1.0, -1.0, -1.0])).compose(
                gtsam.Rot3.Expmap(rng.normal(size=3) * 0.3)
            ),
            np.r_[rng.normal(size=2) * 5, rng.uniform(5, 40)],
        )
        W = gtsam.Pose3(gtsam.Rot3.Expmap(np.r_[rng.normal(size=2) * 0.1, 0.3]), rng.normal(size=3))
        ray = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3), 1.0])
        out = standing_footpoint.hit_sensitivity(T, W, ray)
        assert out is not None
        p, Jc, Jg = out
        n = W.rotation().matrix()[:, 2]
        assert n @ (p - W.translation()) == pytest.approx(0.0, abs=1e-9)
        cam_p = T.transformTo(p)
        assert np.allclose(
            np.cross(cam_p / np.linalg.norm(cam_p), ray / np.linalg.norm(ray)), 0, atol=1e-9
        )
        num = numerical_jacobians(
            lambda a, b, ray=ray: standing_footpoint.hit_sensitivity(a, b, ray)[0], (T, W)
        )
        np.testing.assert_allclose(Jc, num[0], atol=1e-5 * max(1.0, np.abs(num[0]).max()))
        np.testing.assert_allclose(Jg, num[1], atol=1e-5 * max(1.0, np.abs(num[1]).max()))
    up = gtsam.Pose3(gtsam.Rot3(), np.array([0.0, 0.0, 5.0]))  # looking up: no hit
    assert standing_footpoint.hit_sensitivity(up, gtsam.Pose3(), np.array([0, 0, 1.0])) is None


def test_observed_points_are_the_residuals_root_with_its_jacobian(rng):
    """The batched inverse: at each returned point the residual is zero and ``J`` is the
    residual's object Jacobian; with a radius the point lies beyond the ray's hit."""
    Ts, Ws, uvs, rads = [], [], [], []
    for _ in range(40):
        T = gtsam.Pose3(
            gtsam.Rot3(np.diag([1.0, -1.0, -1.0])).compose(
                gtsam.Rot3.RzRyRx(*rng.uniform(-0.5, 0.5, 3))
            ),
            np.r_[rng.uniform(-20, 20, 2), rng.uniform(5, 60)],
        )
        W = gtsam.Pose3(gtsam.Rot3.RzRyRx(*rng.uniform(-0.15, 0.15, 3)), rng.uniform(-5, 5, 3))
        Ts.append(T), Ws.append(W)
        uvs.append(rng.uniform([0, 0], [1280, 720]))
        rads.append(rng.choice([0.0, 0.3, 2.0]))
    uv = np.array(uvs)
    rays = np.c_[(uv[:, 0] - K.px()) / K.fx(), (uv[:, 1] - K.py()) / K.fy(), np.ones(len(uv))]
    p, J, ok = standing_footpoint.observed_points(
        np.array([T.rotation().matrix() for T in Ts]),
        np.array([T.translation() for T in Ts]),
        np.array([W.rotation().matrix()[:, 2] for W in Ws]),
        np.array([W.translation() for W in Ws]),
        rays,
        np.array(rads),
        K.fx(),
        K.fy(),
    )
    assert ok.sum() >= 30  # most rays of a downward camera meet a near-level plane
    for i in np.flatnonzero(ok):
        r, Jr = standing_footpoint.residual(Ts[i], p[i], Ws[i], uv[i], K, rads[i])
        np.testing.assert_allclose(r, 0.0, atol=1e-6)
        np.testing.assert_allclose(J[i], Jr, rtol=1e-6, atol=1e-9)
    assert np.all(np.isnan(p[~ok]))
    up = standing_footpoint.observed_points(
        np.eye(3)[None],
        np.zeros((1, 3)),
        [[0.0, 0.0, 1.0]],
        [[0.0, 0.0, -10.0]],
        [[0.0, 0.0, 1.0]],
        [0.0],
        K.fx(),
        K.fy(),
    )
    assert not up[2][0]  # a camera looking at the horizon: the ray never meets the ground


def test_hit_sensitivities_are_hit_sensitivity_for_many_rays(rng):
    T = TILTED.compose(gtsam.Pose3(gtsam.Rot3(np.diag([1.0, -1.0, -1.0])), np.array([0, 0, 20.0])))
    Ws = [
        gtsam.Pose3(gtsam.Rot3.RzRyRx(*rng.uniform(-0.2, 0.2, 3)), rng.uniform(-3, 3, 3))
        for _ in range(12)
    ]
    rays = np.c_[rng.uniform(-0.8, 0.8, (12, 2)), np.ones(12)]
    rays[3] = [0.0, 0.0, -1.0]  # looking away from the ground: no hit
    Jc, Jg, ok = standing_footpoint.hit_sensitivities(
        T, [W.rotation().matrix() for W in Ws], [W.translation() for W in Ws], rays
    )
    for i, W in enumerate(Ws):
        one = standing_footpoint.hit_sensitivity(T, W, rays[i])
        assert ok[i] == (one is not None)
        if one is not None:
            np.testing.assert_allclose(Jc[i], one[1], atol=1e-9)
            np.testing.assert_allclose(Jg[i], one[2], atol=1e-9)
    assert not ok[3]
