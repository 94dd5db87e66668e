"""``eyesky run --workers 2|3``: the sequential run's outputs, and failures that never hang."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import signal
from contextlib import contextmanager

import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.config import PipelineConfig, load_config
from eyesky.errors import ConfigError, EyeskyError
from eyesky.io.flight import frame_telemetry, load_flight
from eyesky.io.outputs import read_json, read_tum
from eyesky.io.video import open_frames
from eyesky.pipeline import run_flight
from eyesky.records import Boxes
from eyesky.sim import simulate_flight
from eyesky.workers import (
    FrontendStage,
    StageError,
    StageWorker,
    auto_workers,
    resolve_workers,
)

#: the files that must be the sequential run's to the byte
OUTPUTS = ("tracks.txt", "objects.csv", "camera.tum", "measurements.jsonl", "ground.json")


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """45 frames of the grass scene at 480x270: VO, two fitted planes (ray casting moves a
    region at frame 41), TNT online and offline, the joint estimator."""
    root = tmp_path_factory.mktemp("workers")
    simulate_flight(root / "grass", scene="grass", seed=3, frames=45, width=480, height=270)
    return root / "grass"


@pytest.fixture(scope="module")
def sequential(flight, tmp_path_factory):
    root = tmp_path_factory.mktemp("sequential")
    for mode in ("online", "offline"):
        run_flight(flight, root / mode, offline=mode == "offline", workers=1)
    return root


@contextmanager
def no_hang(seconds: int):
    """A test that would wait forever fails instead (SIGALRM raises in the main thread)."""

    def fail(signum, frame):
        raise AssertionError(f"still waiting after {seconds} s: the run hung")

    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _eyesky_workers() -> list[mp.Process]:
    return [p for p in mp.active_children() if p.name.startswith("eyesky-")]


def _without_timings(summary: dict) -> dict:
    """summary.json less what measures time (and the worker count, which differs)."""
    s = {k: v for k, v in summary.items() if k not in ("timings_s", "fps", "ms_per_frame")}
    s["estimator"] = {
        k: v for k, v in (s["estimator"] or {}).items() if not k.startswith("update_ms")
    }
    s["config"] = {**s["config"], "run": {**s["config"]["run"], "workers": None}}
    return s


def test_auto_is_sequential_on_two_cores_or_fewer():
    assert [auto_workers(n) for n in (1, 2, 3, 4, 16)] == [1, 1, 2, 3, 3]
    assert resolve_workers("auto") in (1, 2, 3) and resolve_workers(3) == 3
    for bad in (0, 4, True, "2"):
        with pytest.raises(ValueError, match="workers must be 1, 2, 3 or 'auto'"):
            resolve_workers(bad)


def test_run_workers_in_the_config_and_on_the_command_line(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("run:\n  workers: auto\n  queue_frames: 2\n")
    assert load_config(cfg).run.workers == "auto" and load_config(cfg).run.queue_frames == 2
    assert PipelineConfig().run.workers == 1  # the sequential loop unless asked
    for text, msg in (("4", "workers must be 1, 2, 3 or 'auto', got 4"), ("true", "got True")):
        cfg.write_text(f"run:\n  workers: {text}\n")
        with pytest.raises(ConfigError, match=msg):
            load_config(cfg)
    with pytest.raises(SystemExit) as e:
        main(["run", str(tmp_path), "--out", str(tmp_path / "run"), "--workers", "4"])
    assert e.value.code == 2 and "expected 1, 2, 3 or auto, got '4'" in capsys.readouterr().err


@pytest.mark.parametrize("mode", ["online", "offline"])
@pytest.mark.parametrize("workers", [2, 3])
def test_outputs_are_the_sequential_runs(flight, sequential, tmp_path, mode, workers):
    out = tmp_path / "run"
    progress = []
    with no_hang(300):
        result = run_flight(
            flight,
            out,
            offline=mode == "offline",
            workers=workers,
            progress=lambda k, n, info: progress.append((k, info)),
        )
    assert result.complete and [k for k, _ in progress] == list(range(1, 46))
    # the bar shows each stage's share of the stage time, wherever the stage ran
    shares = progress[-1][1]
    assert {"vo", "ground", "track", "loc"} <= set(shares), shares
    assert 95 <= sum(int(v.rstrip("%")) for k, v in shares.items() if k != "objects") <= 105
    ref = sequential / mode
    for name in OUTPUTS:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    mine, theirs = read_json(out / "summary.json"), read_json(ref / "summary.json")
    assert mine["config"]["run"]["workers"] == workers  # what ran
    assert _without_timings(mine) == _without_timings(theirs)
    # each stage's time, wherever it ran (vo and ground in the worker)
    assert mine["ms_per_frame"]["vo"] > 0 and mine["ms_per_frame"]["tracking"] > 0
    assert not _eyesky_workers()


def test_a_stage_that_raises_names_the_stage_and_the_frame(flight):
    """The real frontend in its worker, given a frame the wrong size at frame 3: the error
    names the stage and the frame in one line; the frames queued after it get no reply."""
    fl = load_flight(flight)
    frames = open_frames(fl.root / fl.manifest.video, fps=fl.manifest.fps)
    tel = frame_telemetry(fl, len(frames), frames.fps)
    args = (fl.camera, PipelineConfig().frontend, tel)
    w = StageWorker("vo+ground", flight, FrontendStage, args, mp.get_context("spawn").Queue(), 8)
    try:
        with no_hang(120):
            for k in (1, 2, 3, 4):
                image = frames.read(k)
                w.send(k, "step", k, image[:100] if k == 3 else image, Boxes.empty())
            assert [w.receive().context.frame for _ in range(2)] == [1, 2]
            with pytest.raises(StageError) as e:
                w.receive()
    finally:
        w.close()
    msg = str(e.value)
    assert "\n" not in msg and isinstance(e.value, EyeskyError)
    assert msg.startswith(f"{flight}: frame 3: the vo+ground stage failed: ValueError: image")
    assert not w.pending and not w.process.is_alive()


@pytest.mark.parametrize(("stage", "workers"), [("vo+ground", 2), ("tracking", 3)])
def test_a_killed_worker_is_reported_and_what_was_done_is_kept(flight, tmp_path, stage, workers):
    out = tmp_path / "run"
    killed = []

    def kill_at_frame_5(k, n, info):
        if k == 5:
            (p,) = [p for p in _eyesky_workers() if p.name == f"eyesky-{stage}"]
            os.kill(p.pid, signal.SIGKILL)
            killed.append(p.pid)

    with no_hang(120), pytest.raises(StageError) as e:
        run_flight(flight, out, workers=workers, progress=kill_at_frame_5)
    msg = str(e.value)
    summary = read_json(out / "summary.json")
    done = summary["frames_done"]
    # the frames in flight and already through the stage are localised first (7 at most)
    assert 5 <= done <= 5 + 7
    assert msg == (
        f"{flight}: frame {done + 1}: the {stage} worker (pid {killed[0]}) died (killed by SIGKILL)"
    )
    assert summary["status"] == "failed" and summary["error"] == msg
    lines = (out / "camera.tum").read_text().splitlines()
    written = sum(1 for line in lines if line and not line.startswith("#"))
    if stage == "tracking":
        # the frames TNT held for its window (all of them at frame 5) died with it
        assert written == summary["frames_written"] <= done
    else:  # every frame done is written: the tracker finished the frames it held
        assert written == summary["frames_written"] == done
        frames = np.loadtxt(out / "tracks.txt", delimiter=",", usecols=0, ndmin=1)
        assert frames.max() == done
    assert not _eyesky_workers()


def test_ctrl_c_finishes_the_frames_in_flight_and_stops_the_workers(flight, tmp_path):
    out = tmp_path / "run"

    def interrupt_at_frame_6(k, n, info):
        if k == 6:
            raise KeyboardInterrupt

    with no_hang(120), pytest.raises(KeyboardInterrupt):
        run_flight(flight, out, workers=3, progress=interrupt_at_frame_6)
    summary = read_json(out / "summary.json")
    assert summary["status"] == "interrupted"
    # the frames in flight (queue_frames 8: frame 6 and 7 more) were finished, not thrown away
    assert summary["frames_done"] == 6 + 7
    assert len(read_tum(out / "camera.tum")) == 6 + 7
    assert not _eyesky_workers()
    with open(out / "measurements.jsonl") as f:
        assert [json.loads(line)["frame"] for line in f] == list(range(1, 14))


def test_a_frame_that_cannot_be_read_stops_the_run_there(flight, tmp_path, capsys):
    """Frame 31 is read while frames 24-30 are in flight: they are finished and written, and
    the run fails at frame 31 with the sequential run's error."""
    bad = tmp_path / "flight"
    shutil.copytree(flight, bad)
    frames = sorted((bad / "frames").iterdir())
    frames[30].write_bytes(b"broken")  # frame 31
    with no_hang(120):
        code = main(["-q", "run", str(bad), "--out", str(tmp_path / "run"), "--workers", "2"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and err.count("\n") == 0 and frames[30].name in err
    summary = read_json(tmp_path / "run" / "summary.json")
    assert summary["status"] == "failed" and summary["frames_done"] == 30
    assert len(read_tum(tmp_path / "run" / "camera.tum")) == 30
    assert not _eyesky_workers()
