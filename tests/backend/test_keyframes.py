"""Keyframes: VO composed between them with its covariance, and poses between them."""

from __future__ import annotations

import gtsam
import numpy as np

from eyesky.backend.keyframes import Keyframer, compose_relative, interpolate_pose
from eyesky.records import FrameMeasurements, GroundObservation, RelativePose


def _pose(rng, rot=0.2, trans=1.0):
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0, rot, 3)), rng.normal(0, trans, 3))


def test_composed_covariance_matches_monte_carlo(rng):
    Ta, Tb = _pose(rng), _pose(rng)
    Sa = np.diag([1e-4, 2e-4, 1e-4, 4e-4, 1e-4, 9e-4])
    Sb = np.diag([3e-4, 1e-4, 2e-4, 1e-4, 5e-4, 1e-4])
    c = compose_relative(RelativePose(Ta.matrix(), Sa), RelativePose(Tb.matrix(), Sb))
    T = Ta.compose(Tb)
    np.testing.assert_allclose(c.prev_T_cur, T.matrix(), atol=1e-12)
    # gtsam's convention: a measured pose is T·Exp(ξ); sample both and compose.
    xs = []
    for _ in range(20000):
        a = Ta.compose(gtsam.Pose3.Expmap(rng.multivariate_normal(np.zeros(6), Sa)))
        b = Tb.compose(gtsam.Pose3.Expmap(rng.multivariate_normal(np.zeros(6), Sb)))
        xs.append(gtsam.Pose3.Logmap(T.between(a.compose(b))))
    mc = np.cov(np.array(xs).T)
    np.testing.assert_allclose(c.covariance, mc, atol=5e-5)


def test_interpolated_pose_ends_and_middle(rng):
    Ta, Tb = _pose(rng), _pose(rng)
    np.testing.assert_allclose(interpolate_pose(Ta.matrix(), Tb.matrix(), 0.0), Ta.matrix())
    np.testing.assert_allclose(
        interpolate_pose(Ta.matrix(), Tb.matrix(), 1.0), Tb.matrix(), atol=1e-9
    )
    mid = gtsam.Pose3(interpolate_pose(Ta.matrix(), Tb.matrix(), 0.5))
    d1 = gtsam.Pose3.Logmap(Ta.between(mid))
    d2 = gtsam.Pose3.Logmap(mid.between(Tb))
    np.testing.assert_allclose(d1, d2, atol=1e-9)  # halfway along the geodesic


def _frame(k, vo=True, ground=False):
    step = np.eye(4)
    step[0, 3] = 1.0
    return FrameMeasurements(
        frame=k,
        time=(k - 1) / 30.0,
        world_R_cam=None,
        baro_alt=None,
        gps_enu=None,
        vo=RelativePose(step, np.eye(6) * 1e-4) if vo else None,
        ground=(GroundObservation(0, np.array([0.0, -1.0, 0.0]), 10.0),) if ground else (),
    )


def test_keyframer_picks_by_time_and_at_ground_observations():
    kf = Keyframer(0.1)
    picked = [km for km in (kf.push(_frame(k, ground=k == 5)) for k in range(1, 12)) if km]
    assert [m.frame for m in picked] == [1, 4, 5, 8, 11]
    # The VO between keyframes 5 and 8: three 1 m steps, three steps' covariance.
    vo = picked[3].vo
    np.testing.assert_allclose(vo.prev_T_cur[0, 3], 3.0)
    np.testing.assert_allclose(np.diag(vo.covariance)[:3], 3e-4, rtol=1e-6)
    assert kf.close() is None  # frame 11 was a keyframe already
    kf.push(_frame(12))
    assert kf.close().frame == 12  # the flight's last frame is made one


def test_a_gap_in_vo_gives_no_relative_pose_across_it():
    kf = Keyframer(0.1)
    out = [kf.push(_frame(k, vo=k != 3)) for k in range(1, 8)]
    keys = [m for m in out if m]
    assert [m.frame for m in keys] == [1, 4, 7]
    assert keys[1].vo is None and keys[2].vo is not None
