"""The README's detector walkthrough, command by command: a flight run from its video alone."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from eyesky.cli.main import main
from eyesky.evaluation.detection import average_precision
from eyesky.evaluation.run import evaluate_run
from eyesky.io.detections import read_detections, read_ground_truth
from eyesky.io.outputs import read_summary
from eyesky.records import Category

sys.path.insert(0, str(Path(__file__).parent))
from readme import readme_commands  # noqa: E402

# Measured with the shipped weights on this flight (campus seed 2, 30 frames, the detections
# eyesky run keeps, scoring >= 0.3): AP@0.5 cars 0.72, pedestrians 0.81 (the simulator's
# detection file: 0.97, 0.73); HOTA 0.63.  The bounds sit about 20 % below.
AP_CAR, AP_PEDESTRIAN, HOTA = 0.55, 0.65, 0.5


def walkthrough() -> list[list[str]]:
    return readme_commands("detector walkthrough")


def test_readme_detector_walkthrough(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cmds = walkthrough()
    assert [c[0] for c in cmds] == ["simulate", "detect", "run", "eval"]
    for argv in cmds:
        code = main(["-q", *argv])
        assert code == 0, f"eyesky {' '.join(argv)}: {capsys.readouterr().err}"
    flight, out = tmp_path / "vflight", tmp_path / "vout"
    s = read_summary(out / "summary.json")
    assert s.status == "complete" and s.components.detector == "retinanet-small (small.pt)"
    ran = read_detections(out / "detections.txt", "visdrone")
    alone = read_detections(tmp_path / "vdets.txt", "visdrone")
    np.testing.assert_allclose(ran.ltwh, alone.ltwh)  # the same detector, the same boxes
    # the shipped weights find the campus's cars and people (>= 12 px tall)
    gt = read_ground_truth(flight / "gt" / "gt.txt")
    for cat, least in ((Category.CAR, AP_CAR), (Category.PEDESTRIAN, AP_PEDESTRIAN)):
        ap = average_precision(ran, gt, cat, ious=(0.5,), min_visibility=0.25).at(0.5)
        assert ap >= least, (cat, ap)
    report = evaluate_run(out, flight)
    assert report.mot.hota > HOTA
    assert "HOTA" in capsys.readouterr().out
