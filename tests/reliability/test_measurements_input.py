"""Issue 14: a bad ``measurements.jsonl`` (what ``eyesky reoptimize`` reads) is one line naming
the file and the line; repeated records are dropped with a warning, records out of order are an
error."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from eyesky.errors import EyeskyError
from eyesky.io.outputs import read_measurements
from eyesky.records import (
    Category,
    FrameMeasurements,
    GroundObservation,
    RelativePose,
    TrackObservation,
)


def record(frame: int, time: float | None = None) -> dict:
    m = FrameMeasurements(
        frame=frame,
        time=(frame - 1) / 30.0 if time is None else time,
        world_R_cam=np.eye(3),
        baro_alt=30.0,
        gps_enu=np.array([1.0, 2.0, 30.0]),
        tracks=(
            TrackObservation(
                3, Category.CAR, np.array([10.0, 20.0]), np.array([5.0, 6, 7, 8]), 0.9, 0
            ),
        ),
        vo=RelativePose(np.eye(4), np.eye(6) * 1e-4),
        ground=(GroundObservation(0, np.array([0.0, -1.0, 0.0]), 30.0, np.eye(3) * 0.01),),
    )
    return json.loads(json.dumps(m.to_json()))


def write(path, records) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def test_good_records_round_trip(tmp_path):
    p = tmp_path / "m.jsonl"
    write(p, [record(k) for k in (1, 2, 3)])
    frames = [FrameMeasurements.from_json(d) for d in read_measurements(p)]
    assert [f.frame for f in frames] == [1, 2, 3]
    assert frames[0].tracks[0].category == Category.CAR and frames[0].vo is not None
    np.testing.assert_allclose(frames[2].ground[0].covariance, np.eye(3) * 0.01)


def test_nulls_written_for_nan_read_back_as_missing(tmp_path):
    r = record(1)
    r["world_R_cam"][0][0] = None  # the writer's NaN
    r["baro_alt"] = None
    p = tmp_path / "m.jsonl"
    write(p, [r])
    (d,) = read_measurements(p)
    m = FrameMeasurements.from_json(d)
    assert m.world_R_cam is None and m.baro_alt is None


def _broken(change):
    r = record(2)
    change(r)
    return r


BAD = [
    ("missing frame", lambda r: r.pop("frame"), "line 2: not a measurement record: missing key"),
    ("missing time", lambda r: r.pop("time"), "missing key 'time'"),
    ("frame a string", lambda r: r.update(frame="2"), "frame: expected an integer, got '2'"),
    ("frame 0", lambda r: r.update(frame=0), "frame: expected a frame number >= 1"),
    ("time a list", lambda r: r.update(time=[1]), "time: expected a number"),
    ("time null", lambda r: r.update(time=None), "time: expected a finite number"),
    ("R 2x2", lambda r: r.update(world_R_cam=[[1, 0], [0, 1]]), "world_R_cam: expected 3x3"),
    ("gps text", lambda r: r.update(gps_enu="here"), "gps_enu: expected 3 numbers"),
    ("tracks a dict", lambda r: r.update(tracks={}), "tracks: expected a list"),
    ("track short", lambda r: r["tracks"][0].__delitem__(slice(9, None)), "tracks[0]: expected"),
    ("track flag 2", lambda r: r["tracks"][0].__setitem__(10, 2), "interpolated must be 0 or 1"),
    ("track id text", lambda r: r["tracks"][0].__setitem__(0, "x"), "tracks[0] id"),
    ("track uv text", lambda r: r["tracks"][0].__setitem__(2, "u"), "tracks[0] uv"),
    ("category list", lambda r: r["tracks"][0].__setitem__(1, []), "category must be a name"),
    ("vo a list", lambda r: r.update(vo=[1]), "vo: expected a JSON object"),
    ("vo no cov", lambda r: r["vo"].pop("covariance"), "missing key 'vo.covariance'"),
    ("vo 3x3", lambda r: r["vo"].update(prev_T_cur=np.eye(3).tolist()), "vo.prev_T_cur"),
    ("ground str", lambda r: r.update(ground=["x"]), "ground[0]: expected a JSON object"),
    ("ground no h", lambda r: r["ground"][0].pop("height"), "missing key 'ground[0].height'"),
    ("ground cov", lambda r: r["ground"][0].update(covariance=[1]), "ground[0].covariance"),
    ("a list", lambda r: None, "line 2: not a measurement record: record: expected a JSON"),
]


@pytest.mark.parametrize("name, change, message", BAD, ids=[b[0] for b in BAD])
def test_bad_record_names_file_line_and_key(tmp_path, name, change, message):
    p = tmp_path / "m.jsonl"
    bad = [1, 2] if name == "a list" else _broken(change)
    write(p, [record(1), bad, record(3)])
    with pytest.raises(EyeskyError) as e:
        list(read_measurements(p))
    msg = str(e.value)
    assert message in msg and msg.startswith(str(p)) and "\n" not in msg


def test_repeated_records_are_dropped_with_a_warning(tmp_path, caplog):
    p = tmp_path / "m.jsonl"
    write(p, [record(1), record(1), record(2), record(2), record(3)])
    with caplog.at_level(logging.WARNING):
        assert [d["frame"] for d in read_measurements(p)] == [1, 2, 3]
    assert "2 records repeat an earlier frame" in caplog.text


def test_a_file_appended_twice_reads_once(tmp_path, caplog):
    p = tmp_path / "m.jsonl"
    write(p, [record(k) for k in (1, 2, 3)] * 2)
    with caplog.at_level(logging.WARNING):
        assert [d["frame"] for d in read_measurements(p)] == [1, 2, 3]
    assert "3 records repeat" in caplog.text


def test_reversed_records_are_an_error(tmp_path):
    p = tmp_path / "m.jsonl"
    write(p, [record(k) for k in (3, 2, 1)])
    with pytest.raises(EyeskyError, match="line 2: frame 2 after frame 3") as e:
        list(read_measurements(p))
    assert "\n" not in str(e.value)


def test_time_going_back_is_an_error(tmp_path):
    p = tmp_path / "m.jsonl"
    write(p, [record(1, 0.0), record(2, 0.5), record(3, 0.5)])
    with pytest.raises(EyeskyError, match="line 3: time 0.5 s of frame 3 is not after 0.5 s"):
        list(read_measurements(p))


@pytest.mark.parametrize(
    "raw, message",
    [
        (b'{"frame": 1, "time": 0.0}\n\xff\n', "line 2: not UTF-8 text"),
        (b'{"frame": 1, "time": 0.0}\n{"frame": 1' + b"0" * 5000 + b"}\n", "line 2: not valid"),
        (b'{"frame": 1, "time": 0.0}\n' + b"[" * 100_000 + b"\n", "line 2: not valid JSON"),
    ],
    ids=["non-utf8", "5000-digit int", "deep"],
)
def test_unreadable_lines(tmp_path, raw, message):
    p = tmp_path / "m.jsonl"
    p.write_bytes(raw)
    with pytest.raises(EyeskyError, match=message):
        list(read_measurements(p))
