from __future__ import annotations

import json
import math

import numpy as np
import pytest

from eyesky.errors import EyeskyError
from eyesky.frontend.ground import cell_extent, region_of
from eyesky.io.outputs import (
    GROUND_COVARIANCE_AXES,
    ComponentsSummary,
    GroundMap,
    GroundPlaneRecord,
    ObjectEstimate,
    RunSummary,
    RunWriter,
    TelemetrySummary,
    attach_world,
    clean_json,
    ground_map,
    read_ground,
    read_json,
    read_measurements,
    read_objects,
    read_objects_3d,
    read_summary,
    read_tum,
    write_ground,
    write_json_atomic,
    write_objects_3d,
    write_tum,
)
from eyesky.records import (
    Boxes,
    Camera,
    EstimatorSummary,
    FrameEstimate,
    GeoPoint,
    GroundPlane,
    ObjectState,
    SensorFault,
    Trajectory,
)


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
            tracks,
            [obj],
            (0.0, np.zeros(3), np.array([0, 0, 0, 1.0])),
            {"frame": 1, "time": 0.0, "x": np.nan},
        )
        # Written and flushed before close: a killed run keeps it.
        assert "1,1,1.00,2.00" in (out / "tracks.txt").read_text()
        write_json_atomic(out / "summary.json", clean_json({"frames_done": 1, "bad": np.nan}))
    objs = read_objects(out / "objects.csv")
    assert len(objs) == 1 and objs[0].category == "car" and np.isnan(objs[0].sigma).all()
    assert objs[0].geodetic is None and objs[0].range_m == pytest.approx(30.0)
    assert read_json(out / "summary.json") == {"frames_done": 1, "bad": None}
    assert list(read_measurements(out / "measurements.jsonl")) == [
        {"frame": 1, "time": 0.0, "x": None}
    ]
    assert len(read_tum(out / "camera.tum")) == 1


def test_measurements_tolerate_a_cut_last_line(tmp_path):
    p = tmp_path / "m.jsonl"
    p.write_text(json.dumps({"frame": 1, "time": 0.0}) + "\n" + '{"frame": 2, "tr')
    assert [r["frame"] for r in read_measurements(p)] == [1]
    p.write_text('{"frame": 1\n{"frame": 2}\n')
    with pytest.raises(EyeskyError, match="line 1"):
        list(read_measurements(p))


#: The cell east 96..108 m, north 0..12 m (12 m cells).
CELL_8_0 = region_of(8, 0)


def _sloped_plane(region: int = CELL_8_0, extent=(96.0, 0.0, 108.0, 12.0)) -> GroundPlaneRecord:
    s = math.sin(math.radians(5.0))
    return GroundPlaneRecord(
        region=region,
        t_start=0.5,
        t_end=12.25,
        normal=np.array([s, 0.0, math.sqrt(1.0 - s * s)]),
        point=np.array([100.0, 0.0, 2.0]),
        covariance=np.diag([1e-4, 2e-4, 0.09]) + 1e-6,
        extent=extent,
    )


def _same_plane(a: GroundPlaneRecord, b: GroundPlaneRecord) -> bool:
    return (
        (a.region, a.t_start, a.t_end, a.extent) == (b.region, b.t_start, b.t_end, b.extent)
        and np.array_equal(a.normal, b.normal)
        and np.array_equal(a.point, b.point)
        and (a.covariance is None) == (b.covariance is None)
        and (a.covariance is None or np.array_equal(a.covariance, b.covariance))
    )


def test_ground_map_round_trips_through_json_and_the_file(tmp_path):
    local = GroundMap("local_planes", (_sloped_plane(), _sloped_plane(region=0, extent=None)))
    assert local.planes[0].extent == cell_extent(CELL_8_0, 12.0)
    flat = GroundMap.flat(1.5, 0.0, 3.0)
    for ground in (local, flat):
        d = ground.to_json()
        back = GroundMap.from_json(json.loads(json.dumps(d)))
        assert back.model == ground.model and len(back.planes) == len(ground.planes)
        assert all(_same_plane(a, b) for a, b in zip(back.planes, ground.planes, strict=True))
        write_ground(tmp_path / "ground.json", ground)
        again = read_ground(tmp_path / "ground.json")
        assert again.model == ground.model
        assert all(_same_plane(a, b) for a, b in zip(again.planes, ground.planes, strict=True))
    # The keys the pipeline has always written, plus the extent.
    p = local.to_json()["planes"][0]
    assert set(p) == {
        "region", "t_start", "t_end", "normal", "point", "height", "covariance",
        "covariance_axes", "extent",
    }  # fmt: skip
    assert p["height"] == 2.0 and p["extent"] == [96.0, 0.0, 108.0, 12.0]
    assert p["covariance_axes"] == list(GROUND_COVARIANCE_AXES)
    assert flat.planes[0].region == 0 and flat.planes[0].extent is None
    assert flat.planes[0].up_at(np.array([-50.0, 70.0]), np.array([3.0, -9.0])) == pytest.approx(
        1.5
    )
    # A plane passes through its point: 5° about north through (100, 0, 2).
    assert local.planes[0].up_at(100.0, 0.0) == pytest.approx(2.0)
    assert local.planes[0].up_at(0.0, 0.0) == pytest.approx(2.0 + 100 * math.tan(math.radians(5)))


