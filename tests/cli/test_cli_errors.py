"""The CLI's exit-status contract (FORMATS.md): 0 ok, 1 clear eyesky error, 2 bad usage."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.io.detections import read_tracks


def test_bad_usage_is_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run"])  # --out missing
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["frobnicate"])
    assert e.value.code == 2


def test_missing_flight_is_one_line_exit_1(tmp_path, capsys):
    code = main(["run", str(tmp_path / "nowhere"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 1
    assert err.count("\n") == 0 and "nowhere: flight folder not found" in err
    assert "Traceback" not in err


def test_bad_config_file(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("tracker: {speed: 3}\n")
    code = main(
        ["track", str(tmp_path / "d.txt"), "--out", str(tmp_path / "t.txt"), "--config", str(cfg)]
    )
    assert code == 1 and "unknown key 'tracker.speed'" in capsys.readouterr().err


def test_track_command_writes_motchallenge(tmp_path, shared_data):
    # Real TUD detections-as-hypotheses: tracking them again must give MOTChallenge rows.
    src = shared_data / "motmetrics_tud_reference" / "TUD-Campus" / "gt.txt"
    out = tmp_path / "tracks.txt"
    code = main(["-q", "track", str(src), "--out", str(out)])
    assert code == 0
    tr = read_tracks(out)
    assert len(tr) > 250 and np.isnan(tr.world).all()
    assert out.read_text().splitlines()[0].endswith(",-1,-1,-1")


def test_entry_point_runs_as_a_process(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "eyesky.cli.main", "eval", str(tmp_path), "--flight", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1 and "no ground truth" in r.stderr and "Traceback" not in r.stderr


def test_inconsistent_tnt_window_is_a_config_error(tmp_path, capsys):
    (tmp_path / "d.txt").write_text("")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("tnt: {lag: 90, step: 16, window: 96}\n")
    code = main(
        ["track", str(tmp_path / "d.txt"), "--out", str(tmp_path / "t.txt"), "--config", str(cfg)]
    )
    err = capsys.readouterr().err
    assert code == 1 and "c.yaml" in err and "lag + step <= window" in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_an_unexpected_error_is_one_line_and_v_shows_the_traceback(tmp_path, capsys, monkeypatch):
    import eyesky.pipeline

    def boom(*args, **kwargs):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(eyesky.pipeline, "run_flight", boom)
    args = ["run", str(tmp_path / "f"), "--out", str(tmp_path / "out")]
    assert main(["-q", *args]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert "unexpected RuntimeError: boom second line" in err and "-v" in err
    assert main(["-v", *args]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_a_full_disk_is_one_line_naming_the_file(tmp_path, capsys, monkeypatch):
    import errno

    import eyesky.pipeline

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "out" / "t.txt"))

    monkeypatch.setattr(eyesky.pipeline, "run_flight", full)
    assert main(["-q", "run", str(tmp_path / "f"), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"eyesky: error: {tmp_path / 'out' / 't.txt'}: No space left on device"


def test_an_existing_run_is_not_replaced_without_force(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    for cmd in (["run", str(tmp_path / "nowhere")], ["reoptimize", str(tmp_path / "r")]):
        assert main(["-q", *cmd, "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert "holds a run already; --force replaces it" in err and err.count("\n") == 1
    # --force passes the check (and the run then fails on its missing flight, as it should).
    assert main(["-q", "run", str(tmp_path / "nowhere"), "--out", str(out), "--force"]) == 1
    assert "flight folder not found" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["-q", "run", str(tmp_path / "nowhere"), "--out", str(tmp_path / "file")]) == 1
    assert "is not a folder" in capsys.readouterr().err


def test_sigterm_keeps_what_was_written(tmp_path):
    from eyesky.io.outputs import read_json, read_objects, read_tum
    from eyesky.sim import simulate_flight

    simulate_flight(tmp_path / "f", scene="grass", seed=2, frames=120, width=480, height=270)
    out = tmp_path / "out"
    cfg = tmp_path / "c.yaml"
    cfg.write_text("output:\n  summary_every: 5\n")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "eyesky.cli.main",
            "-q",
            "run",
            str(tmp_path / "f"),
            "--out",
            str(out),
            "--config",
            str(cfg),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if read_json(out / "summary.json")["frames_done"] >= 40:
                break
        except Exception:  # noqa: BLE001 - not written yet, or mid-rename
            pass
        time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and "terminated" in err and "Traceback" not in err
    summary = read_json(out / "summary.json")
    assert summary["status"] == "interrupted" and 40 <= summary["frames_done"] < 120
    # What the window and the tracker held was flushed: every frame read is written.
    assert summary["frames_written"] == summary["frames_done"]
    assert len(read_tum(out / "camera.tum")) == summary["frames_done"]
    assert read_objects(out / "objects.csv")


def test_a_signal_waits_for_the_frame_boundary_and_a_second_one_does_not():
    from eyesky.cli._signals import Deferred, Terminated

    d = Deferred()
    d.check()  # nothing came
    d.handle(signal.SIGTERM, None)  # deferred: no exception here, mid-frame
    with pytest.raises(Terminated):
        d.check()
    with pytest.raises(KeyboardInterrupt) as e:
        d.handle(signal.SIGINT, None)  # a second signal: at once
    assert not isinstance(e.value, Terminated)
