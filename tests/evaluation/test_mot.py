"""MOT metrics against py-motmetrics' TUD reference table, and synthetic known answers."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from eyesky.errors import EyeskyError
from eyesky.evaluation.mot import MotMetrics, box_iou, mot_metrics, mot_metrics_combined
from eyesky.records import Boxes

SEQS = ("TUD-Campus", "TUD-Stadtmitte")


def _load_mot(path: Path) -> Boxes:
    """MOTChallenge 10-column text -> Boxes (test-only; the package reader is eyesky.io)."""
    a = np.loadtxt(path, delimiter=",", ndmin=2)
    return Boxes.from_arrays(frame=a[:, 0], id=a[:, 1], ltwh=a[:, 2:6], score=a[:, 6])


@pytest.fixture(scope="module")
def tud(shared_data: Path) -> Path:
    """The TUD reference folder; the real-data tests fail (not skip) when it is missing."""
    return shared_data / "motmetrics_tud_reference"


def _reference(tud: Path) -> dict[str, dict[str, float]]:
    """expected_metrics_recomputed.txt -> {column: {metric: value}}."""
    lines = (tud / "expected_metrics_recomputed.txt").read_text().splitlines()
    header = lines[1].split()
    table: dict[str, dict[str, float]] = {h: {} for h in header}
    for line in lines[2:]:
        parts = line.split()
        if len(parts) == len(header) + 1:
            for h, v in zip(header, parts[1:], strict=True):
                table[h][parts[0]] = float(v)
    return table


@pytest.fixture(scope="module")
def results(tud: Path) -> dict[str, MotMetrics]:
    pairs = [(_load_mot(tud / s / "gt.txt"), _load_mot(tud / s / "test.txt")) for s in SEQS]
    out = {s: mot_metrics(g, p) for s, (g, p) in zip(SEQS, pairs, strict=True)}
    out["OVERALL"] = mot_metrics_combined(pairs)
    return out


# Reference metric (py-motmetrics name) -> our field; the table prints 6 decimals.
FLOATS = {
    "idf1": "idf1",
    "idp": "idp",
    "idr": "idr",
    "recall": "recall",
    "precision": "precision",
    "mota": "mota",
    "motp": "motp_motmetrics",
}
INTS = {
    "num_unique_objects": "num_gt_ids",
    "mostly_tracked": "mt",
    "partially_tracked": "pt",
    "mostly_lost": "ml",
    "num_false_positives": "fp",
    "num_misses": "fn",
    "num_switches": "idsw",
    "num_fragmentations": "frag",
    "num_frames": "num_frames",
    "num_objects": "num_gt_dets",
    "num_predictions": "num_pred_dets",
}
MM_INTS = {
    "mostly_tracked": "mt_motmetrics",
    "partially_tracked": "pt_motmetrics",
    "mostly_lost": "ml_motmetrics",
    "num_switches": "idsw_motmetrics",
    "num_fragmentations": "frag_motmetrics",
}


@pytest.mark.parametrize("seq", [*SEQS, "OVERALL"])
def test_tud_reference_trackeval(results: dict[str, MotMetrics], tud: Path, seq: str) -> None:
    ref, got = _reference(tud)[seq], results[seq]
    for name, field in FLOATS.items():
        assert getattr(got, field) == pytest.approx(ref[name], abs=6e-7), name
    for name, field in INTS.items():
        assert getattr(got, field) == int(ref[name]), name
    # TrackEval's MOTP is the mean IoU; the reference's is the mean of 1 - IoU.
    assert got.motp == pytest.approx(1.0 - ref["motp"], abs=6e-7)
    # TrackEval's TP counts matches that are switches too; motmetrics' num_matches does not.
    assert got.tp == int(ref["num_matches"] + ref["num_switches"])


@pytest.mark.parametrize("seq", [*SEQS, "OVERALL"])
def test_tud_reference_motmetrics(results: dict[str, MotMetrics], tud: Path, seq: str) -> None:
    ref, got = _reference(tud)[seq], results[seq]
    for name, field in MM_INTS.items():
        assert getattr(got, field) == int(ref[name]), name
    assert got.mota_motmetrics == pytest.approx(ref["mota"], abs=6e-7)


def test_same_as_trackeval_file_pipeline(
    results: dict[str, MotMetrics], tud: Path, tmp_path: Path
) -> None:
    """Our in-memory data dicts give exactly what TrackEval's own MOT15 loader gives."""
    import trackeval

    seq_info = {}
    for s in SEQS:
        (tmp_path / "gt" / s / "gt").mkdir(parents=True)
        shutil.copy(tud / s / "gt.txt", tmp_path / "gt" / s / "gt" / "gt.txt")
        (tmp_path / "trk" / "t" / "data").mkdir(parents=True, exist_ok=True)
        shutil.copy(tud / s / "test.txt", tmp_path / "trk" / "t" / "data" / f"{s}.txt")
        seq_info[s] = int(np.loadtxt(tud / s / "gt.txt", delimiter=",")[:, 0].max())
    quiet = {"PRINT_CONFIG": False}
    evaluator = trackeval.Evaluator(
        {
            **quiet,
            "USE_PARALLEL": False,
            "PRINT_RESULTS": False,
            "OUTPUT_SUMMARY": False,
            "OUTPUT_DETAILED": False,
            "PLOT_CURVES": False,
            "TIME_PROGRESS": False,
        }
    )
    dataset = trackeval.datasets.MotChallenge2DBox(
        {
            **quiet,
            "GT_FOLDER": str(tmp_path / "gt"),
            "TRACKERS_FOLDER": str(tmp_path / "trk"),
            "BENCHMARK": "MOT15",  # MOT15: no distractor preprocessing
            "SKIP_SPLIT_FOL": True,
            "SEQ_INFO": seq_info,
            "TRACKERS_TO_EVAL": ["t"],
        }
    )
    metrics = [
        trackeval.metrics.HOTA(),
        trackeval.metrics.CLEAR(quiet),
        trackeval.metrics.Identity(quiet),
    ]
    res, _ = evaluator.evaluate([dataset], metrics)
    for seq in [*SEQS, "OVERALL"]:
        ref = res["MotChallenge2DBox"]["t"][seq if seq != "OVERALL" else "COMBINED_SEQ"]
        ref = ref["pedestrian"]
        got = results[seq]
        for ours, theirs in (
            ("hota", "HOTA"),
            ("deta", "DetA"),
            ("assa", "AssA"),
            ("loca", "LocA"),
        ):
            assert getattr(got, ours) == pytest.approx(np.mean(ref["HOTA"][theirs]), abs=1e-12)
        for ours, theirs in (
            ("mota", "MOTA"),
            ("motp", "MOTP"),
            ("idsw", "IDSW"),
            ("frag", "Frag"),
        ):
            assert getattr(got, ours) == pytest.approx(ref["CLEAR"][theirs], abs=1e-12)
        assert got.idf1 == pytest.approx(ref["Identity"]["IDF1"], abs=1e-12)


