"""Issue 14: a video and a log that do not overlap are one clear line; a partial overlap, a log
without attitude and odd-but-valid detections are warned about and counted in summary.json."""

from __future__ import annotations

import json
import logging
import shutil
import struct

import numpy as np
import pytest
from pymavlink import mavutil

from eyesky.cli.main import main
from eyesky.errors import TelemetryError
from eyesky.io.flight import load_flight
from eyesky.io.outputs import read_objects, read_summary
from eyesky.sim import simulate_flight

FRAMES = 30


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    root = tmp_path_factory.mktemp("overlap")
    simulate_flight(root / "flight", scene="grass", seed=1, frames=FRAMES, width=480, height=270)
    return root / "flight"


def _copy(flight, tmp_path, name="f", shift_s=0.0):
    """A copy of ``flight`` whose frame 1 is ``shift_s`` later on the log's clock."""
    dst = tmp_path / name
    shutil.copytree(flight, dst)
    if shift_s:
        m = dst / "flight.yaml"
        lines = m.read_text().splitlines()
        for i, line in enumerate(lines):
            if line.startswith("first_frame_time:"):
                lines[i] = f"first_frame_time: {float(line.split(':')[1]) + float(shift_s)!r}"
        m.write_text("\n".join(lines) + "\n")
    return dst


def _one_line(capsys, code, *words):
    err = capsys.readouterr().err.strip().splitlines()
    errors = [e for e in err if e.startswith("eyesky: error:")]
    assert code == 1 and len(errors) == 1 and "Traceback" not in "\n".join(err), err
    for w in words:
        assert w in errors[0], errors[0]


@pytest.mark.parametrize("shift_s", [3600.0, -3600.0])
def test_no_overlap_is_one_line_naming_the_files(flight, tmp_path, capsys, shift_s):
    f = _copy(flight, tmp_path, shift_s=shift_s)
    code = main(["run", str(f), "--out", str(tmp_path / "run")])
    _one_line(capsys, code, "does not overlap the log", str(f / "frames"), "telemetry.tlog")
    assert not (tmp_path / "run").exists()  # refused before anything is written


def test_a_dataflash_log_on_the_boot_clock_says_so(flight, tmp_path, shared_data, capsys):
    f = _copy(flight, tmp_path)
    shutil.copy(
        shared_data / "ardupilot_erle_flight_logs" / "pxf_copter_6-11-2014_Loiter_RTL.bin",
        f / "telemetry.bin",
    )
    m = f / "flight.yaml"
    m.write_text(m.read_text().replace("telemetry: telemetry.tlog", "telemetry: telemetry.bin"))
    with pytest.raises(TelemetryError) as e:
        load_flight(f)
    assert "first_frame_time is unix time but the log counts seconds since boot" in str(e.value)
    code = main(["run", str(f), "--out", str(tmp_path / "run")])
    _one_line(capsys, code, "telemetry.bin", "seconds since boot")


