from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eyesky.evaluation.mot import mot_metrics
from eyesky.io.detections import read_ground_truth
from eyesky.records import Boxes
from eyesky.tracking.faults import DetectorFaults, detections_from_ground_truth
from eyesky.tracking.iou import track_detections
from eyesky.tracking.tnt import TntConfig, TntTracker, tnt_track

MDMT = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mdmt_multidrone_mot_gt"


@pytest.fixture(scope="module")
def held_out():
    """Sequence 34-1 (held out from training), 300 frames, 48 objects, faulty detections."""
    gt = read_ground_truth(MDMT / "gt_mot" / "34-1.txt")
    det = detections_from_ground_truth(gt, np.random.default_rng(0), DetectorFaults(0.05, 0.2))
    return gt, det


def _walker(frames, x0=100.0, vx=3.0, y=200.0, score=0.8):
    f = np.asarray(list(frames))
    ltwh = np.c_[
        x0 + vx * (f - 1), np.full(len(f), y), np.full(len(f), 20.0), np.full(len(f), 40.0)
    ]
    return Boxes.from_arrays(frame=f, ltwh=ltwh, score=np.full(len(f), score))


def test_tnt_beats_the_iou_tracker_on_a_real_drone_sequence(held_out):
    gt, det = held_out
    iou = mot_metrics(gt, track_detections(det), motmetrics=False)
    tnt = mot_metrics(gt, tnt_track(det), motmetrics=False)
    # measured: IDF1 0.49 (IoU) vs 0.88 (TNT); HOTA 0.42 vs 0.71; IDSW 103 vs 9
    assert tnt.idf1 >= iou.idf1 + 0.25
    assert tnt.hota >= iou.hota + 0.15
    assert tnt.idsw < iou.idsw


def test_online_emits_each_frame_once_after_lag_frames(held_out):
    gt, det = held_out
    cfg = TntConfig()
    n = int(det.frame.max())
    by_frame = det.by_frame()
    tracker = TntTracker(cfg)
    outs = []
    for k in range(1, n + 1):
        out = tracker.update(by_frame.get(k, Boxes.empty()))
        assert set(out.frame.tolist()) <= {k - cfg.lag}  # frame k - lag, and only it
        outs.append(out)
    rest = tracker.flush()
    assert set(rest.frame.tolist()) <= set(range(n - cfg.lag + 1, n + 1))
    online = Boxes.concat([*outs, rest])
    offline = tnt_track(det, config=cfg)
    # the same boxes as offline for nearly every frame, and about the same identities
    key = lambda b: {(int(f), *np.round(x, 2)) for f, x in zip(b.frame, b.ltwh, strict=True)}  # noqa: E731
    on, off = key(online), key(offline)
    assert len(on & off) >= 0.9 * len(off)
    m_on = mot_metrics(gt, online, motmetrics=False)
    m_off = mot_metrics(gt, offline, motmetrics=False)
    assert m_on.idf1 >= m_off.idf1 - 0.03


def test_a_broken_trajectory_is_one_track_with_the_gap_filled():
    a = _walker(range(1, 31))
    b = _walker(range(56, 90))  # hidden for 25 frames
    other = _walker(range(1, 90), x0=100.0, vx=0.0, y=600.0)  # someone else, standing
    tracks = tnt_track(Boxes.concat([a, b, other]))
    walker = tracks.select(tracks.ltwh[:, 1] < 400)
    assert len(np.unique(walker.id)) == 1
    assert set(walker.frame.tolist()) == set(range(1, 90))  # 31..55 interpolated
    mid = walker.select(walker.frame == 43)
    np.testing.assert_allclose(mid.ltwh[0, 0], 100 + 3 * 42, atol=1.0)
    assert len(np.unique(tracks.id)) == 2