# ---- synthetic cases -------------------------------------------------------------------------


def _boxes(rows: list[tuple[int, int, float, float]]) -> Boxes:
    """(frame, id, left, top) rows of 10x10 boxes."""
    a = np.array(rows, dtype=float).reshape(-1, 4)
    ltwh = np.column_stack([a[:, 2], a[:, 3], np.full(len(a), 10.0), np.full(len(a), 10.0)])
    return Boxes.from_arrays(frame=a[:, 0], id=a[:, 1], ltwh=ltwh)


def test_perfect_tracking() -> None:
    gt = _boxes([(f, i, 20.0 * i, f) for f in range(1, 6) for i in (1, 2)])
    pred = gt.with_ids(gt.id + 100)
    r = mot_metrics(gt, pred)
    for field in ("hota", "deta", "assa", "mota", "motp", "idf1", "recall", "precision"):
        assert getattr(r, field) == pytest.approx(1.0), field
    assert (r.fp, r.fn, r.idsw, r.frag, r.mt, r.pt, r.ml) == (0, 0, 0, 0, 2, 0, 0)
    assert r.motp_motmetrics == pytest.approx(0.0)


def test_hota_known_switch() -> None:
    # One object over 2 frames, tracked by id 7 then id 8: every detection matches (DetA 1);
    # each match's association IoU is 1 / (2 + 1 - 1) = 0.5 -> AssA 0.5, HOTA sqrt(0.5).
    gt = _boxes([(1, 1, 0.0, 0.0), (2, 1, 0.0, 0.0)])
    pred = _boxes([(1, 7, 0.0, 0.0), (2, 8, 0.0, 0.0)])
    r = mot_metrics(gt, pred)
    assert r.deta == pytest.approx(1.0)
    assert r.assa == pytest.approx(0.5)
    assert r.hota == pytest.approx(math.sqrt(0.5))
    assert r.idsw == 1 and r.idsw_motmetrics == 1
    assert r.mota == pytest.approx(0.5)
    assert r.idf1 == pytest.approx(0.5)


def test_mt_threshold_differs() -> None:
    # Tracked in exactly 4 of 5 frames (ratio 0.8): TrackEval needs > 0.8 for MT, motmetrics
    # takes >= 0.8.
    gt = _boxes([(f, 1, 0.0, 0.0) for f in range(1, 6)])
    pred = _boxes([(f, 1, 0.0, 0.0) for f in range(1, 5)] + [(5, 1, 50.0, 50.0)])
    r = mot_metrics(gt, pred)
    assert (r.mt, r.pt, r.ml) == (0, 1, 0)
    assert (r.mt_motmetrics, r.pt_motmetrics, r.ml_motmetrics) == (1, 0, 0)


