"""The first-version tracker: IoU association of detections between frames.

Each live track predicts its next box from its last box and a smoothed pixel velocity;
detections are assigned to predictions by the Hungarian method on IoU (scipy), keeping pairs
with IoU >= ``iou_threshold`` (the paper uses 0.3 for fast drone motion).  A track is reported
once it has ``min_hits`` matches and dies after ``max_age`` frames unmatched.  Later issues
replace it with TNT; it stays as the baseline.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from eyesky.records import Array, Boxes
from eyesky.tracking.config import TrackerConfig


def iou_matrix(a: ArrayLike, b: ArrayLike) -> Array:
    """IoU of every box in ``a`` (N, 4) with every box in ``b`` (M, 4), ltwh [px] -> (N, M).

    The one box IoU of the package (the tracker, the oracle and the MOT metrics all use it).
    Boxes are ``(left, top, width, height)`` in continuous coordinates (no ``+1`` pixel
    convention).  A degenerate box (area ``w·h <= eps``: zero or negative width or height)
    has IoU 0 with every box, an identical copy of itself included: TrackEval's rule
    (``_calculate_box_ious``), which the MOT metrics must reproduce, and a box with no area
    has nothing to associate by.
    """
    a = np.asarray(a, dtype=float).reshape(-1, 4)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    ax0, ay0 = a[:, 0:1], a[:, 1:2]
    ax1, ay1 = ax0 + a[:, 2:3], ay0 + a[:, 3:4]
    bx0, by0 = b[:, 0][None, :], b[:, 1][None, :]
    bx1, by1 = bx0 + b[:, 2][None, :], by0 + b[:, 3][None, :]
    iw = np.maximum(np.minimum(ax1, bx1) - np.maximum(ax0, bx0), 0.0)
    ih = np.maximum(np.minimum(ay1, by1) - np.maximum(ay0, by0), 0.0)
    inter = iw * ih
    area_a = a[:, 2:3] * a[:, 3:4]
    area_b = (b[:, 2] * b[:, 3])[None, :]
    union = area_a + area_b - inter
    eps = np.finfo(float).eps
    valid = (area_a > eps) & (area_b > eps) & (union > eps)
    return np.where(valid, inter / np.where(valid, union, 1.0), 0.0)


@dataclass
class _Track:
    id: int
    box: Array  # (4,) last matched box, ltwh
    velocity: Array = field(default_factory=lambda: np.zeros(2))  # px / frame, box centre
    hits: int = 1
    misses: int = 0
    categories: Counter[int] = field(default_factory=Counter)

    def predicted(self) -> Array:
        b = self.box.copy()
        b[:2] += self.velocity * (self.misses + 1)
        return b


class IouTracker:
    """``update(detections of one frame) -> the confirmed tracks' boxes in that frame``."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._tracks: list[_Track] = []
        self._next_id = 1

    @property
    def live(self) -> int:
        """Tracks alive (confirmed or not)."""
        return len(self._tracks)

    def update(self, dets: Boxes) -> Boxes:
        """Associate one frame's detections; returns them with track ids (confirmed only)."""
        cfg = self.config
        dets = dets.select(dets.score >= cfg.min_score)
        preds = np.array([t.predicted() for t in self._tracks]).reshape(-1, 4)
        iou = iou_matrix(preds, dets.ltwh)
        matched_t: dict[int, int] = {}
        if iou.size:
            rows, cols = linear_sum_assignment(-iou)
            for r, c in zip(rows, cols, strict=True):
                if iou[r, c] >= cfg.iou_threshold:
                    matched_t[c] = r
        ids = np.full(len(dets), -1, dtype=np.int64)
        report = np.zeros(len(dets), dtype=bool)
        for c, r in matched_t.items():
            t = self._tracks[r]
            new_c = dets.ltwh[c, :2] + dets.ltwh[c, 2:] / 2
            old_c = t.box[:2] + t.box[2:] / 2
            v = (new_c - old_c) / (t.misses + 1)
            t.velocity = 0.5 * t.velocity + 0.5 * v
            t.box = dets.ltwh[c].copy()
            t.hits += 1
            t.misses = 0
            t.categories[int(dets.category[c])] += 1
            ids[c] = t.id
            report[c] = t.hits >= cfg.min_hits
        matched_rows = set(matched_t.values())
        for r, t in enumerate(self._tracks):
            if r not in matched_rows:
                t.misses += 1
        self._tracks = [t for t in self._tracks if t.misses <= cfg.max_age]
        for c in range(len(dets)):
            if c not in matched_t:
                t = _Track(self._next_id, dets.ltwh[c].copy())
                t.categories[int(dets.category[c])] += 1
                self._tracks.append(t)
                ids[c] = t.id
                report[c] = cfg.min_hits <= 1
                self._next_id += 1
        by_id = {t.id: t for t in self._tracks}
        cats = np.array(
            [by_id[i].categories.most_common(1)[0][0] if i in by_id else -1 for i in ids],
            dtype=np.int64,
        )
        out = dets.with_ids(ids)
        out = Boxes.from_arrays(
            frame=out.frame,
            ltwh=out.ltwh,
            id=out.id,
            score=out.score,
            category=cats,
            visibility=out.visibility,
        )
        return out.select(report)


def track_detections(dets: Boxes, config: TrackerConfig | None = None) -> Boxes:
    """Track a whole detection table offline (frames in order; gaps are empty frames)."""
    tracker = IouTracker(config)
    by_frame = dets.by_frame()
    if not by_frame:
        return Boxes.empty()
    out = [tracker.update(by_frame.get(k, Boxes.empty())) for k in range(1, max(by_frame) + 1)]
    return Boxes.concat(out)
