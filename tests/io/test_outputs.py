from __future__ import annotations

import json

import numpy as np
import pytest

from eyesky.errors import EyeskyError
from eyesky.io.outputs import (
    ObjectEstimate,
    RunWriter,
    attach_world,
    read_json,
    read_measurements,
    read_objects,
    read_objects_3d,
    read_tum,
    write_objects_3d,
    write_tum,
)
from eyesky.records import Boxes, Trajectory


def test_tum_round_trip(tmp_path, rng):
    from scipy.spatial.transform import Rotation

    R = Rotation.random(10, random_state=3).as_matrix()
    tr = Trajectory.from_matrices(np.arange(10) / 30.0, R, rng.normal(size=(10, 3)) * 20)
    write_tum(tmp_path / "c.tum", tr)
    back = read_tum(tmp_path / "c.tum")
    np.testing.assert_allclose(back.t, tr.t, atol=1e-6)
    np.testing.assert_allclose(back.world_p_cam, tr.world_p_cam, atol=1e-6)
    np.testing.assert_allclose(back.world_R_cam, R, atol=1e-7)


def test_bad_tum(tmp_path):
    (tmp_path / "a.tum").write_text("0 1 2 3\n")
    with pytest.raises(EyeskyError, match="8 columns"):
        read_tum(tmp_path / "a.tum")
    (tmp_path / "b.tum").write_text("0 1 2 nan 0 0 0 1\n")
    with pytest.raises(EyeskyError, match="NaN"):
        read_tum(tmp_path / "b.tum")


def test_objects_3d_round_trip(tmp_path, rng):
    b = Boxes.from_arrays(
        frame=[1, 1, 2], id=[4, 5, 4], ltwh=np.ones((3, 4)), category=[1, 4, 1]
    ).with_world(rng.normal(size=(3, 3)))
    write_objects_3d(tmp_path / "o.csv", b)
    objs = read_objects_3d(tmp_path / "o.csv")
    assert objs[(1, 5)][0] == "car"
    np.testing.assert_allclose(objs[(2, 4)][1], b.world[2], atol=1e-4)
    again = attach_world(b.with_world(np.full((3, 3), np.nan)), objs)
    np.testing.assert_allclose(again.world, b.world, atol=1e-4)


def test_run_writer_streams_and_reads_back(tmp_path):
    out = tmp_path / "run"
    tracks = Boxes.from_arrays(
        frame=[1, 1], id=[1, 2], ltwh=[[1, 2, 3, 4], [5, 6, 7, 8]], score=[0.9, 0.8]
    ).with_world([[1.0, 2.0, 0.0], [np.nan] * 3])
    obj = ObjectEstimate(1, 0.0, 1, "car", np.array([1.0, 2.0, 0.0]), np.full(3, np.nan), 30.0)
    with RunWriter(out) as w:
        w.frame(
            tracks, [obj], (0.0, np.zeros(3), np.array([0, 0, 0, 1.0])), {"frame": 1, "x": np.nan}
        )
        # Written and flushed before close: a killed run keeps it.
        assert "1,1,1.00,2.00" in (out / "tracks.txt").read_text()
        w.summary({"frames_done": 1, "bad": float("nan")})
    objs = read_objects(out / "objects.csv")
    assert len(objs) == 1 and objs[0].category == "car" and np.isnan(objs[0].sigma).all()
    assert objs[0].geodetic is None and objs[0].range_m == pytest.approx(30.0)
    assert read_json(out / "summary.json") == {"frames_done": 1, "bad": None}
    assert list(read_measurements(out / "measurements.jsonl")) == [{"frame": 1, "x": None}]
    assert len(read_tum(out / "camera.tum")) == 1


def test_measurements_tolerate_a_cut_last_line(tmp_path):
    p = tmp_path / "m.jsonl"
    p.write_text(json.dumps({"frame": 1}) + "\n" + '{"frame": 2, "tr')
    assert [r["frame"] for r in read_measurements(p)] == [1]
    p.write_text('{"frame": 1\n{"frame": 2}\n')
    with pytest.raises(EyeskyError, match="line 1"):
        list(read_measurements(p))
