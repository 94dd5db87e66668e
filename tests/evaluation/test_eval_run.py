"""``eyesky eval``: JSON out, 2-D ground truth alone, ignored rows, the run's own flight."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.evaluation.mot import drop_ignored, mot_metrics
from eyesky.records import Boxes
from eyesky.sim import simulate_flight


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    simulate_flight(root / "flight", scene="grass", seed=1, frames=30, width=480, height=270)
    assert main(["-q", "run", str(root / "flight"), "--out", str(root / "run")]) == 0
    return root


def _json(capsys, argv):
    capsys.readouterr()
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_eval_json_holds_every_table(run, capsys):
    d = _json(capsys, ["eval", str(run / "run"), "--json"])  # the flight from summary.json
    assert d["run"] == str(run / "run")
    assert 0.5 < d["mot"]["hota"] <= 1 and d["mot"]["num_gt_ids"] > 5
    overall = d["localization"]["ranges"]["overall"]
    assert overall["absolute"]["count"] == overall["num_estimated"] > 0
    assert 0 < overall["absolute"]["mean"] < 10
    assert set(d["trajectory"]) == {"none", "se3"} and d["trajectory"]["none"]["n"] == 30
    assert d["ignored"] == {"gt_rows": 0, "pred_boxes": 0}


def test_2d_ground_truth_alone_gives_the_mot_metrics(run, capsys):
    """A flight with gt/gt.txt only (a user's annotation): MOT metrics, no 3D tables."""
    full = _json(capsys, ["eval", str(run / "run"), "--json"])
    flight2 = run / "flight_2d"
    shutil.copytree(run / "flight", flight2)  # a copy: the same manifest and files
    (flight2 / "gt" / "objects_3d.csv").unlink()
    (flight2 / "gt" / "camera.tum").unlink()
    d = _json(capsys, ["eval", str(run / "run"), "--flight", str(flight2), "--json"])
    assert d["localization"] is None and d["trajectory"] == {}
    assert d["mot"] == full["mot"]
    capsys.readouterr()
    assert main(["eval", str(run / "run"), "--flight", str(flight2)]) == 0
    text = capsys.readouterr().out
    assert "MOT metrics" in text and "localisation" not in text and "trajectory" not in text
    # a ground-truth file alone, for a run folder without summary.json too
    bare = run / "bare"
    bare.mkdir()
    shutil.copy(run / "run" / "tracks.txt", bare / "tracks.txt")
    gt = run / "flight" / "gt" / "gt.txt"
    d = _json(capsys, ["eval", str(bare), "--gt", str(gt), "--json"])
    assert d["mot"] == full["mot"] and d["localization"] is None


def test_eval_against_another_flight_is_one_line(run, tmp_path, capsys):
    other = tmp_path / "other"
    simulate_flight(other, scene="grass", seed=2, frames=5, width=160, height=90)
    capsys.readouterr()
    code = main(["eval", str(run / "run"), "--flight", str(other)])
    err = capsys.readouterr().err.strip()
    assert code == 1 and "\n" not in err and "Traceback" not in err
    assert "summary.json: the run was made from the flight" in err and str(other) in err


def _boxes(rows):
    a = np.asarray(rows, float)
    return Boxes.from_arrays(
        frame=a[:, 0], id=a[:, 1], ltwh=a[:, 2:6], score=a[:, 6], category=a[:, 7]
    )


def test_ignored_ground_truth_is_neither_a_miss_nor_a_hit():
    # frame 1: a scored car, a car marked conf 0, an ignored region (class 0) holding a
    # scored pedestrian, an "others" box (class 11); frame 2: the scored car alone
    gt = _boxes(
        [
            [1, 1, 10, 10, 20, 20, 1, 4],
            [1, 2, 100, 10, 20, 20, 0, 4],
            [1, 3, 200, 200, 100, 100, 1, 0],
            [1, 4, 230, 230, 10, 20, 1, 1],
            [1, 5, 400, 10, 30, 30, 1, 11],
            [2, 1, 11, 10, 20, 20, 1, 4],
        ]
    )
    pred = _boxes(
        [
            [1, 11, 10, 10, 20, 20, 1, -1],  # on the scored car: a hit
            [1, 12, 101, 10, 20, 20, 1, -1],  # on the conf-0 car: not scored
            [1, 13, 250, 260, 20, 20, 1, -1],  # inside the ignored region: not scored
            [1, 14, 230, 230, 10, 20, 1, -1],  # on the pedestrian inside the region: a hit
            [1, 15, 402, 12, 30, 30, 1, -1],  # on "others": not scored
            [1, 16, 600, 10, 20, 20, 1, -1],  # on nothing: a false positive
            [2, 11, 11, 10, 20, 20, 1, -1],
        ]
    )
    kept = drop_ignored(gt, pred)
    assert (kept.gt_dropped, kept.pred_dropped) == (3, 3)
    assert sorted(kept.gt.id.tolist()) == [1, 1, 4]
    assert sorted(kept.pred.id.tolist()) == [11, 11, 14, 16]
    m = mot_metrics(kept.gt, kept.pred)
    assert (m.tp, m.fn, m.fp) == (3, 0, 1)
    # scored as they are: the region is a miss, the box inside it a false positive, the
    # ignored objects hits
    raw = mot_metrics(gt, pred)
    assert (raw.tp, raw.fn, raw.fp) == (5, 1, 2)
    nothing = drop_ignored(kept.gt, kept.pred)  # nothing left to ignore: unchanged
    assert nothing.gt is kept.gt and nothing.pred is kept.pred and nothing.gt_dropped == 0


def test_eval_drops_ignored_rows_of_a_ground_truth_file(run, tmp_path, capsys):
    """A conf-0 copy of every ground-truth row of one object: eval scores as without it."""
    gt = run / "flight" / "gt" / "gt.txt"
    rows = gt.read_text().splitlines()
    obj = rows[0].split(",")[1]
    marked = [
        ",".join([*r.split(",")[:6], "0", *r.split(",")[7:]]) if r.split(",")[1] == obj else r
        for r in rows
    ]
    without = [r for r in rows if r.split(",")[1] != obj]
    (tmp_path / "marked.txt").write_text("\n".join(marked) + "\n")
    (tmp_path / "without.txt").write_text("\n".join(without) + "\n")
    a = _json(capsys, ["eval", str(run / "run"), "--gt", str(tmp_path / "marked.txt"), "--json"])
    b = _json(capsys, ["eval", str(run / "run"), "--gt", str(tmp_path / "without.txt"), "--json"])
    n = sum(r.split(",")[1] == obj for r in rows)
    assert a["ignored"]["gt_rows"] == n and a["ignored"]["pred_boxes"] > 0.8 * n
    assert a["mot"]["fn"] <= b["mot"]["fn"] and a["mot"]["num_gt_dets"] == len(without)
    assert a["mot"]["fp"] == b["mot"]["fp"] - a["ignored"]["pred_boxes"]


def test_eval_json_is_the_only_stdout_even_when_trackeval_first_imports(run, capsys):
    """TrackEval prints to stdout on its first import where pycocotools is missing (a fresh
    install): ``eval --json``'s stdout must still be one JSON object."""
    import sys

    for name in [m for m in sys.modules if m == "trackeval" or m.startswith("trackeval.")]:
        del sys.modules[name]
    d = _json(capsys, ["eval", str(run / "run"), "--json"])
    assert "mot" in d


def test_eval_reports_how_often_the_ellipses_hold_the_truth(run, capsys, tmp_path):
    """The 95 % ellipse coverage from objects.csv's sigmas: between 0 and 1 on the run, all
    of it with sigmas a thousand times too large, none with a thousand times too small."""
    d = _json(capsys, ["eval", str(run / "run"), "--json"])
    e = d["ellipses"]
    assert e["n"] > 100 and 0.0 < e["coverage"] <= 1.0
    lines = (run / "run" / "objects.csv").read_text().splitlines()
    header = lines[0].split(",")
    cols = [header.index(c) for c in ("sigma_east", "sigma_north")]
    for scale, expected in ((1e3, 1.0), (1e-3, 0.0)):
        copy = tmp_path / f"run{scale:g}"
        shutil.copytree(run / "run", copy)
        rows = [lines[0]]
        for line in lines[1:]:
            f = line.split(",")
            for c in cols:
                if f[c]:
                    f[c] = f"{float(f[c]) * scale:.9f}"
            rows.append(",".join(f))
        (copy / "objects.csv").write_text("\n".join(rows) + "\n")
        got = _json(capsys, ["eval", str(copy), "--flight", str(run / "flight"), "--json"])
        assert got["ellipses"]["n"] == e["n"]
        assert got["ellipses"]["coverage"] == pytest.approx(expected, abs=0.02)
    capsys.readouterr()
    assert main(["eval", str(run / "run")]) == 0
    assert "95 % horizontal ellipses" in capsys.readouterr().out