def test_idsw_differs_after_a_gap() -> None:
    # Frame 1: object 1 matched to hypothesis 10.  Frame 2: object 1 unmatched (a far-away
    # hypothesis 30 exists).  Frame 3: hypotheses 10 (IoU 0.6) and 20 (IoU 1) both overlap it.
    # motmetrics keeps the old pairing 1-10 (no switch); TrackEval only favours pairings of the
    # previous frame, takes the best IoU 1-20 and counts a switch.
    gt = _boxes([(1, 1, 0.0, 0.0), (2, 1, 0.0, 0.0), (3, 1, 0.0, 0.0)])
    pred = _boxes([(1, 10, 0.0, 0.0), (2, 30, 80.0, 80.0), (3, 10, 2.5, 0.0), (3, 20, 0.0, 0.0)])
    assert box_iou(gt.ltwh[:1], pred.ltwh[2:3])[0, 0] == pytest.approx(0.6)
    r = mot_metrics(gt, pred)
    assert r.idsw == 1 and r.idsw_motmetrics == 0
    assert r.mota == pytest.approx((2 - 2 - 1) / 3)
    assert r.mota_motmetrics == pytest.approx((2 - 2 - 0) / 3)


def test_frag_differs() -> None:
    # Object 1 is tracked in frames 1 and 3 and absent from the ground truth in frame 2 (while
    # object 2 and a hypothesis are there): TrackEval sees a restart (Frag 1), motmetrics only
    # looks at the object's own rows (Frag 0).
    gt = _boxes([(1, 1, 0.0, 0.0), (2, 2, 50.0, 0.0), (3, 1, 0.0, 0.0)])
    pred = _boxes([(1, 10, 0.0, 0.0), (2, 20, 50.0, 0.0), (3, 10, 0.0, 0.0)])
    r = mot_metrics(gt, pred)
    assert r.frag == 1 and r.frag_motmetrics == 0
    # A frame without any hypothesis: TrackEval keeps the object "tracked" (Frag 0),
    # motmetrics counts the miss as a fragmentation (Frag 1).
    gt = _boxes([(1, 1, 0.0, 0.0), (2, 1, 0.0, 0.0), (3, 1, 0.0, 0.0)])
    pred = _boxes([(1, 10, 0.0, 0.0), (3, 10, 0.0, 0.0)])
    r = mot_metrics(gt, pred)
    assert r.frag == 0 and r.frag_motmetrics == 1
    assert r.fn == 1 and r.idsw == 0 and r.idsw_motmetrics == 0


def test_iou_threshold() -> None:
    gt = _boxes([(1, 1, 0.0, 0.0)])
    pred = _boxes([(1, 5, 2.5, 0.0)])  # IoU 0.6
    assert mot_metrics(gt, pred, iou_threshold=0.5).tp == 1
    r = mot_metrics(gt, pred, iou_threshold=0.7)
    assert (r.tp, r.fp, r.fn) == (0, 1, 1)
    with pytest.raises(ValueError):
        mot_metrics(gt, pred, iou_threshold=0.0)


def test_empty_sides() -> None:
    gt = _boxes([(1, 1, 0.0, 0.0), (2, 1, 0.0, 0.0)])
    r = mot_metrics(gt, Boxes.empty())
    assert (r.tp, r.fp, r.fn, r.ml, r.num_pred_ids) == (0, 0, 2, 1, 0)
    assert r.mota == 0.0 and r.hota == 0.0 and math.isnan(r.motp)
    r = mot_metrics(Boxes.empty(), gt)
    assert (r.tp, r.fp, r.fn, r.num_gt_ids) == (0, 2, 0, 0)
    with pytest.raises(EyeskyError, match="no boxes"):
        mot_metrics(Boxes.empty(), Boxes.empty())
    with pytest.raises(EyeskyError, match="no sequences"):
        mot_metrics_combined([])


def test_bad_input() -> None:
    gt = _boxes([(1, 1, 0.0, 0.0)])
    dup = _boxes([(1, 3, 0.0, 0.0), (1, 3, 5.0, 0.0)])
    with pytest.raises(EyeskyError, match="track id 3 more than once in frame 1"):
        mot_metrics(gt, dup)
    bad = Boxes.from_arrays(frame=[1], id=[1], ltwh=[[0.0, np.nan, 10.0, 10.0]])
    with pytest.raises(EyeskyError, match="not finite"):
        mot_metrics(bad, gt)


def test_box_iou() -> None:
    a = np.array([[0.0, 0.0, 10.0, 10.0], [0.0, 0.0, 0.0, 10.0]])
    b = np.array([[5.0, 0.0, 10.0, 10.0], [0.0, 0.0, 10.0, 10.0], [20.0, 20.0, 1.0, 1.0]])
    np.testing.assert_allclose(box_iou(a, b), [[50 / 150, 1.0, 0.0], [0.0, 0.0, 0.0]])
    assert box_iou(np.zeros((0, 4)), b).shape == (0, 3)


def test_markdown_and_dict(results: dict[str, MotMetrics]) -> None:
    md = results["TUD-Campus"].to_markdown("TUD-Campus")
    assert md.startswith("### TUD-Campus") and "| 52.6 |" in md
    d = results["TUD-Campus"].as_dict()
    assert d["idsw"] == 7 and d["idsw_motmetrics"] == 7
