"""Issue 14: `eyesky track` and `eyesky train-trackletnet` on bad arguments: one line, exit 1."""

from __future__ import annotations

import os

import numpy as np
import pytest

import eyesky.tracking.tnt as tnt
from eyesky.cli.main import main
from eyesky.io.detections import read_ground_truth
from eyesky.tracking.faults import DetectorFaults, detections_from_ground_truth
from eyesky.tracking.tnt import tnt_track
from eyesky.tracking.trackletnet import WEIGHTS
from eyesky.tracking.train import MDMT_DIR


def _dets(tmp_path):
    p = tmp_path / "d.txt"
    p.write_text("1,-1,10,10,20,20,0.9,-1,-1,-1\n2,-1,11,10,20,20,0.9,-1,-1,-1\n")
    return p


def _one_line_error(capsys, code, words):
    err = capsys.readouterr().err.strip()
    assert code == 1 and words in err and "\n" not in err and "Traceback" not in err


def test_track_out_is_a_folder(tmp_path, capsys):
    code = main(["track", str(_dets(tmp_path)), "--out", str(tmp_path)])
    _one_line_error(capsys, code, "--out is a folder")


def test_track_out_in_a_missing_folder(tmp_path, capsys):
    code = main(["track", str(_dets(tmp_path)), "--out", str(tmp_path / "no" / "t.txt")])
    _one_line_error(capsys, code, "does not exist")


def test_track_does_not_replace_a_tracks_file_without_force(tmp_path, capsys):
    out = tmp_path / "t.txt"
    out.write_text("1,7,0,0,5,5,1,-1,-1,-1\n")
    code = main(["-q", "track", str(_dets(tmp_path)), "--out", str(out)])
    _one_line_error(capsys, code, "exists already; --force replaces it")
    assert out.read_text() == "1,7,0,0,5,5,1,-1,-1,-1\n"  # untouched
    assert main(["-q", "track", str(_dets(tmp_path)), "--out", str(out), "--force"]) == 0
    assert "1,7," not in out.read_text()  # replaced


def test_track_negative_fps(tmp_path, capsys):
    code = main(["track", str(_dets(tmp_path)), "--out", str(tmp_path / "t.txt"), "--fps", "-3"])
    _one_line_error(capsys, code, "expected a positive frame rate")


def test_pair_features_are_made_in_chunks_with_the_same_result(monkeypatch):
    gt = read_ground_truth(MDMT_DIR / "56-1.txt")
    rng = np.random.default_rng(3)
    dets = detections_from_ground_truth(
        gt.select(gt.frame <= 60), rng, DetectorFaults(miss_rate=0.3)
    )
    whole = tnt_track(dets)
    seen = []
    real = tnt.pair_feature_stack

    def spy(views, pairs, *a, **k):
        seen.append(len(pairs))
        return real(views, pairs, *a, **k)

    monkeypatch.setattr(tnt, "FEATURE_CHUNK", 7)
    monkeypatch.setattr(tnt, "pair_feature_stack", spy)
    chunked = tnt_track(dets)
    assert seen and max(seen) <= 7 and len(seen) > 1
    np.testing.assert_array_equal(chunked.id, whole.id)
    np.testing.assert_allclose(chunked.ltwh, whole.ltwh)


def test_train_without_data_is_exit_1_and_writes_nothing(tmp_path, capsys, monkeypatch):
    before = WEIGHTS.stat().st_mtime_ns
    monkeypatch.chdir(tmp_path)
    code = main(["train-trackletnet", "--data", str(tmp_path / "absent")])
    _one_line_error(capsys, code, "training data folder not found")
    (tmp_path / "empty").mkdir()
    code = main(["train-trackletnet", "--data", str(tmp_path / "empty")])
    _one_line_error(capsys, code, "0 training pairs")
    assert not (tmp_path / "trackletnet.pt").exists()
    assert WEIGHTS.stat().st_mtime_ns == before


@pytest.mark.parametrize("flag", [[], ["--out", "w.pt"]])
def test_train_writes_beside_the_user_never_into_the_package(tmp_path, capsys, monkeypatch, flag):
    gt = read_ground_truth(MDMT_DIR / "56-1.txt")
    data = tmp_path / "data"
    data.mkdir()
    from eyesky.io.detections import write_ground_truth

    write_ground_truth(data / "56-1.txt", gt.select(gt.frame <= 80))
    before = WEIGHTS.stat().st_mtime_ns
    monkeypatch.chdir(tmp_path)
    code = main(
        ["train-trackletnet", "--data", str(data), "--epochs", "1", "--max-steps", "2", *flag]
    )
    assert code == 0, capsys.readouterr().err
    name = flag[1] if flag else "trackletnet.pt"
    assert (tmp_path / name).is_file() and os.path.getsize(tmp_path / name) > 1000
    assert WEIGHTS.stat().st_mtime_ns == before