def test_ground_reads_the_files_the_first_pipeline_wrote(tmp_path):
    # No extent (everywhere), and the flat model without covariance_axes.
    path = tmp_path / "ground.json"
    flat = {"region": 0, "t_start": 0.0, "t_end": 1.0, "normal": [0.0, 0.0, 1.0]}
    flat |= {"height": 0.5, "point": [0.0, 0.0, 0.5], "covariance": None}
    path.write_text(json.dumps({"model": "flat", "planes": [flat]}))
    ground = read_ground(path)
    assert ground.model == "flat" and ground.planes[0].extent is None
    assert ground.planes[0].height == 0.5 and ground.planes[0].covariance is None


def test_ground_record_normalises_the_normal_up_and_rejects_bad_values():
    p = GroundPlaneRecord(3, 0.0, 1.0, np.array([0.0, 0.0, -2.0]), np.zeros(3))
    assert np.array_equal(p.normal, [0.0, 0.0, 1.0]) and not p.normal.flags.writeable
    bad = [
        {"normal": np.zeros(3)},
        {"normal": np.array([0.0, np.nan, 1.0])},
        {"point": np.zeros(2)},
        {"region": -1},
        {"region": 1.5},
        {"t_start": 2.0},
        {"covariance": np.eye(2)},
        {"extent": (10.0, 0.0, 0.0, 12.0)},
    ]
    for change in bad:
        kw = {"region": 3, "t_start": 0.0, "t_end": 1.0, "normal": [0, 0, 1], "point": [0, 0, 0]}
        with pytest.raises(ValueError):
            GroundPlaneRecord(**(kw | change))
    with pytest.raises(ValueError, match="model"):
        GroundMap("local", ())  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{", "not valid JSON"),
        ("[]", "not a ground map: must be a JSON object"),
        ('{"model": "local", "planes": []}', "model must be one of"),
        ('{"model": "flat"}', "planes must be a list"),
        ('{"model": "flat", "planes": ["x"]}', "plane 0: a plane must be a JSON object"),
        ('{"model": "flat", "planes": [{"region": "a"}]}', "plane 0: region must be an integer"),
        ("PLANE", "plane 1: normal must be a list of 3 finite numbers"),
        ("PLANE_CENTRE", "plane 1: point must be a list of 3 finite numbers"),
        ("PLANE_HEIGHT", "plane 1: height 5.0 is not the up of point"),
        ("PLANE_AXES", "plane 1: covariance_axes must be"),
        ("PLANE_EXTENT", "plane 1: extent must be a list of 4 finite numbers"),
        ("PLANE_TIME", "plane 1: t_end must be a finite number"),
    ],
)
def test_bad_ground_file_is_a_one_line_error_naming_it(tmp_path, text, message):
    good = _sloped_plane().to_json()
    if text.startswith("PLANE"):
        bad = dict(good)
        if text == "PLANE":
            bad["normal"] = [0.0, 1.0]
        elif text == "PLANE_CENTRE":  # the invented layout the map used to read
            del bad["point"]
            bad["centre"] = [100.0, 0.0]
        elif text == "PLANE_HEIGHT":
            bad["height"] = 5.0
        elif text == "PLANE_AXES":
            bad["covariance_axes"] = ["height_m", "tilt_east_rad", "tilt_north_rad"]
        elif text == "PLANE_EXTENT":
            bad["extent"] = {"east": [0, 12], "north": [0, 12]}
        else:
            bad["t_end"] = None
        text = json.dumps({"model": "local_planes", "planes": [good, bad]})
    path = tmp_path / "ground.json"
    path.write_text(text)
    with pytest.raises(EyeskyError) as e:
        read_ground(path)
    assert str(e.value).startswith(f"{path}: ") and message in str(e.value)
    assert "\n" not in str(e.value)
    with pytest.raises(EyeskyError, match="file not found"):
        read_ground(tmp_path / "nowhere.json")


def _summary(**kw) -> RunSummary:
    base = dict(
        flight="/f",
        status="complete",
        mode="online",
        frames_done=30,
        frames_total=45,
        frames_written=28,
        tracks=3,
        camera=Camera(480, 270, 300.0, 301.0, 239.5, 134.5, (0.1, 0.0, 0.0, 0.0, 0.0)),
        config={"localizer": {"method": "joint"}},
        timings_s={"load": 0.5, "vo": 1.5, "tracking": 0.0, "total": 3.0},
        detections=99,
        telemetry=TelemetrySummary("/f/t.tlog", 10, 20, 5, (47.0, 8.0, 400.0), 1),
        components=ComponentsSummary("svo", None, 2, "tnt", "joint", "joint"),
        estimator=EstimatorSummary(0, 1, 12.5, None),
        eyesky_version="9.9",
    )
    return RunSummary(**{**base, **kw})


