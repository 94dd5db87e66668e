"""Issue 14, "nothing lost": Ctrl-C, SIGKILL, a full disk, a read-only output folder and a
failure in the run's last flush each leave what was written parseable, in one line, no
traceback.  One tiny simulated flight (24 frames, 240x135); TNT's tracks final after 4 frames,
a 0.3 s estimator window and the summary rewritten every frame, so frames are written before
the fault."""

from __future__ import annotations

import errno
import json
import logging
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.io.detections import read_tracks
from eyesky.io.outputs import read_json, read_measurements, read_objects, read_tum
from eyesky.sim import simulate_flight

FRAMES = 24
CONFIG = "tnt: {lag: 4, step: 4, window: 16}\nestimator: {lag_s: 0.3}\noutput: {summary_every: 1}\n"


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("nothing_lost")
    simulate_flight(root / "f", scene="grass", seed=4, frames=FRAMES, width=240, height=135)
    (root / "c.yaml").write_text(CONFIG)
    return root / "f"


def _run(flight: Path, out: Path, *extra: str) -> int:
    config = flight.parent / "c.yaml"
    return main(["-q", "run", str(flight), "--out", str(out), "--config", str(config), *extra])


def _parseable(out: Path) -> dict:
    """Every output file of ``out`` reads back, and holds every frame summary.json claims."""
    summary = read_json(out / "summary.json")
    tracks = read_tracks(out / "tracks.txt")
    objects = read_objects(out / "objects.csv")
    camera = read_tum(out / "camera.tum")
    measured = [d["frame"] for d in read_measurements(out / "measurements.jsonl")]
    written = summary["frames_written"]
    assert len(camera) >= written and len(measured) >= written
    assert len(tracks) == 0 or tracks.frame.max() <= max(written, summary["frames_done"])
    assert all(o.frame <= max(written, summary["frames_done"]) for o in objects)
    return summary


def _fail_at(monkeypatch, frame: int, exc: BaseException) -> None:
    """Raise ``exc`` when the tracker steps into ``frame``."""
    from eyesky.tracking.stage import Tracker

    step = Tracker.step

    def failing(self, dets, image):
        if self._k == frame - 1:
            raise exc
        return step(self, dets, image)

    monkeypatch.setattr(Tracker, "step", failing)


def test_ctrl_c_finishes_flushes_and_exits_130(flight, tmp_path, capsys, monkeypatch):
    _fail_at(monkeypatch, 13, KeyboardInterrupt())
    assert _run(flight, tmp_path / "run") == 130
    err = capsys.readouterr().err
    assert "interrupted; outputs written so far are kept" in err and "Traceback" not in err
    s = _parseable(tmp_path / "run")
    assert s["status"] == "interrupted" and s["frames_done"] == 12
    # the frames the tracker and the window held were flushed: every frame read is written
    assert s["frames_written"] == 12 and len(read_tum(tmp_path / "run" / "camera.tum")) == 12


