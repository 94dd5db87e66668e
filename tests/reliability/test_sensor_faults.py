"""Issue 14: flights without a sensor, or with a faulty one, run and say so in summary.json.

Tiny simulated flights (2 s, 320x180) with their log rewritten: no GPS, no barometer, no
attitude for a stretch, a log shorter than the video; and the simulator's own faults (a
barometer step, a GPS glitch, frozen frames, a burst of false positives).  Each run
completes and names the missing or faulty sensor in ``summary.json``'s ``faults``.  How far
the estimate is off during and after a fault is ``benchmarks.faults``'s.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from eyesky.pipeline import run_flight
from eyesky.sim import simulate_flight
from eyesky.sim.faults import Fault

FRAMES, FPS, W, H = 60, 30.0, 320, 180  # the VO starts tracking within the 2 s
VIDEO_END = (FRAMES - 1) / FPS

GPS_MESSAGES = {"GPS_RAW_INT", "GLOBAL_POSITION_INT", "HOME_POSITION"}


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sensor_faults") / "clean"
    simulate_flight(root, "grass", seed=5, frames=FRAMES, width=W, height=H)
    return root


def _first_frame_time(flight: Path) -> float:
    return float(yaml.safe_load((flight / "flight.yaml").read_text())["first_frame_time"])


def _rewrite_log(flight: Path, keep: Callable[[str, float], bool]) -> None:
    """Keep the log's records for which ``keep(message type, video time)`` holds."""
    from pymavlink import mavutil

    t0 = _first_frame_time(flight)
    path = flight / "telemetry.tlog"
    out = bytearray()
    conn = mavutil.mavlogfile(str(path))
    while (m := conn.recv_msg()) is not None:
        if keep(m.get_type(), m._timestamp - t0):
            out += int(m._timestamp * 1e6).to_bytes(8, "big") + m.get_msgbuf()
    conn.close()
    path.write_bytes(bytes(out))


def _copy(clean: Path, tmp_path: Path) -> Path:
    flight = tmp_path / "flight"
    shutil.copytree(clean, flight)
    return flight


def _run(flight: Path, tmp_path: Path, offline: bool = False) -> dict:
    out = tmp_path / "run"
    run_flight(flight, out, offline=offline)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["frames_done"] == FRAMES
    rows = (out / "tracks.txt").read_text().splitlines()
    assert rows, "no tracks written"
    return summary


def _faults(summary: dict, sensor: str) -> list[dict]:
    return [f for f in summary["faults"] if f["sensor"] == sensor]


