"""Tracklets: detections of adjacent frames linked conservatively (TNT stage 1).

A tracklet is a run of detections, one per frame on consecutive frames, that are very likely
the same object.  Detections of frame k are linked to the tracklets alive at frame k-1 by IoU
after compensating for the camera's motion (threshold 0.3, the paper's value for fast drone
motion), by the Hungarian method.  In doubt the tracklet is split, never extended: a link is
refused when a second candidate is nearly as good (ambiguity), or when the colour histograms
of the two crops disagree (images given).  Joining the pieces across gaps and ambiguities is
the job of TrackletNet and the clustering (:mod:`eyesky.tracking.clustering`).

Camera motion between frames k-1 and k is a similarity ``x_k = s x_{k-1} + t`` in pixels:

- with images: sparse Lucas-Kanade flow of corner features and a RANSAC partial affine
  (``cv2.estimateAffinePartial2D``), objects' boxes masked out;
- without images: from the detections themselves — the mode of the displacements between
  boxes of similar size in the two frames (most of the scene moves with the camera, or at
  least a coherent crowd does), refined by the median over boxes matched after the shift.

The per-frame motions are chained into ``ref_A_frame``: affine maps from each frame's pixels
into the pixels of the sequence's first frame (the "stabilised" coordinates TrackletNet sees).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from eyesky.records import Array, Boxes, IntArray
from eyesky.tracking.config import TrackletConfig
from eyesky.tracking.iou import iou_matrix

log = logging.getLogger(__name__)

#: A source of images: ``frames(k) -> BGR image`` or an object with ``.read(k)``.
FrameReader = Callable[[int], np.ndarray] | Any

HIST_BINS = (8, 4)  # hue x saturation bins of the crop's colour histogram
WINDOW = 64  # TrackletNet's time window [frames]
CHANNELS = 6  # TrackletNet's input channels (x, y, w, h, mask A, mask B)


@dataclass(frozen=True)
class Tracklets:
    """Detections grouped into tracklets.

    ``dets``: the detections used (score >= min_score), sorted by frame.  ``label``: (N,)
    tracklet index of each detection, 0..count-1.  ``frames``: (F,) the frame numbers
    ``1..last``.  ``ref_A_frame``: (F, 2, 3) affine maps from frame k's pixels to the first
    frame's pixels (row k-1).  ``stab_ltwh``: (N, 4) the boxes in those stabilised
    coordinates.  ``appearance``: (N, D) L1-normalised colour histograms, or None.
    """

    dets: Boxes
    label: IntArray
    frames: IntArray
    ref_A_frame: Array
    stab_ltwh: Array
    appearance: Array | None

    @property
    def count(self) -> int:
        return int(self.label.max()) + 1 if len(self.label) else 0

    def members(self) -> list[IntArray]:
        """Indices into ``dets`` of each tracklet, in frame order."""
        order = np.lexsort((self.dets.frame, self.label))
        lab = self.label[order]
        cuts = np.flatnonzero(np.diff(lab)) + 1
        return [np.asarray(p, dtype=np.int64) for p in np.split(order, cuts)] if len(lab) else []


# ---------------------------------------------------------------------------------------------
# Camera motion


def similarity(s: float, t: Array) -> Array:
    """The 2x3 affine ``x -> s x + t``."""
    return np.array([[s, 0.0, t[0]], [0.0, s, t[1]]])


def compose(a: Array, b: Array) -> Array:
    """Affine ``a ∘ b`` (apply b first), both 2x3."""
    A = np.vstack([a, [0, 0, 1]])
    B = np.vstack([b, [0, 0, 1]])
    return (A @ B)[:2]


def invert(a: Array) -> Array:
    """Inverse of a 2x3 affine."""
    return np.linalg.inv(np.vstack([a, [0, 0, 1]]))[:2]


def transform_boxes(A: Array, ltwh: Array) -> Array:
    """Boxes (N, 4) ltwh through affine ``A`` (centre mapped, size scaled by sqrt|det|)."""
    ltwh = np.asarray(ltwh, dtype=float).reshape(-1, 4)
    c = ltwh[:, :2] + ltwh[:, 2:] / 2
    c2 = c @ A[:, :2].T + A[:, 2]
    s = float(np.sqrt(abs(np.linalg.det(A[:, :2]))))
    wh = ltwh[:, 2:] * s
    return np.hstack([c2 - wh / 2, wh])


def transform_boxes_each(A: Array, ltwh: Array) -> Array:
    """Boxes (N, 4) through one affine each, ``A`` (N, 2, 3) (as :func:`transform_boxes`)."""
    ltwh = np.asarray(ltwh, dtype=float).reshape(-1, 4)
    c = ltwh[:, :2] + ltwh[:, 2:] / 2
    c2 = np.einsum("nij,nj->ni", A[:, :, :2], c) + A[:, :, 2]
    s = np.sqrt(np.abs(np.linalg.det(A[:, :, :2])))[:, None]
    wh = ltwh[:, 2:] * s
    return np.hstack([c2 - wh / 2, wh])


def motion_from_boxes(prev: Array, cur: Array, max_shift: float | None = None) -> Array:
    """Camera motion prev -> cur (2x3 translation) from two frames' boxes (N, 4), (M, 4) ltwh.

    The mode of the centre displacements between boxes of similar size (a 2D histogram with
    bins of a third of the median box height, the best 3x3 block), refined by the median
    displacement of the pairs near the mode.  Identity when too few boxes agree.
    """
    if len(prev) < 2 or len(cur) < 2:
        return similarity(1.0, np.zeros(2))
    h = float(np.median(np.r_[prev[:, 3], cur[:, 3]]))
    tol = max(h / 3.0, 1.0)
    if max_shift is None:
        max_shift = max(8.0 * h, 64.0)
    cp = prev[:, :2] + prev[:, 2:] / 2
    cc = cur[:, :2] + cur[:, 2:] / 2
    d = cc[None, :, :] - cp[:, None, :]  # (N, M, 2)
    ratio = cur[None, :, 3] / np.maximum(prev[:, None, 3], 1e-6)
    ok = (ratio > 0.7) & (ratio < 1.4) & (np.abs(d).max(axis=2) < max_shift)
    dv = d[ok]
    if len(dv) < 2:
        return similarity(1.0, np.zeros(2))
    # dense histogram of the displacements, cells of ``tol``, summed over 3x3 blocks
    cell = np.floor(dv / tol).astype(np.int64)
    lo = cell.min(axis=0) - 1
    cell -= lo
    dims = cell.max(axis=0) + 2
    hist = np.bincount(cell[:, 0] * dims[1] + cell[:, 1], minlength=dims[0] * dims[1])
    hist = hist.reshape(dims[0], dims[1])
    pad = np.pad(hist, 1)
    block = np.zeros_like(hist)
    for i in (-1, 0, 1):
        for j in (-1, 0, 1):
            block += pad[1 + i : 1 + i + dims[0], 1 + j : 1 + j + dims[1]]
    flat = int(np.argmax(block))
    best = np.array([flat // dims[1], flat % dims[1]]) + lo
    best_n = int(block.flat[flat])
    centre = (best + 0.5) * tol
    near = np.abs(dv - centre).max(axis=1) < 1.5 * tol
    if best_n < 2 or near.sum() < 2:
        return similarity(1.0, np.zeros(2))
    if near.sum() < max(3, 0.3 * min(len(prev), len(cur))):
        return similarity(1.0, np.zeros(2))  # no coherent motion: assume none
    # Translation only: a scale from box-size ratios is too noisy under detector jitter
    # (1 % of scale is 10 px at the image border), and zoom between frames is small.
    return similarity(1.0, np.median(dv[near], axis=0))


#: Camera motion is estimated on the images halved until their long side is at most this
#: [px]: corners and optical flow at 960x540 cost ~37 ms a frame, three quarters of TNT's own
#: per-frame work there, and a similarity between frames needs no full resolution.
MOTION_MAX_SIDE = 640


def motion_from_images(
    prev_gray: np.ndarray, cur_gray: np.ndarray, boxes: Array, max_side: int | None = None
) -> Array | None:
    """Camera motion prev -> cur (2x3 partial affine) by sparse optical flow; None on failure.

    ``boxes``: the previous frame's detections (N, 4), masked out so that moving objects do
    not vote.  Measured on the images halved until their long side is at most
    ``max_side`` (default :data:`MOTION_MAX_SIDE`; the motion is returned in full-resolution
    pixels).
    """
    import cv2

    limit = MOTION_MAX_SIDE if max_side is None else max_side
    f = 1
    while max(prev_gray.shape[:2]) / f > limit:
        f *= 2
    if f > 1:
        size = (prev_gray.shape[1] // f, prev_gray.shape[0] // f)
        prev_gray = cv2.resize(prev_gray, size, interpolation=cv2.INTER_AREA)
        cur_gray = cv2.resize(cur_gray, size, interpolation=cv2.INTER_AREA)
    mask = np.full(prev_gray.shape[:2], 255, np.uint8)
    b = np.asarray(boxes, float).reshape(-1, 4)
    if f == 1:
        b = b.astype(int)
        lo, hi = b[:, :2], b[:, :2] + b[:, 2:]
    else:  # every pixel a box touches
        lo = np.floor(b[:, :2] / f).astype(int)
        hi = np.ceil((b[:, :2] + b[:, 2:]) / f).astype(int)
    for (x0, y0), (x1, y1) in zip(lo, hi, strict=True):
        mask[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] = 0
    p0 = cv2.goodFeaturesToTrack(prev_gray, 400, 0.01, max(8 // f, 4), mask=mask)
    if p0 is None or len(p0) < 8:
        return None
    p1, st, _ = cv2.calcOpticalFlowPyrLK(prev_gray, cur_gray, p0, None)
    good = st.reshape(-1) == 1
    if good.sum() < 8:
        return None
    # RANSAC's 3 px inlier bound in full-resolution pixels
    A, inl = cv2.estimateAffinePartial2D(
        p0[good], p1[good], method=cv2.RANSAC, ransacReprojThreshold=3.0 / f
    )
    if A is None or inl is None or inl.sum() < 6:
        return None
    A = np.asarray(A, dtype=float)
    A[:, 2] *= f  # (the linear part is the same at every scale)
    return A


# ---------------------------------------------------------------------------------------------
# Appearance


def colour_histograms(image: np.ndarray, ltwh: Array) -> Array:
    """Hue-saturation histograms (N, 8*4) of the crops, L1-normalised (uniform if empty)."""
    import cv2

    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV) if image.ndim == 3 else None
    H, W = image.shape[:2]
    out = np.full((len(ltwh), HIST_BINS[0] * HIST_BINS[1]), 1.0 / (HIST_BINS[0] * HIST_BINS[1]))
    if hsv is None:
        return out
    for i, (x, y, w, h) in enumerate(np.asarray(ltwh).reshape(-1, 4)):
        # the inner part of the box: less background
        x0, x1 = int(max(x + 0.15 * w, 0)), int(min(x + 0.85 * w, W))
        y0, y1 = int(max(y + 0.1 * h, 0)), int(min(y + 0.9 * h, H))
        if x1 - x0 < 2 or y1 - y0 < 2:
            continue
        hist = cv2.calcHist([hsv[y0:y1, x0:x1]], [0, 1], None, list(HIST_BINS), [0, 180, 0, 256])
        hist = hist.reshape(-1).astype(float)
        if hist.sum() > 0:
            out[i] = hist / hist.sum()
    return out


def bhattacharyya(p: Array, q: Array) -> Array:
    """Bhattacharyya distance sqrt(1 - sum sqrt(p q)) between L1-normalised rows."""
    bc = np.sqrt(np.clip(p, 0, None) * np.clip(q, 0, None)).sum(axis=-1)
    return np.sqrt(np.clip(1.0 - bc, 0.0, 1.0))


def _read(frames: FrameReader, k: int) -> np.ndarray | None:
    from eyesky.errors import EyeskyError

    try:
        img = frames.read(k) if hasattr(frames, "read") else frames(k)
    except (IndexError, KeyError, OSError, EyeskyError):
        return None  # a frame that cannot be read: no appearance, motion from the boxes
    return None if img is None else np.asarray(img)


# ---------------------------------------------------------------------------------------------
# Linking


@dataclass
class _Live:
    label: int
    box: Array  # last box, pixels of its frame
    velocity: Array  # own motion, stabilised px / frame
    hist: Array | None


@dataclass(frozen=True)
class FrameLinks:
    """One frame's result from :meth:`TrackletBuilder.add`: ``label`` (M,) tracklet of each
    box, ``ref_A_frame`` (2, 3) this frame's pixels -> reference pixels, ``stab_ltwh`` (M, 4),
    ``hists`` (M, D) or None."""

    label: IntArray
    ref_A_frame: Array
    stab_ltwh: Array
    hists: Array | None


class TrackletBuilder:
    """Causal, incremental tracklet linking: ``add(one frame's boxes) -> FrameLinks``.

    Frames must be added in order, one call per frame (empty frames too).  Boxes are used as
    given (the caller drops low scores).  ``hists`` or ``image`` give appearance; ``step`` or
    ``image`` (with the previous frame's image) give the camera motion, else it is estimated
    from the boxes.
    """

    def __init__(self, config: TrackletConfig | None = None) -> None:
        self.config = config or TrackletConfig()
        self._live: list[_Live] = []
        self._next_label = 0
        self._A = similarity(1.0, np.zeros(2))
        self._prev_A = self._A
        self._prev_box = np.zeros((0, 4))
        self._prev_gray: np.ndarray | None = None
        self._frames = 0

    @property
    def count(self) -> int:
        """Tracklets started so far."""
        return self._next_label

    def add(
        self,
        ltwh: Array,
        image: np.ndarray | None = None,
        hists: Array | None = None,
        step: Array | None = None,
    ) -> FrameLinks:
        cfg = self.config
        cur = np.asarray(ltwh, dtype=float).reshape(-1, 4)
        gray = None
        if image is not None:
            import cv2

            gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
            if hists is None:
                hists = colour_histograms(image, cur)
        first = self._frames == 0
        self._frames += 1
        if not first and step is None and gray is not None and self._prev_gray is not None:
            step = motion_from_images(self._prev_gray, gray, self._prev_box)
        if not first and step is None:
            step = motion_from_boxes(self._prev_box, cur)
        if first:
            step = None
        prev_A = self._A
        if step is not None:
            self._A = compose(self._A, invert(step))  # ref <- k-1 <- k
        A = self._A
        live = self._live
        if live and step is not None:
            s = float(np.sqrt(abs(np.linalg.det(step[:, :2]))))
            pred = transform_boxes(step, np.array([t.box for t in live]))
            pred[:, :2] += np.array([t.velocity for t in live]) * s
        else:
            pred = np.array([t.box for t in live]).reshape(-1, 4)
        iou = iou_matrix(pred, cur)
        # link[c]: the live tracklet box c continues (-1: none); vectorised over the matches
        link = np.full(len(cur), -1, np.int64)
        if iou.size:
            r_idx, c_idx = linear_sum_assignment(-iou)
            thr = cfg.iou_threshold
            best = iou[r_idx, c_idx]
            # the second-best IoU in the match's row (without its column) and column
            # (without its row): the two largest of each row and column
            second = np.maximum(_second_best(iou, r_idx, c_idx), _second_best(iou.T, c_idx, r_idx))
            ok = (best >= thr) & ~((second >= thr) & (best - second < cfg.ambiguity))
            if hists is not None:
                for q in np.flatnonzero(ok):  # looks different: split
                    t_hist, h_c = live[r_idx[q]].hist, hists[c_idx[q]]
                    if t_hist is not None and h_c.sum() > 0:
                        ok[q] = bhattacharyya(t_hist, h_c) <= cfg.max_hist_distance
            link[c_idx[ok]] = r_idx[ok]
        label = np.full(len(cur), -1, dtype=np.int64)
        stab = transform_boxes(A, cur)
        linked = np.flatnonzero(link >= 0)
        if len(linked):
            s_prev = transform_boxes(prev_A, np.array([live[r].box for r in link[linked]]))
            v_all = (stab[linked, :2] + stab[linked, 2:] / 2) - (s_prev[:, :2] + s_prev[:, 2:] / 2)
        new_live: list[_Live] = []
        q = 0
        for c in range(len(cur)):
            h_i = hists[c] if hists is not None and hists[c].sum() > 0 else None
            if link[c] >= 0:
                t = live[link[c]]
                t.velocity = 0.6 * t.velocity + 0.4 * v_all[q]
                q += 1
                t.box = cur[c].copy()
                if h_i is not None:
                    t.hist = h_i if t.hist is None else 0.8 * t.hist + 0.2 * h_i
                label[c] = t.label
                new_live.append(t)
            else:
                label[c] = self._next_label
                new_live.append(_Live(self._next_label, cur[c].copy(), np.zeros(2), h_i))
                self._next_label += 1
        self._live = new_live
        self._prev_box = cur
        self._prev_gray = gray
        return FrameLinks(label, A.copy(), stab, hists)


def _second_best(m: Array, rows: IntArray, cols: IntArray) -> Array:
    """Per match (rows[q], cols[q]): the largest entry of row ``rows[q]`` of ``m`` outside
    column ``cols[q]`` (0 for a one-column matrix)."""
    if m.shape[1] < 2:
        return np.zeros(len(rows))
    top2 = np.partition(m[rows], m.shape[1] - 2, axis=1)[:, -2:]  # (second, first)
    first_is_col = m[rows].argmax(axis=1) == cols
    return np.maximum(np.where(first_is_col, top2[:, 0], top2[:, 1]), 0.0)


def build_tracklets(
    dets: Boxes,
    frames: FrameReader | None = None,
    config: TrackletConfig | None = None,
    first_frame: int = 1,
) -> Tracklets:
    """Conservative tracklets of ``dets`` (frames ``first_frame..max``; gaps are empty frames).

    ``frames``: images (``frames(k)`` or ``frames.read(k)``) for appearance and image-based
    camera motion (optional).
    """
    cfg = config or TrackletConfig()
    keep = np.flatnonzero(dets.score >= cfg.min_score)
    keep = keep[np.argsort(dets.frame[keep], kind="stable")]
    dets = dets.select(keep)
    n = len(dets)
    last = int(dets.frame.max()) if n else first_frame - 1
    frame_numbers = np.arange(first_frame, last + 1, dtype=np.int64)
    ref_A = np.zeros((len(frame_numbers), 2, 3))
    label = np.full(n, -1, dtype=np.int64)
    stab = np.zeros((n, 4))
    hists = np.zeros((n, HIST_BINS[0] * HIST_BINS[1])) if frames is not None else None
    starts = np.searchsorted(dets.frame, frame_numbers, side="left")
    ends = np.searchsorted(dets.frame, frame_numbers, side="right")
    builder = TrackletBuilder(cfg)
    for f, k in enumerate(frame_numbers):
        sl = slice(starts[f], ends[f])
        img = _read(frames, int(k)) if frames is not None else None
        res = builder.add(dets.ltwh[sl], image=img)
        label[sl] = res.label
        stab[sl] = res.stab_ltwh
        ref_A[f] = res.ref_A_frame
        if hists is not None and res.hists is not None:
            hists[sl] = res.hists
    return Tracklets(dets, label, frame_numbers, ref_A, stab, hists)


# ---------------------------------------------------------------------------------------------
# TrackletNet's view of tracklets (pure numpy; the network is in trackletnet.py)


@dataclass(frozen=True)
class TrackletView:
    """One tracklet as TrackletNet sees it: ``frames`` (L,) increasing, ``boxes`` (L, 4)
    stabilised ltwh [px]."""

    frames: IntArray
    boxes: Array

    @property
    def start(self) -> int:
        return int(self.frames[0])

    @property
    def end(self) -> int:
        return int(self.frames[-1])


def pair_features(a: TrackletView, b: TrackletView, window: int = WINDOW) -> Array:
    """The (6, window) input for the pair ``a`` before ``b`` (see the module docstring)."""
    if a.end >= b.start:
        raise ValueError(f"pair overlaps in time: A ends {a.end}, B starts {b.start}")
    centre = (a.end + b.start + 1) // 2
    w0 = centre - window // 2
    x = np.zeros((CHANNELS, window))
    sel_a = (a.frames >= w0) & (a.frames < w0 + window)
    sel_b = (b.frames >= w0) & (b.frames < w0 + window)
    fa, ba = a.frames[sel_a] - w0, a.boxes[sel_a]
    fb, bb = b.frames[sel_b] - w0, b.boxes[sel_b]
    boxes = np.vstack([ba, bb])
    if len(boxes) == 0:
        return x
    S = max(float(boxes[:, 3].mean()), 1.0)
    last = a.boxes[-1]
    ref = last[:2] + last[2:] / 2
    for f, bx, ch in ((fa, ba, 4), (fb, bb, 5)):
        if len(f) == 0:
            continue
        c = bx[:, :2] + bx[:, 2:] / 2
        x[0, f] = np.clip((c[:, 0] - ref[0]) / S / 4.0, -8, 8)
        x[1, f] = np.clip((c[:, 1] - ref[1]) / S / 4.0, -8, 8)
        x[2, f] = np.log(np.maximum(bx[:, 2], 0.5) / S)
        x[3, f] = np.log(np.maximum(bx[:, 3], 0.5) / S)
        x[ch, f] = 1.0
    return x


def tracklet_views(tl: Tracklets) -> list[TrackletView]:
    """One :class:`TrackletView` per tracklet (index = tracklet label)."""
    return [TrackletView(tl.dets.frame[m], tl.stab_ltwh[m]) for m in tl.members()]


def pair_feature_stack(views: list[TrackletView], pairs: IntArray, window: int = WINDOW) -> Array:
    """Features (P, 6, window) of pairs (P, 2) ``[i, j]``, i before j: :func:`pair_features`
    for all pairs at once (vectorised; equal to stacking :func:`pair_features`)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    P = len(pairs)
    out = np.zeros((P, CHANNELS, window))
    if P == 0:
        return out
    lens = np.array([len(v.frames) for v in views], dtype=np.int64)
    off = np.r_[0, np.cumsum(lens)[:-1]]
    F = np.concatenate([v.frames for v in views]).astype(np.int64)
    B = np.concatenate([v.boxes for v in views]).reshape(-1, 4)
    big = np.int64(1) << 32
    key = np.repeat(np.arange(len(views), dtype=np.int64), lens) * big + F
    i, j = pairs[:, 0], pairs[:, 1]
    end_i = F[off[i] + lens[i] - 1]
    start_j = F[off[j]]
    if np.any(end_i >= start_j):
        raise ValueError("a pair overlaps in time")
    w0 = (end_i + start_j + 1) // 2 - window // 2

    def expand(t: IntArray) -> tuple[IntArray, IntArray]:
        lo = np.searchsorted(key, t * big + w0, side="left")
        hi = np.searchsorted(key, t * big + w0 + window, side="left")
        counts = hi - lo
        rep = np.repeat(np.arange(P), counts)
        idx = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        return rep, idx + np.repeat(lo, counts)

    ra, ia = expand(i)
    rb, ib = expand(j)
    rep = np.r_[ra, rb]
    idx = np.r_[ia, ib]
    n_all = np.bincount(rep, minlength=P)
    S = np.maximum(np.bincount(rep, weights=B[idx, 3], minlength=P) / np.maximum(n_all, 1), 1.0)
    last = B[off[i] + lens[i] - 1]
    ref = last[:, :2] + last[:, 2:] / 2
    for r, ix, ch in ((ra, ia, 4), (rb, ib, 5)):
        bx = B[ix]
        t = F[ix] - w0[r]
        c = bx[:, :2] + bx[:, 2:] / 2
        s_r = S[r]
        out[r, 0, t] = np.clip((c[:, 0] - ref[r, 0]) / s_r / 4.0, -8, 8)
        out[r, 1, t] = np.clip((c[:, 1] - ref[r, 1]) / s_r / 4.0, -8, 8)
        out[r, 2, t] = np.log(np.maximum(bx[:, 2], 0.5) / s_r)
        out[r, 3, t] = np.log(np.maximum(bx[:, 3], 0.5) / s_r)
        out[r, ch, t] = 1.0
    return out