def test_sigkill_leaves_every_file_parseable(flight, tmp_path):
    out = tmp_path / "run"
    code = f"""
import os, signal, sys
from eyesky.cli.main import main
from eyesky.tracking.stage import Tracker
step = Tracker.step
def killed(self, dets, image):
    if self._k == 15:
        os.kill(os.getpid(), signal.SIGKILL)
    return step(self, dets, image)
Tracker.step = killed
main(["-q", "run", {str(flight)!r}, "--out", {str(out)!r}, "--config",
      {str(flight.parent / "c.yaml")!r}])
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGKILL, r.stderr
    s = _parseable(out)
    assert s["status"] == "running" and 10 <= s["frames_done"] <= 15 and s["frames_written"] > 0
    assert (out / "objects.csv").read_text().startswith("frame,time,id,class")


def test_a_disk_filling_mid_run_is_one_line_and_what_was_written_parses(
    flight, tmp_path, capsys, monkeypatch
):
    import eyesky.io.outputs as outputs

    out = tmp_path / "run"
    full = {"now": False}
    frame, atomic = outputs.RunWriter.frame, outputs.write_json_atomic

    def enospc(path):
        return OSError(errno.ENOSPC, "No space left on device", str(path))

    def frame_or_full(self, *a, **k):
        if full["now"] or self.frames_written >= 12:
            full["now"] = True
            raise enospc(self.out / "tracks.txt")
        return frame(self, *a, **k)

    def json_or_full(path, data):
        if full["now"]:
            raise enospc(Path(path).with_suffix(".json.tmp"))
        return atomic(path, data)

    monkeypatch.setattr(outputs.RunWriter, "frame", frame_or_full)
    monkeypatch.setattr(outputs, "write_json_atomic", json_or_full)
    assert _run(flight, out) == 1
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("eyesky: error:")]
    assert errors == [f"eyesky: error: {out / 'tracks.txt'}: No space left on device"], err
    assert "Traceback" not in err
    s = _parseable(out)  # the last summary written before the disk filled
    assert s["status"] == "running" and 0 < s["frames_written"] <= 12
    assert read_tracks(out / "tracks.txt").frame.max() <= 12
    assert not list(out.glob("*.tmp")) or all(p.stat().st_size == 0 for p in out.glob("*.tmp"))


def test_a_read_only_run_folder_is_one_line_and_the_old_run_stays(
    flight, tmp_path, capsys, monkeypatch
):
    import builtins

    import eyesky.io.outputs as outputs

    out = tmp_path / "run"
    assert _run(flight, out) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real_open = builtins.open

    def read_only(path, mode="r", *a, **k):  # the folder on a read-only mount
        if Path(path).parent == out and any(c in mode for c in "wax+"):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real_open(path, mode, *a, **k)

    monkeypatch.setattr(outputs, "open", read_only, raising=False)
    assert _run(flight, out, "--force") == 1
    err = capsys.readouterr().err.strip()
    assert err == f"eyesky: error: {out / 'tracks.txt'}: Read-only file system"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert read_json(out / "summary.json")["status"] == "complete"


def test_a_failure_in_the_last_flush_finishes_the_tracker_once(
    flight, tmp_path, caplog, monkeypatch
):
    """The issue's crash: a failure while localising the frames the tracker's finish() gave
    made the clean-up call finish() again ("tracker returned frame 29, expected 47") and
    left summary.json at 'running'."""
    from eyesky.frontend.stage import Frontend
    from eyesky.tracking.stage import Tracker

    calls = []
    finish, measure = Tracker.finish, Frontend.measure

    def counted(self):
        out = finish(self)
        calls.append([f for f, _ in out])
        return out

    def failing(self, ctx, tracks):
        if ctx.frame == FRAMES - 2 and len(calls) == 1:
            raise RuntimeError("a bug in the last flush")
        return measure(self, ctx, tracks)

    monkeypatch.setattr(Tracker, "finish", counted)
    monkeypatch.setattr(Frontend, "measure", failing)
    with caplog.at_level(logging.WARNING, logger="eyesky"):
        assert _run(flight, tmp_path / "run") == 1
    assert "tracker returned frame" not in caplog.text
    assert calls[0] and FRAMES - 2 in calls[0] and all(not c for c in calls[1:])
    s = _parseable(tmp_path / "run")
    assert s["status"] == "failed" and s["error"] == "RuntimeError: a bug in the last flush"
    assert s["frames_done"] == FRAMES and 0 < s["frames_written"] < FRAMES
    rows = np.atleast_1d(read_tum(tmp_path / "run" / "camera.tum").t)
    assert len(rows) == s["frames_written"]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["status"] == "failed"
    assert os.path.getsize(tmp_path / "run" / "objects.csv") > 0


def test_every_output_file_reads_back_before_the_first_frame(tmp_path):
    """A run killed before its first frame: objects.csv's header is on disk already (flushed
    when the file opens), so view and overlay read an empty run, not a 0-byte file."""
    from eyesky.io.outputs import RunWriter

    writer = RunWriter(tmp_path / "run")  # open, never closed: as a killed process leaves it
    try:
        assert read_objects(tmp_path / "run" / "objects.csv") == []
        assert len(read_tracks(tmp_path / "run" / "tracks.txt")) == 0
        assert list(read_measurements(tmp_path / "run" / "measurements.jsonl")) == []
    finally:
        writer.close()