def test_partial_overlap_and_odd_detections_are_warned_and_counted(flight, tmp_path, caplog):
    loaded = load_flight(flight)
    tel, t0 = loaded.telemetry, loaded.manifest.first_frame_time
    end = max(s.t[-1] for s in (tel.baro, tel.attitude, tel.gps))
    # frame 1 so late that the last 10 frames lie after the log's end (frame 20 half a frame
    # before it)
    shift = (end - t0) - (FRAMES - 10.5) / 30.0
    f = _copy(flight, tmp_path, shift_s=shift)
    # the manifest's time as given: the log's camera triggers would correct the shift
    (f / "flight.yaml").write_text((f / "flight.yaml").read_text() + "clock_sync: manifest\n")
    dets = f / "detections.txt"
    rows = dets.read_text().splitlines()
    extra = [
        *rows[:7],  # seven rows twice
        "3,-1,900.0,50.0,20.0,30.0,0.9,4,0,0",  # centred off the 480x270 image
        "4,-1,-60.0,50.0,20.0,30.0,0.9,4,0,0",
        f"{FRAMES + 5},-1,10.0,10.0,20.0,30.0,0.9,4,0,0",  # after the video's last frame
    ]
    dets.write_text("\n".join(rows + extra) + "\n")
    with caplog.at_level(logging.WARNING, logger="eyesky"):
        assert main(["-q", "run", str(f), "--out", str(tmp_path / "run")]) == 0
    log = caplog.text
    assert f"frames {FRAMES - 9}-{FRAMES} (10 of {FRAMES}) lie outside the log" in log
    assert "7 rows repeat an earlier row exactly" in log
    assert "2 of" in log and "boxes lie off the 480x270 image" in log
    assert f"1 detections on frames {FRAMES + 5}, beyond the video's {FRAMES} frames" in log
    s = read_summary(tmp_path / "run" / "summary.json")
    assert s.status == "complete" and s.warnings is not None
    assert s.warnings.frames_outside_log == 10
    assert s.warnings.duplicate_detections == 7
    assert s.warnings.detections_off_image == 2
    assert s.warnings.detections_beyond_video == 1
    assert s.warnings.no_attitude is False
    raw = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert raw["warnings"]["frames_outside_log"] == 10  # the file as outside tools read it
    rows = (tmp_path / "run" / "tracks.txt").read_text().split()
    frames = {int(r.split(",")[0]) for r in rows}
    assert max(frames) == FRAMES  # the frames outside the log keep their 2-D tracks
    # Without telemetry there the joint localiser has VO alone: it says so, and its objects'
    # height is no longer known to the barometer's decimetres (measured 0.07 -> 2.0 m).
    assert "3D there only as far as VO carries the camera on" in log
    sigma_up = {o.frame: o.sigma[2] for o in read_objects(tmp_path / "run" / "objects.csv")}
    inside = np.median([v for f, v in sigma_up.items() if f <= 10])
    after = [v for f, v in sigma_up.items() if f > FRAMES - 10]
    assert after and np.nanmin(after) > 5 * inside


def _without(src, dst, kinds):
    """A copy of the .tlog ``src`` without the messages ``kinds``."""
    m = mavutil.mavlink_connection(str(src), dialect="common")
    with open(dst, "wb") as out:
        while (msg := m.recv_match()) is not None:
            if msg.get_type() not in kinds and msg.get_type() != "BAD_DATA":
                out.write(struct.pack(">Q", round(msg._timestamp * 1e6)) + msg.get_msgbuf())


def test_a_log_without_attitude_gives_2d_tracks_and_says_so(flight, tmp_path, caplog):
    f = _copy(flight, tmp_path)
    _without(flight / "telemetry.tlog", f / "telemetry.tlog", {"ATTITUDE"})
    with caplog.at_level(logging.WARNING, logger="eyesky"):
        assert main(["-q", "run", str(f), "--out", str(tmp_path / "run")]) == 0
    assert "holds no attitude" in caplog.text
    s = read_summary(tmp_path / "run" / "summary.json")
    assert s.status == "complete" and s.warnings is not None and s.warnings.no_attitude
    assert s.telemetry is not None and s.telemetry.attitude == 0
    assert s.components is not None and s.components.localizer == "flat"
    rows = (tmp_path / "run" / "tracks.txt").read_text().split()
    assert len(rows) > 10 * FRAMES  # the 2-D tracks, never an empty file
    assert all(r.endswith(",,,") for r in rows)  # and no 3D where nothing constrains it


def test_a_clean_flight_counts_nothing(flight):
    w = load_flight(flight).warnings
    assert (w.duplicate_detections, w.detections_off_image, w.detections_beyond_video) == (0, 0, 0)
    assert w.frames_outside_log == 0 and not w.no_attitude


def test_summary_without_warnings_still_reads():
    """summary.json files written before ``warnings`` existed read as None; new ones round-trip."""
    from eyesky.io.checks import InputWarnings
    from eyesky.io.outputs import RunSummary
    from eyesky.records import Camera

    cam = Camera(64, 48, 50.0, 50.0, 31.5, 23.5, (0.0,) * 5)
    s = RunSummary("f", "complete", "online", 3, 3, 3, 1, cam, {}, warnings=InputWarnings(2, 1))
    d = s.to_json()
    assert d["warnings"]["duplicate_detections"] == 2
    assert RunSummary.from_json(d).warnings == InputWarnings(2, 1)
    del d["warnings"]
    assert RunSummary.from_json(d).warnings is None
