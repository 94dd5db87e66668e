"""The CLI's exit-status contract (FORMATS.md): 0 ok, 1 clear eyesky error, 2 bad usage."""

from __future__ import annotations

import subprocess
import sys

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
