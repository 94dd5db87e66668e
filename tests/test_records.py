from __future__ import annotations

import numpy as np
import pytest

from eyesky.records import Boxes, Camera, TimeSeries, TrackObservation, Trajectory


def test_camera_from_hfov_and_rays():
    cam = Camera.from_hfov(960, 540, 90.0)
    assert cam.fx == pytest.approx(480.0) and cam.cx == pytest.approx(479.5)
    r = cam.rays([[cam.cx, cam.cy], [cam.cx + cam.fx, cam.cy]])
    np.testing.assert_allclose(r[0], [0, 0, 1])
    np.testing.assert_allclose(r[1], [np.sqrt(0.5), 0, np.sqrt(0.5)])
    uv = cam.project(r * 7.0)
    np.testing.assert_allclose(uv, [[cam.cx, cam.cy], [cam.cx + cam.fx, cam.cy]])


def test_camera_distortion_round_trip():
    import cv2

    cam = Camera(640, 480, 500.0, 500.0, 319.5, 239.5, (-0.2, 0.05, 0.001, -0.001, 0.0))
    pts = np.array([[0.1, -0.2, 1.0], [-0.3, 0.25, 1.0], [0.0, 0.0, 1.0]])
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, np.array(cam.distortion))
    rays = cam.rays(uv.reshape(-1, 2))
    np.testing.assert_allclose(rays, pts / np.linalg.norm(pts, axis=1, keepdims=True), atol=1e-5)


def test_timeseries_interpolation_and_angles():
    t = np.array([0.0, 1.0, 2.0])
    ts = TimeSeries(t, np.array([[0.0, 3.1], [1.0, -3.1], [2.0, -3.0]]), ("x", "yaw"), (1,))
    out = ts.at([0.5, 1.5, -1.0, 3.0])
    assert out[0, 0] == pytest.approx(0.5) and out[1, 0] == pytest.approx(1.5)
    # Between 3.1 and -3.1 the short way round is through pi, not through 0.
    assert abs(out[0, 1]) == pytest.approx(np.pi, abs=1e-6)
    assert np.all(np.isnan(out[2:])), "outside the samples there is no value"
    with pytest.raises(ValueError):
        TimeSeries(np.array([0.0, 0.0]), np.zeros((2, 1)), ("x",))


def test_boxes_by_frame_and_footpoint():
    b = Boxes.from_arrays(frame=[3, 1, 3], ltwh=[[0, 0, 10, 20], [5, 5, 2, 2], [1, 1, 4, 4]])
    groups = b.by_frame()
    assert sorted(groups) == [1, 3] and len(groups[3]) == 2
    np.testing.assert_allclose(b.bottom_centre[0], [5, 20])
    assert len(Boxes.concat([b, b])) == 6


def test_trajectory_matrices_round_trip(rng):
    from scipy.spatial.transform import Rotation

    R = Rotation.random(5, random_state=1).as_matrix()
    tr = Trajectory.from_matrices(np.arange(5.0), R, rng.normal(size=(5, 3)))
    np.testing.assert_allclose(tr.world_R_cam, R, atol=1e-12)


def test_categories_are_the_visdrone_ids_with_their_names():
    from eyesky.records import Category

    names = "ignored pedestrian people bicycle car van truck tricycle awning-tricycle bus motor"
    for k, name in enumerate([*names.split(), "others"]):
        assert Category(k) == k and Category(k).label == name and Category.of(name) is Category(k)
    assert Category.of(-1) is Category.of(12) is Category.of("bogus") is Category.UNKNOWN
    assert Category.UNKNOWN.label == "unknown" and Category.of(np.int64(9)) is Category.BUS
    assert np.array([Category.CAR, Category.BUS]).dtype.kind == "i"


def test_track_observation_category_is_typed_in_memory_and_a_name_in_json():
    from eyesky.records import Category, TrackObservation

    obs = TrackObservation(3, Category.AWNING_TRICYCLE, np.zeros(2), np.ones(4), 0.5, 7)
    row = obs.to_json()
    assert row[1] == "awning-tricycle"
    back = TrackObservation.from_json(row)
    assert back.category is Category.AWNING_TRICYCLE and back.to_json() == row
    # A name or a raw id from a caller becomes the category once, on construction.
    assert TrackObservation(3, "car", np.zeros(2), np.ones(4), 0.5).category is Category.CAR
    assert TrackObservation(3, -1, np.zeros(2), np.ones(4), 0.5).category is Category.UNKNOWN


def test_a_track_observation_keeps_its_interpolated_flag_through_json():
    o = TrackObservation(
        3, "car", np.array([1.0, 2.0]), np.array([0.0, 0.0, 2.0, 2.0]), 0.4, 7, True
    )
    a = o.to_json()
    assert a[-1] == 1 and TrackObservation.from_json(a).interpolated
    old = a[:10]  # measurements.jsonl written before the flag: a measured box
    assert not TrackObservation.from_json(old).interpolated
    with pytest.raises(ValueError, match="interpolated must be 0 or 1"):
        TrackObservation.from_json([*old, 2])