def test_world_positions_veto_an_impossible_link():
    a = _walker(range(1, 31))
    b = _walker(range(41, 70))
    assert len(np.unique(tnt_track(Boxes.concat([a, b])).id)) == 1
    wa = np.zeros((len(a), 3))
    wb = np.tile([200.0, 0.0, 0.0], (len(b), 1))  # 200 m away after 1/3 s
    both = Boxes.concat([a.with_world(wa), b.with_world(wb)])
    assert len(np.unique(tnt_track(both).id)) == 2


def test_low_confidence_box_size_is_the_moving_average_of_the_past_k():
    # Eq. 12: a detection with score < 0.2 keeps its centre but takes the mean size of the
    # previous k boxes of its track
    w = _walker(range(1, 31))
    ltwh = w.ltwh.copy()
    ltwh[:, 2] += np.arange(30) * 0.5  # the box grows slowly
    q = 19  # frame 20
    centre = ltwh[q, :2] + ltwh[q, 2:] / 2
    ltwh[q, 2:] *= 1.3  # a bad, low-confidence box (still linked: IoU 0.6)
    ltwh[q, :2] = centre - ltwh[q, 2:] / 2
    score = w.score.copy()
    score[q] = 0.15
    dets = Boxes.from_arrays(frame=w.frame, ltwh=ltwh, score=score)
    cfg = TntConfig(smooth_k=5)
    out = tnt_track(dets, config=cfg)
    box = out.select(out.frame == 20).ltwh[0]
    np.testing.assert_allclose(box[2:], ltwh[q - 5 : q, 2:].mean(axis=0))
    np.testing.assert_allclose(box[:2] + box[2:] / 2, centre)
    np.testing.assert_allclose(out.select(out.frame == 19).ltwh[0], ltwh[18])  # untouched


def test_config_and_empty_input():
    with pytest.raises(ValueError):
        TntConfig(lag=90, step=10, window=96)
    assert len(tnt_track(Boxes.empty())) == 0
    tracker = TntTracker()
    assert len(tracker.flush()) == 0
    assert len(tracker.update(Boxes.empty())) == 0
    assert len(tracker.flush()) == 0


def test_track_confidence_drops_a_persistent_false_positive():
    # a walker scoring like a real detection, and clutter standing still for 120 frames whose
    # boxes score 0.4-0.62, overlapping the walker's 0.55-0.95 (no per-box threshold separates
    # them; the track's mean does)
    rng = np.random.default_rng(4)
    walker = _walker(range(1, 121))
    walker = Boxes.from_arrays(
        frame=walker.frame, ltwh=walker.ltwh, score=rng.uniform(0.55, 0.95, len(walker))
    )
    clutter = _walker(range(1, 121), x0=600.0, vx=0.0, y=500.0)
    clutter = Boxes.from_arrays(
        frame=clutter.frame, ltwh=clutter.ltwh, score=rng.uniform(0.4, 0.62, len(clutter))
    )
    dets = Boxes.concat([walker, clutter])
    assert len(np.unique(tnt_track(dets, config=TntConfig(min_confidence=0.0)).id)) == 2
    tracks = tnt_track(dets)
    assert len(np.unique(tracks.id)) == 1
    assert np.all(tracks.ltwh[:, 1] < 400)  # the walker's
    online = TntTracker()
    out = [online.update(dets.select(dets.frame == k)) for k in range(1, 121)]
    kept = Boxes.concat([*out, online.flush()])
    walker_rows = kept.ltwh[:, 1] < 400
    assert walker_rows.sum() >= 110
    # online, the clutter's first frames may go out before its mean score is known (lag 32);
    # once found out, it stops
    late = kept.frame > 60
    assert not np.any(late & ~walker_rows), kept.frame[~walker_rows]


def test_the_gap_filled_boxes_are_marked_interpolated():
    """The estimator must know which boxes no detection stands behind."""
    a = _walker(range(1, 31))
    b = _walker(range(56, 90))
    tracks = tnt_track(Boxes.concat([a, b]))
    filled = set(range(31, 56))
    assert set(tracks.frame[tracks.interpolated].tolist()) == filled
    assert not (set(tracks.frame[~tracks.interpolated].tolist()) & filled)