def test_run_summary_round_trips(tmp_path):
    s = _summary()
    RunWriter(tmp_path / "run").summary(s)
    assert read_summary(tmp_path / "run" / "summary.json") == s
    d = read_json(tmp_path / "run" / "summary.json")
    # What summary.json adds for its readers: frames per second, per stage and end to end.
    assert d["fps"] == {"end_to_end": 10.0, "vo": 20.0, "tracking": None}
    assert d["ms_per_frame"] == {"vo": 50.0, "tracking": 0.0, "total": 100.0}
    assert d["last_frame"] == 28 and d["telemetry"]["home"] == [47.0, 8.0, 400.0]
    assert "source_run" not in d  # reoptimize's keys only when they are set
    re = _summary(source_run="/r", seconds_per_minute_of_flight=2.0, estimator=None)
    RunWriter(tmp_path / "re").summary(re)
    assert read_summary(tmp_path / "re" / "summary.json") == re


def test_run_summary_faults_round_trip_and_older_files_have_none(tmp_path):
    faults = (
        SensorFault("baro", "step", 4.0, 6.0, "the barometer jumped 49.8 m and back"),
        SensorFault("camera", "vo_lost", 7.5, 8.2),
    )
    s = _summary(faults=faults)
    RunWriter(tmp_path / "run").summary(s)
    assert read_summary(tmp_path / "run" / "summary.json") == s
    d = read_json(tmp_path / "run" / "summary.json")
    assert d["faults"][0] == {
        "sensor": "baro",
        "kind": "step",
        "start_s": 4.0,
        "end_s": 6.0,
        "detail": "the barometer jumped 49.8 m and back",
    }
    del d["faults"]  # written before faults existed
    write_json_atomic(tmp_path / "old.json", d)
    assert read_summary(tmp_path / "old.json").faults == ()
    d["faults"] = [{"sensor": "baro"}]
    write_json_atomic(tmp_path / "bad.json", d)
    with pytest.raises(EyeskyError, match="bad faults entry"):
        read_summary(tmp_path / "bad.json")


def test_a_bad_summary_is_one_clear_error(tmp_path):
    p = tmp_path / "summary.json"
    write_json_atomic(p, {"status": "complete"})
    with pytest.raises(EyeskyError, match="summary.json.*no camera intrinsics"):
        read_summary(p)
    d = _summary().to_json()
    del d["frames_done"]
    write_json_atomic(p, d)
    with pytest.raises(EyeskyError, match="summary.json.*missing key"):
        read_summary(p)


def test_run_writer_writes_an_estimate_and_keeps_its_planes(tmp_path):
    plane = GroundPlane(CELL_8_0, np.array([0.0, 0.0, 1.0]), np.array([100.0, 5.0, 2.0]), None)
    objs = (
        ObjectState(
            7,
            "car",
            np.array([10.0, 20.0, 0.5]),
            np.diag([1.0, 4.0, 0.25]),
            np.zeros(3),
            30.0,
            np.array([1.0, 2.0, 3.0, 4.0]),
            0.9,
        ),
        ObjectState(
            8,
            "pedestrian",
            np.full(3, np.nan),
            None,
            np.zeros(3),
            np.nan,
            np.array([5.0, 6.0, 7.0, 8.0]),
            0.8,
        ),
    )
    pose = np.eye(4)
    pose[:3, 3] = [1.0, 2.0, 30.0]
    with RunWriter(tmp_path) as w:
        w.estimate(FrameEstimate(3, 0.1, pose, objs, (plane,)), GeoPoint(47.0, 8.0, 400.0))
        w.estimate(FrameEstimate(4, 0.13, None, ()), None)
        assert w.last_frame == 4 and w.ground_planes == (plane,)
    rows = read_objects(tmp_path / "objects.csv")
    assert [o.id for o in rows] == [7]  # no 3D, no objects.csv row; tracks.txt has both
    assert np.allclose(rows[0].sigma, [1.0, 2.0, 0.5]) and rows[0].geodetic is not None
    tracks = [line.split(",") for line in (tmp_path / "tracks.txt").read_text().splitlines()]
    assert [r[1] for r in tracks] == ["7", "8"]
    assert float(tracks[0][7]) == 10.0 and tracks[1][7] == ""
    assert len(read_tum(tmp_path / "camera.tum")) == 1  # frame 4 has no pose
    gm = ground_map(w.ground_planes, np.array([0.0, 1.5]), 12.0)
    assert gm.model == "local_planes" and gm.planes[0].extent == (96.0, 0.0, 108.0, 12.0)
    flat = ground_map(w.ground_planes, np.array([0.0]), 12.0, 1.5, flat=True)
    assert flat.model == "flat" and flat.planes[0].height == 1.5
    nan_cov = GroundPlane(CELL_8_0, plane.world_n, plane.world_point, np.full((3, 3), np.nan))
    bad = GroundPlane(CELL_8_0 + 1, np.full(3, np.nan), plane.world_point, None)
    gm = ground_map((nan_cov, bad), np.array([0.0]), 12.0)  # never fails mid-run
    assert len(gm.planes) == 1 and gm.planes[0].covariance is None
    assert (
        ground_map((bad,), np.array([0.0]), 12.0, 0.7).to_json()
        == GroundMap.flat(0.7, 0, 0).to_json()
    )
