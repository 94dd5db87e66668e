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


# --- a last line cut short: SIGKILL or a full disk mid-write ----------------------------------

#: Each run file appended line by line -> the frames its reader gives back, in order.
READERS = {
    "tracks.txt": lambda p: [int(f) for f in read_tracks(p).frame],
    "objects.csv": lambda p: [o.frame for o in read_objects(p)],
    "camera.tum": lambda p: [round(float(t) * 30) + 1 for t in read_tum(p).t],
    "measurements.jsonl": lambda p: [d["frame"] for d in read_measurements(p)],
}


def _tiny_run(out: Path, frames: int = 3) -> Path:
    """A run folder of ``frames`` frames, one object each, written by the run's writer."""
    from eyesky.io.outputs import ObjectEstimate, RunWriter
    from eyesky.records import Boxes

    with RunWriter(out) as w:
        for k in range(1, frames + 1):
            t = (k - 1) / 30
            box = Boxes.from_arrays(frame=[k], id=[7], ltwh=[[10.0 + k, 20, 30, 40]], score=[0.9])
            obj = ObjectEstimate(
                k, t, 7, "car", np.array([1.0, 2.0, 0.1]), np.array([0.5, 0.5, 0.2]), 30.25,
                geodetic=(47.123456789, 8.123456789, 412.5),
            )  # fmt: skip
            pose = (t, np.array([0.0, k, 50.0]), np.array([0.0, 0.0, 0.38268343, 0.92387953]))
            w.frame(box.with_world([[1.0, 2.0, 0.1]]), [obj], pose, {"frame": k, "time": t})
    return out


def _cut_warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "is cut short" in r.getMessage()]


@pytest.mark.parametrize("name", list(READERS))
def test_a_cut_last_line_is_dropped_with_one_warning_and_the_rest_read(name, tmp_path, caplog):
    """Every cut of the last line: the frames before it read back whole; the cut line is
    dropped with one warning naming the file and line, unless what is left of it still reads
    as a full row (a complete line without its newline) — then it is kept, silently."""
    p = _tiny_run(tmp_path / "run") / name
    data = p.read_bytes()
    assert READERS[name](p) == [1, 2, 3]
    start = data.rstrip(b"\n").rfind(b"\n") + 1  # the last line
    n_line = data.count(b"\n")
    kept = 0
    for end in range(start + 1, len(data)):  # every cut but the whole line with its newline
        p.write_bytes(data[:end])
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="eyesky"):
            frames = READERS[name](p)
        warned = _cut_warnings(caplog)
        if frames == [1, 2, 3]:
            kept += 1
            assert not warned, (data[start:end], warned)
        else:
            assert frames == [1, 2], data[start:end]
            assert warned == [
                f"{p}: line {n_line}, the last, is cut short (no newline: a run killed or a "
                "disk full while writing it); dropped"
            ], data[start:end]
    assert 1 <= kept < (len(data) - start) // 2  # the whole line without its newline is kept


def test_a_run_cut_in_every_file_loads(tmp_path, caplog):
    """eyesky.load_run (and so view, overlay, eval, which read with the same readers) on a run
    killed mid-line in each file: the two whole frames, one warning per file."""
    import eyesky

    out = _tiny_run(tmp_path / "run")
    for name in READERS:
        (out / name).write_bytes((out / name).read_bytes()[:-9])
    with caplog.at_level(logging.WARNING, logger="eyesky"):
        run = eyesky.load_run(out)
        frames = READERS["measurements.jsonl"](out / "measurements.jsonl")
    assert list(run.objects[7].frame) == [1, 2] and len(run.camera) == 2 and frames == [1, 2]
    assert list(run.tracks.frame) == [1, 2]
    assert sorted(m.split(":")[0] for m in _cut_warnings(caplog)) == sorted(
        str(out / name) for name in READERS
    )


@pytest.mark.parametrize("name", ["tracks.txt", "objects.csv", "camera.tum"])
@pytest.mark.parametrize("where", ["middle", "last, with its newline"])
def test_a_bad_line_that_is_not_a_cut_last_line_stays_an_error(name, where, tmp_path):
    from eyesky.errors import EyeskyError

    p = _tiny_run(tmp_path / "run") / name
    lines = p.read_bytes().splitlines(keepends=True)
    k = len(lines) - 1 if where == "middle" else len(lines)  # 1-based
    lines[k - 1] = lines[k - 1][:9] + b"\n"
    p.write_bytes(b"".join(lines))
    with pytest.raises(EyeskyError, match=f"{p.name}: .*(line|row) {k}\\b"):
        READERS[name](p)
