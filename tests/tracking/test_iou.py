from __future__ import annotations

import numpy as np

from eyesky.config import TrackerConfig
from eyesky.records import Boxes
from eyesky.tracking.iou import iou_matrix, track_detections


def test_iou_matrix_known_values():
    a = np.array([[0, 0, 10, 10], [100, 100, 5, 5]], float)
    b = np.array([[5, 0, 10, 10], [0, 0, 10, 10]], float)
    m = iou_matrix(a, b)
    np.testing.assert_allclose(m[0], [50 / 150, 1.0])
    np.testing.assert_allclose(m[1], [0.0, 0.0])


def test_iou_matrix_degenerate_boxes_have_zero_iou():
    # TrackEval's rule: a box with no area overlaps nothing, not even a copy of itself.
    a = np.array([[0, 0, 0, 10], [0, 0, 10, 0], [0, 0, 0, 0], [5, 5, -2, 4], [0, 0, 10, 10]])
    m = iou_matrix(a, a)
    np.testing.assert_array_equal(m[:4], 0.0)
    np.testing.assert_array_equal(m[:, :4], 0.0)
    assert m[4, 4] == 1.0
    assert iou_matrix(np.zeros((0, 4)), a).shape == (0, 5)
    assert iou_matrix(a, np.zeros((0, 4))).shape == (5, 0)


def test_the_metrics_use_the_trackers_iou():
    from eyesky.evaluation import box_iou

    assert box_iou is iou_matrix


def test_two_crossing_objects_keep_ids(rng):
    # Two objects moving in opposite directions along separate rows, with jitter and a gap.
    rows = []
    for k in range(1, 61):
        if k in (30, 31):  # both missed for two frames
            continue
        rows.append((k, 100 + 4 * k + rng.normal(0, 0.5), 100, 30, 60))
        rows.append((k, 400 - 4 * k + rng.normal(0, 0.5), 200, 30, 60))
    a = np.array(rows)
    dets = Boxes.from_arrays(frame=a[:, 0], ltwh=a[:, 1:5], score=np.full(len(a), 0.9))
    tr = track_detections(dets, TrackerConfig(min_hits=3))
    assert len(np.unique(tr.id)) == 2
    top = tr.select(tr.ltwh[:, 1] == 100)
    assert len(np.unique(top.id)) == 1 and len(top) == 58 - 2  # first two frames are tentative


def test_low_scores_ignored_and_empty_input():
    dets = Boxes.from_arrays(
        frame=[1, 2, 3], ltwh=np.tile([0, 0, 10, 10], (3, 1)), score=[0.05] * 3
    )
    assert len(track_detections(dets)) == 0
    assert len(track_detections(Boxes.empty())) == 0