@pytest.fixture(scope="module")
def clean_run(clean: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("clean_run")
    _run(clean, out)
    return out / "run"


def _horizontal_sigma(run: Path) -> float:
    """The median east/north standard deviation [m] of the run's objects."""
    from eyesky.io.outputs import read_objects

    sigma = np.array([o.sigma[:2] for o in read_objects(run / "objects.csv")])
    assert len(sigma) and np.isfinite(sigma).all()
    return float(np.median(sigma))


def test_clean_flight_reports_no_fault(clean_run: Path) -> None:
    assert json.loads((clean_run / "summary.json").read_text())["faults"] == []


@pytest.mark.parametrize("offline", [False, True], ids=["online", "offline"])
def test_no_gps(clean: Path, clean_run: Path, tmp_path: Path, offline: bool) -> None:
    flight = _copy(clean, tmp_path)
    _rewrite_log(flight, lambda kind, t: kind not in GPS_MESSAGES)
    s = _run(flight, tmp_path, offline)
    (f,) = _faults(s, "gps")
    assert (f["kind"], f["start_s"], f["end_s"]) == (
        "missing",
        0.0,
        pytest.approx(VIDEO_END, abs=1e-3),
    )
    assert s["telemetry"]["gps"] == 0 and s["telemetry"]["home"] is None
    # honest about it: without GPS the objects' horizontal uncertainty grows (measured 2.5 m
    # clean, 4.0 m without GPS, online and offline)
    assert _horizontal_sigma(tmp_path / "run") > 1.3 * _horizontal_sigma(clean_run)


def test_no_barometer(clean: Path, tmp_path: Path) -> None:
    flight = _copy(clean, tmp_path)
    _rewrite_log(flight, lambda kind, t: kind != "SCALED_PRESSURE")
    flight.joinpath("flight.yaml").write_text(
        flight.joinpath("flight.yaml").read_text().replace("reference: first", "reference: 1013.25")
    )
    s = _run(flight, tmp_path)
    (f,) = _faults(s, "baro")
    assert f["kind"] == "missing" and s["telemetry"]["baro"] == 0


def test_no_attitude_for_a_stretch(clean: Path, tmp_path: Path) -> None:
    flight = _copy(clean, tmp_path)
    _rewrite_log(flight, lambda kind, t: not (kind == "ATTITUDE" and 0.4 <= t < 1.0))
    s = _run(flight, tmp_path)
    (f,) = _faults(s, "attitude")
    assert f["kind"] == "dropout"
    assert f["start_s"] == pytest.approx(0.4, abs=0.05) and f["end_s"] == pytest.approx(
        1.0, abs=0.05
    )
    # the frames inside the gap have no attitude: no sample there, not a line drawn across
    assert s["telemetry"]["frames_without_telemetry"] >= 15


def test_log_shorter_than_the_video(clean: Path, tmp_path: Path) -> None:
    flight = _copy(clean, tmp_path)
    _rewrite_log(flight, lambda kind, t: t < 0.7 * VIDEO_END)
    s = _run(flight, tmp_path)
    assert {f["sensor"] for f in s["faults"] if f["kind"] == "missing"} == {
        "baro",
        "attitude",
        "gps",
    }
    for f in s["faults"]:
        assert f["start_s"] == pytest.approx(0.7 * VIDEO_END, abs=0.2)
        assert f["end_s"] == pytest.approx(VIDEO_END, abs=1e-3)


def test_a_first_frame_time_2_s_late_runs_and_says_where_the_log_ends(
    clean: Path, tmp_path: Path
) -> None:
    """The manifest's first_frame_time 2 s late, trusted as given (``clock_sync: manifest``):
    the frames read telemetry 2 s on, past the log's end for the last of them.  This crashed
    the estimator (a write into gtsam's read-only translation); now the run completes and
    names the stretch without telemetry."""
    flight = _copy(clean, tmp_path)
    manifest = flight / "flight.yaml"
    doc = yaml.safe_load(manifest.read_text())
    doc["first_frame_time"] = float(doc["first_frame_time"]) + 2.0
    doc["clock_sync"] = "manifest"
    manifest.write_text(yaml.safe_dump(doc))
    s = _run(flight, tmp_path)
    missing = [f for f in s["faults"] if f["kind"] == "missing"]
    assert missing, s["faults"]
    assert all(f["end_s"] == pytest.approx(VIDEO_END, abs=1e-3) for f in missing)


@pytest.mark.parametrize(
    "fault, sensor, kind",
    [
        (Fault("baro_step", 0.5, 0.5, 50.0), "baro", "step"),
        (Fault("gps_glitch", 0.5, 0.5, 100.0), "gps", "jump"),
        (Fault("yaw_bias", 0.5, 0.5, 10.0), "attitude", "step"),
        (Fault("clock_offset", 0.0, 0.0, 0.5), "telemetry", "clock_offset"),
        (Fault("dropped_frames", 0.5, 0.3), "camera", "frozen"),
        (Fault("false_positives", 0.5, 0.5), "detections", "burst"),
    ],
    ids=lambda x: x.kind if isinstance(x, Fault) else None,
)
def test_simulated_fault_is_reported(tmp_path: Path, fault: Fault, sensor: str, kind: str) -> None:
    flight = tmp_path / "flight"
    simulate_flight(flight, "grass", seed=5, frames=FRAMES, width=W, height=H, faults=[fault])
    s = _run(flight, tmp_path)
    found = [f for f in _faults(s, sensor) if f["kind"] == kind]
    assert len(found) == 1, s["faults"]
    if kind != "clock_offset":
        f, tol = found[0], 0.21 if sensor == "gps" else 0.1  # 5 Hz GPS
        assert f["start_s"] == pytest.approx(fault.start_s, abs=tol)
        assert f["end_s"] == pytest.approx(fault.end_s, abs=tol)
    else:  # the triggers' frame times used: first_frame_time was 0.5 s late
        assert s["telemetry"]["clock_correction_s"] == pytest.approx(-0.5, abs=1e-3)
    assert np.isfinite(s["timings_s"]["total"])


def test_clock_offset_corrected_by_the_camera_triggers(clean: Path, tmp_path: Path) -> None:
    """A first_frame_time 0.5 s late reads the clean flight's telemetry at every frame once
    the triggers correct it; ``clock_sync: manifest`` keeps the manifest's time."""
    from eyesky.io.flight import frame_telemetry, load_flight

    flight = tmp_path / "flight"
    fault = Fault("clock_offset", 0.0, 0.0, 0.5)
    simulate_flight(flight, "grass", seed=5, frames=FRAMES, width=W, height=H, faults=[fault])
    truth = frame_telemetry(load_flight(clean), FRAMES, FPS)
    fl = load_flight(flight)
    assert fl.clock_correction_s == pytest.approx(-0.5, abs=1e-3)
    got = frame_telemetry(fl, FRAMES, FPS)
    for name in ("attitude", "baro_alt", "gps_enu"):
        np.testing.assert_allclose(getattr(got, name), getattr(truth, name), atol=1e-4)
    (f,) = [f for f in fl.faults if f.kind == "clock_offset"]
    assert "corrected by -0.500 s" in f.detail

    manifest = flight / "flight.yaml"
    manifest.write_text(manifest.read_text() + "clock_sync: manifest\n")
    fl = load_flight(flight)
    assert fl.clock_correction_s == 0.0
    (f,) = [f for f in fl.faults if f.kind == "clock_offset"]
    assert "not corrected" in f.detail
    late = frame_telemetry(fl, FRAMES, FPS)
    assert np.max(np.abs(late.baro_alt - truth.baro_alt)) > 0.1  # read 0.5 s late


def test_pure_rotation_is_no_baseline_and_its_vo_steps_are_not_used(tmp_path: Path) -> None:
    """A hover while yawing 60 deg away and back: reported as the camera's no_baseline, and
    the frames in it reach the estimator without a VO step (telemetry bridges them)."""
    flight = tmp_path / "flight"
    fault = Fault("pure_rotation", 1.5, 2.0)
    simulate_flight(flight, "grass", seed=5, frames=150, width=W, height=H, faults=[fault])
    out = tmp_path / "run"
    run_flight(flight, out)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "complete"
    (f,) = [f for f in _faults(s, "camera") if f["kind"] == "no_baseline"]
    # from a second into the hover's first 5 deg of turn to the flight resuming after it
    assert fault.start_s < f["start_s"] < fault.start_s + 1.0
    assert fault.end_s - 0.5 < f["end_s"] < fault.end_s + 1.0
    rows = [json.loads(x) for x in (out / "measurements.jsonl").read_text().splitlines()]
    inside = [r for r in rows if f["start_s"] <= r["time"] <= f["end_s"]]
    assert len(inside) > 20 and all(r["vo"] is None for r in inside)
    assert any(r["vo"] is not None for r in rows if r["time"] > f["end_s"] + 0.5)


#: The kinds ``test_simulated_fault_is_reported`` leaves out, all in one 3 s flight (one run,
#: not seven): each window and the (sensor, kind) in summary.json that must report it.
MORE_FAULTS = [
    (Fault("no_detections", 0.2, 1.2), "detections", "missing"),
    (Fault("blur", 0.2, 0.3), "camera", "low_detail"),
    (Fault("whiteout", 0.7, 0.3), "camera", "overexposed"),
    (Fault("baro_dropout", 0.5, 1.0), "baro", "dropout"),
    (Fault("dropped_frames", 1.5, 1.0), "camera", "frozen"),  # 30 frames
    (Fault("gps_loss", 1.6, 1.0), "gps", "dropout"),
    (Fault("textureless", 2.6, 0.3), "camera", "low_detail"),
]


def test_the_other_simulated_faults_are_reported_in_one_run(tmp_path: Path) -> None:
    flight = tmp_path / "flight"
    faults = [f for f, _, _ in MORE_FAULTS]
    simulate_flight(flight, "grass", seed=5, frames=90, width=W, height=H, faults=faults)
    out = tmp_path / "run"
    run_flight(flight, out)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "complete" and s["frames_done"] == 90
    assert (out / "tracks.txt").read_text().strip(), "no tracks written"
    for fault, sensor, kind in MORE_FAULTS:
        tol = 0.21 if sensor == "gps" else 0.1  # 5 Hz GPS
        found = [
            f
            for f in _faults(s, sensor)
            if f["kind"] == kind and abs(f["start_s"] - fault.start_s) <= tol
        ]
        assert len(found) == 1, (fault, s["faults"])
        assert found[0]["end_s"] == pytest.approx(fault.end_s, abs=max(tol, 1.5 / FPS))
