from __future__ import annotations

import cv2
import numpy as np
import pytest

from eyesky.records import Boxes
from eyesky.tracking.tracklets import (
    TrackletView,
    build_tracklets,
    motion_from_boxes,
    motion_from_images,
    pair_feature_stack,
    pair_features,
)


def _boxes(rng, n):
    xy = rng.uniform(0, 1500, (n, 2))
    wh = rng.uniform(15, 40, (n, 2))
    return np.hstack([xy, wh])


def test_motion_from_boxes_recovers_a_known_shift(rng):
    prev = _boxes(rng, 60)
    shift = np.array([37.0, -21.0])
    cur = prev.copy()
    cur[:, :2] += shift + rng.normal(0, 0.7, (60, 2))
    cur[:10, :2] += rng.uniform(-60, 60, (10, 2))  # ten objects move on their own
    cur = cur[rng.permutation(60)][:55]  # and five are missed
    A = motion_from_boxes(prev, cur)
    np.testing.assert_allclose(A[:, :2], np.eye(2))
    np.testing.assert_allclose(A[:, 2], shift, atol=0.5)


def test_motion_from_boxes_is_identity_without_agreement(rng):
    A = motion_from_boxes(_boxes(rng, 1), _boxes(rng, 1))
    np.testing.assert_allclose(A, [[1, 0, 0], [0, 1, 0]])


def test_motion_from_images_recovers_a_known_shift(rng):
    base = cv2.GaussianBlur((rng.random((400, 500)) * 255).astype(np.uint8), (5, 5), 0)
    M = np.array([[1.0, 0.0, 6.0], [0.0, 1.0, -4.0]])
    cur = cv2.warpAffine(base, M, (500, 400))
    A = motion_from_images(base, cur, np.zeros((0, 4)))
    assert A is not None
    np.testing.assert_allclose(A[:, 2], [6.0, -4.0], atol=0.3)
    np.testing.assert_allclose(A[:, :2], np.eye(2), atol=0.01)


@pytest.mark.parametrize("size", [(540, 960), (1080, 1920)])
def test_motion_from_large_images_is_measured_at_low_resolution(rng, size):
    """Above MOTION_MAX_SIDE the images are halved first (4x less work a halving); the shift
    comes back in full-resolution pixels, a moving object's box still masked out."""
    h, w = size
    base = cv2.GaussianBlur((rng.random((h, w)) * 255).astype(np.uint8), (9, 9), 0)
    M = np.array([[1.0, 0.0, 11.3], [0.0, 1.0, -7.6]])
    cur = cv2.warpAffine(base, M, (w, h))
    box = np.array([[w // 4, h // 4, w // 3, h // 3]], float)
    x, y, bw, bh = box[0].astype(int)
    cur[y : y + bh, x : x + bw] = np.roll(cur[y : y + bh, x : x + bw], 25, axis=1)  # it moves
    A = motion_from_images(base, cur, box)
    assert A is not None
    np.testing.assert_allclose(A[:, 2], [11.3, -7.6], atol=0.5)
    np.testing.assert_allclose(A[:, :2], np.eye(2), atol=0.01)


def _dets(rows):
    a = np.array(rows, dtype=float)
    return Boxes.from_arrays(frame=a[:, 0], ltwh=a[:, 1:5], score=np.full(len(a), 0.9))


def test_camera_motion_compensation_keeps_tracklets_whole(rng):
    # 20 static objects, the camera pans 40 px/frame: more than a box width, so plain IoU
    # between frames is 0 and only the compensated IoU links them.
    base = _boxes(rng, 20)
    base[:, 2:] = 30
    rows = []
    for k in range(1, 11):
        for b in base:
            rows.append((k, b[0] - 40 * k + rng.normal(0, 0.3), b[1], 30, 30))
    tl = build_tracklets(_dets(rows))
    assert tl.count == 20
    # the stabilised boxes of one tracklet stay put
    for m in tl.members():
        assert np.ptp(tl.stab_ltwh[m, 0]) < 3.0


def _purity_check(rows, truth):
    dets = _dets(rows)
    tl = build_tracklets(dets)
    truth = np.array(truth)[np.argsort(dets.frame, kind="stable")]
    for m in tl.members():
        assert len(set(truth[m])) == 1, "a tracklet holds two objects"
    return tl


def test_crossing_objects_do_not_switch():
    # Two objects cross at constant velocity: the tracklets' own motion tells them apart.
    rows, truth = [], []
    for k in range(1, 41):
        rows += [(k, 100 + 3 * k, 100, 30, 60), (k, 220 - 3 * k, 104, 30, 60)]
        truth += [0, 1]
    assert _purity_check(rows, truth).count == 2


def test_tracklets_split_where_two_objects_meet():
    # Two objects walk together, overlapping, for 10 frames, then part: a fake identity switch
    # is possible there, so the tracklets end where both links are about as good.
    rows, truth = [], []
    for k in range(1, 41):
        ya = 100.0 if k < 15 else 104.0 if k <= 25 else 100 - 3 * (k - 25)
        yb = 200.0 if k < 15 else 112.0 if k <= 25 else 112 + 3 * (k - 25)
        if 10 <= k < 15:
            ya, yb = 100 + (k - 9) * 0.8, 200 - (k - 9) * 17.6
        rows += [(k, 100, ya, 30, 60), (k, 104, yb, 30, 60)]
        truth += [0, 1]
    tl = _purity_check(rows, truth)
    assert tl.count > 2


def test_tracklet_splits_where_appearance_changes():
    # One box, continuous in position, whose colour switches at frame 6 (a fake identity
    # switch the IoU cannot see): the tracklet must split exactly there.
    rows = [(k, 100 + k, 100, 40, 80) for k in range(1, 11)]
    dets = _dets(rows)

    def frames(k):
        img = np.full((300, 300, 3), 128, np.uint8)
        colour = (0, 0, 255) if k < 6 else (255, 0, 0)
        cv2.rectangle(img, (100 + k, 100), (140 + k, 180), colour, -1)
        return img

    tl = build_tracklets(dets, frames)
    assert tl.count == 2
    assert set(tl.dets.frame[tl.label == tl.label[0]]) == set(range(1, 6))
    # the same detections without images form one tracklet
    assert build_tracklets(dets).count == 1


def test_pair_feature_stack_equals_single_pairs(rng):
    views = []
    for s in (1, 20, 30, 70):
        n = int(rng.integers(3, 15))
        boxes = _boxes(rng, n)
        views.append(TrackletView(np.arange(s, s + n), boxes))
    pairs = np.array([[0, 1], [0, 2], [1, 3], [2, 3]])
    stack = pair_feature_stack(views, pairs)
    for p, (i, j) in enumerate(pairs):
        np.testing.assert_allclose(stack[p], pair_features(views[i], views[j]))
    with pytest.raises(ValueError):
        pair_features(views[1], views[0])
