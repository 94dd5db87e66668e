"""All factors together: one camera (attitude + baro + GPS), the ground plane, one object.

The footpoint pixel and the object being on the plane localise it in 3D from one view.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from eyesky import factors
from eyesky.frames import world_R_cam

X, B, G, P = 0, 1, 2, 3  # camera pose, baro bias, ground plane, object point
K = factors.calibration(800.0, 800.0, 639.5, 359.5)


def _solve(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    R = world_R_cam(0.0, 0.0, math.radians(80.0), 0.0, math.radians(-45.0), 0.0)  # gimbal
    cam = gtsam.Pose3(gtsam.Rot3(R), np.array([4.0, -3.0, 40.0]))
    ground = gtsam.OrientedPlane3(gtsam.Unit3(np.array([0.0, 0.0, 1.0])), 0.0)
    obj = np.array([45.0, 5.0, 0.0])
    uv_true = K.uncalibrate(cam.transformTo(obj)[:2] / cam.transformTo(obj)[2])
    assert 0 < uv_true[0] < 1280 and 0 < uv_true[1] < 720

    tilt, yaw = math.radians(1.0), math.radians(5.0)
    R_meas = gtsam.Rot3.Expmap(rng.normal(size=3) * [tilt, tilt, yaw]).compose(cam.rotation())
    gps_fix = cam.translation() + rng.normal(size=3) * [1.5, 1.5, 3.0]
    h = cam.translation()[2] + rng.normal() * 0.5
    cam_plane = ground.transform(cam).retract(rng.normal(size=3) * [0.01, 0.01, 0.1])
    uv = uv_true + rng.normal(size=2)

    g = gtsam.NonlinearFactorGraph()
    g.add(factors.make_attitude_factor(X, R_meas, tilt, yaw))
    g.add(factors.make_gps_factor(X, gps_fix, 1.5, 3.0))
    g.add(factors.make_baro_factor(X, B, h, 0.5))
    g.add(factors.make_bias_prior(B, 0.5))
    g.add(factors.make_plane_factor(X, G, cam_plane, 0.01, 0.1))
    g.add(factors.make_footpoint_factor(X, P, uv, K, 1.0))
    g.add(factors.make_point_on_plane_factor(P, G, 0.05))

    init = gtsam.Values()
    init.insert(X, gtsam.Pose3(R_meas, gps_fix))
    init.insert(B, 0.0)
    init.insert(G, gtsam.OrientedPlane3(gtsam.Unit3(np.array([0.05, 0.0, 1.0])), 2.0))
    init.insert(P, obj + np.array([15.0, -10.0, 3.0]))
    est = gtsam.LevenbergMarquardtOptimizer(g, init).optimize()
    cov = gtsam.Marginals(g, est).marginalCovariance(P)
    return est.atPoint3(P), obj, cov, est.atPose3(X).translation() - cam.translation()


def test_single_view_localisation() -> None:
    worst = 0.0
    for seed in range(5):
        p, obj, cov, _ = _solve(np.random.default_rng(100 + seed))
        e = p - obj
        m2 = float(e @ np.linalg.solve(cov, e))
        assert m2 < 16.3, f"seed {seed}: error {e} outside its 99.9% ellipsoid"  # χ²₃
        assert np.linalg.norm(e) < 3.0 * math.sqrt(np.trace(cov))
        worst = max(worst, float(np.linalg.norm(e)))
        sig = np.sqrt(np.diag(cov))
        assert sig[2] < 1.5  # height: camera height and tilt through the plane
    assert worst < 8.0  # ~45 m range: 5° of yaw noise alone is ~4 m (1σ) across the ray
