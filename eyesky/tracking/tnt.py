"""The TrackletNet Tracker (TNT, Wang et al. 2018): the front door, offline and online.

    from eyesky.tracking.tnt import TntConfig, TntTracker, tnt_track

    tracks = tnt_track(detections)                  # offline: the whole flight at once
    tracker = TntTracker(TntConfig(lag=32))         # online: frame by frame
    for k in range(1, n + 1):
        final = tracker.update(dets_by_frame.get(k, Boxes.empty()), image=None)
        # ``final``: the tracks' boxes of frame k - lag, never revised afterwards
    final = tracker.flush()                         # the last ``lag`` frames

Stages: conservative tracklets (:mod:`eyesky.tracking.tracklets`, camera-motion-compensated
IoU + colour histograms) -> TrackletNet likelihoods of candidate pairs
(:mod:`eyesky.tracking.trackletnet`) -> clustering (:mod:`eyesky.tracking.clustering`) ->
tracks: gaps up to ``max_gap`` frames filled by linear interpolation in stabilised
coordinates (marked ``Boxes.interpolated``: the estimator does not take them as measurements),
short or low-scoring clusters dropped as clutter, and the box size of
low-confidence detections (score < ``low_score``) replaced by the unweighted moving average of
the track's past ``smooth_k`` boxes (paper Eq. 12).

Extra cues added to the edge cost ``c_AB`` (the network sees geometry only, see
:mod:`eyesky.tracking.trackletnet`):

- appearance, when images are given: ``+ appearance_weight * (d_B(h_A, h_B) - appearance_ref)``
  with ``d_B`` the Bhattacharyya distance of the tracklets' mean colour histograms;
- world positions, when the ``world`` column of the boxes is finite at A's end and B's start
  (from the estimator): a pair whose implied ground speed exceeds ``world_max_speed`` [m/s] at
  ``fps`` is forbidden (cost +``world_penalty``).

Online mode re-solves a sliding window of the last ``window`` frames every ``step`` frames and
emits frame ``k - lag`` at the update for frame ``k`` (so the delay is exactly ``lag`` frames;
``lag + step <= window``).  Identities carry over between windows through the detections
already emitted: a window's cluster takes the id that most of its already-emitted detections
have.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eyesky.records import Array, Boxes, IntArray
from eyesky.tracking.clustering import (
    candidate_pairs,
    cluster_tracklets,
    edge_costs,
)
from eyesky.tracking.config import TntConfig
from eyesky.tracking.tracklets import (
    HIST_BINS,
    WINDOW,
    FrameReader,
    TrackletBuilder,
    Tracklets,
    TrackletView,
    bhattacharyya,
    build_tracklets,
    pair_feature_stack,
    tracklet_views,
    transform_boxes_each,
)

log = logging.getLogger(__name__)


_MODELS: dict[str, object] = {}


def _model(cfg: TntConfig) -> object:
    from eyesky.tracking.trackletnet import WEIGHTS, load_trackletnet

    key = str(Path(cfg.weights) if cfg.weights else WEIGHTS)
    if key not in _MODELS:
        import torch

        torch.set_num_threads(1)  # small batches: threads cost more than they give
        _MODELS[key] = load_trackletnet(key)
    return _MODELS[key]


#: Pairs whose features are held at once (3 kB each): 10^6 detection rows make ~10^7 pairs,
#: whose features in one array would take tens of GB.
FEATURE_CHUNK = 32_768


def _pair_probabilities(cfg: TntConfig, views: list[TrackletView], pairs: IntArray) -> Array:
    """TrackletNet's P(same object) (P,) of ``pairs``, in chunks of bounded memory."""
    from eyesky.tracking.trackletnet import pair_probabilities

    model = _model(cfg)
    out = [np.zeros(0)]
    for k in range(0, len(pairs), FEATURE_CHUNK):
        feats = pair_feature_stack(views, pairs[k : k + FEATURE_CHUNK])
        out.append(pair_probabilities(model, feats))  # type: ignore[arg-type]
    return np.concatenate(out)


@dataclass(frozen=True)
class _Solution:
    """A window's clustering: ``tl`` the tracklets, ``cluster`` (N,) of each of ``tl.dets``
    (-1: dropped as clutter)."""

    tl: Tracklets
    cluster: IntArray


def _solve(tl: Tracklets, cfg: TntConfig) -> _Solution:
    """Cluster the tracklets ``tl``; drop clutter clusters (see TntConfig)."""
    return _drop_clutter(_Solution(tl, _cluster(tl, cfg)), cfg)


def _cluster(
    tl: Tracklets,
    cfg: TntConfig,
    cache: dict[tuple[int, ...], float] | None = None,
    global_label: IntArray | None = None,
) -> IntArray:
    """Cluster index (N,) of each of ``tl.dets``.

    ``cache`` (online): TrackletNet probabilities by (A, B, A's first and B's last frame in
    the pair's 64-frame window) with A, B the builder's ``global_label`` of each tracklet;
    a pair's features depend on nothing else, so a sliding window evaluates only new pairs.
    """
    views = tracklet_views(tl)
    n_t = len(views)
    if n_t == 0:
        return np.zeros(0, np.int64)
    members = tl.members()
    pairs = candidate_pairs(views, cfg.cluster)
    if cache is None or global_label is None:
        prob = _pair_probabilities(cfg, views, pairs)
    else:
        g = np.zeros(n_t, np.int64)
        g[tl.label] = global_label
        # the features see A and B only inside the 64 frames centred on their gap
        half = WINDOW // 2
        v_start = np.array([v.start for v in views])
        v_end = np.array([v.end for v in views])
        i, j = pairs[:, 0], pairs[:, 1]
        w0 = (v_end[i] + v_start[j] + 1) // 2 - half
        a0 = np.maximum(v_start[i], w0)
        b1 = np.minimum(v_end[j], w0 + WINDOW - 1)
        keys = list(zip(g[i].tolist(), g[j].tolist(), a0.tolist(), b1.tolist(), strict=True))
        todo = [q for q, key in enumerate(keys) if key not in cache]
        if todo:
            new = _pair_probabilities(cfg, views, pairs[todo])
            for q, p_q in zip(todo, new, strict=True):
                cache[keys[q]] = float(p_q)
        prob = np.array([cache[key] for key in keys], dtype=float)
    cost = edge_costs(prob, cfg.cluster.p0)
    if len(pairs) and tl.appearance is not None:
        mean_h = np.array([tl.appearance[m].mean(axis=0) for m in members])
        has = mean_h.sum(axis=1) > 0
        d = bhattacharyya(mean_h[pairs[:, 0]], mean_h[pairs[:, 1]])
        ok = has[pairs[:, 0]] & has[pairs[:, 1]]
        cost = cost + np.where(ok, cfg.appearance_weight * (d - cfg.appearance_ref), 0.0)
    world = tl.dets.world
    if len(pairs) and np.isfinite(world).any():
        w_end = np.array([world[m[-1]] for m in members])
        w_start = np.array([world[m[0]] for m in members])
        dist = np.linalg.norm(w_start[pairs[:, 1]] - w_end[pairs[:, 0]], axis=1)
        gap_s = (
            np.array([v.start for v in views])[pairs[:, 1]]
            - np.array([v.end for v in views])[pairs[:, 0]]
        ) / cfg.fps
        too_fast = np.isfinite(dist) & (dist > cfg.world_max_speed * gap_s + 1.0)
        cost = cost + np.where(too_fast, cfg.world_penalty, 0.0)
    starts = np.array([v.start for v in views])
    ends = np.array([v.end for v in views])
    lab_t = cluster_tracklets(starts, ends, pairs, cost, cfg.cluster)
    return lab_t[tl.label]


def track_confidence(n: Array, score_sum: Array, prior: float) -> Array:
    """A track's confidence from its ``n`` detections' summed scores: their mean, shrunk
    toward 1 by ``prior`` pseudo-detections, ``(sum + prior) / (n + prior)``.

    A short track keeps the benefit of the doubt; a long one is judged by its own mean score,
    which separates a persistent false positive from an object even where one box's score
    cannot (ByteTrack thresholds each detection; this thresholds the whole track).
    """
    return (np.asarray(score_sum, float) + prior) / (np.asarray(n, float) + prior)


def _drop_clutter(
    sol: _Solution, cfg: TntConfig, keep_clusters: set[int] | None = None
) -> _Solution:
    """Clusters with few detections or a low mean score become -1."""
    cluster, tl = sol.cluster, sol.tl
    if len(cluster) == 0:
        return sol
    # clutter: clusters with few detections or low mean score (false positives persist a few
    # frames at low scores); ``keep_clusters`` (online: carrying an emitted id) stay, unless
    # their confidence is too low (a persistent false positive stops once found out).
    valid = cluster >= 0
    n_c = np.bincount(cluster[valid], minlength=int(cluster.max()) + 1)
    sum_c = np.bincount(cluster[valid], weights=tl.dets.score[valid], minlength=len(n_c))
    score_c = sum_c / np.maximum(n_c, 1)
    bad = (n_c < cfg.min_length) | (score_c < cfg.min_mean_score)
    if keep_clusters:
        bad[list(keep_clusters)] = False
    bad |= track_confidence(n_c, sum_c, cfg.confidence_prior) < cfg.min_confidence
    cluster = np.where(valid & bad[np.maximum(cluster, 0)], -1, cluster)
    return _Solution(tl, cluster)


def _track_boxes(
    sol: _Solution, cluster_ids: dict[int, int], cfg: TntConfig, frames: tuple[int, int]
) -> Boxes:
    """Boxes of the clusters in ``cluster_ids`` (cluster -> track id) in frames [lo, hi]:
    detections, interpolated gaps (stabilised coordinates, mapped back into each frame) and
    Eq. 12 size smoothing of low-confidence detections."""
    tl = sol.tl
    lo, hi = frames
    first = int(tl.frames[0]) if len(tl.frames) else 1
    inv_A = np.linalg.inv(
        np.concatenate([tl.ref_A_frame, np.tile([[[0.0, 0.0, 1.0]]], (len(tl.frames), 1, 1))], 1)
    )[:, :2]
    out_f, out_b, out_id, out_s, out_c, out_w, out_i = [], [], [], [], [], [], []
    # each cluster's rows in frame order, from one sort (not a scan of all rows per cluster)
    order = np.lexsort((tl.dets.frame, sol.cluster))
    cl_sorted = sol.cluster[order]
    cuts = np.searchsorted(cl_sorted, np.arange(int(cl_sorted.max(initial=-1)) + 2))
    for c, tid in cluster_ids.items():
        if c < 0 or c + 1 >= len(cuts):
            continue
        rows = order[cuts[c] : cuts[c + 1]]
        if len(rows) == 0:
            continue
        fr = tl.dets.frame[rows]
        if fr[-1] < lo or fr[0] > hi:
            continue  # no detection, so no interpolated box either, in [lo, hi]
        cat = Counter(int(x) for x in tl.dets.category[rows]).most_common(1)[0][0]
        boxes = tl.dets.ltwh[rows].copy()
        score = tl.dets.score[rows]
        # Eq. 12: a low-confidence box takes the mean size of the track's past k boxes
        for q in np.flatnonzero(score < cfg.low_score):
            if q > 0:
                past = boxes[max(0, q - cfg.smooth_k) : q, 2:]
                c_q = boxes[q, :2] + boxes[q, 2:] / 2
                wh = past.mean(axis=0)
                boxes[q] = np.r_[c_q - wh / 2, wh]
        f_all, b_all, s_all, w_all = [fr], [boxes], [score], [tl.dets.world[rows]]
        i_all = [np.zeros(len(fr), bool)]
        if cfg.interpolate and len(rows) > 1:
            stab = tl.stab_ltwh[rows]
            for q in np.flatnonzero((np.diff(fr) > 1) & (np.diff(fr) <= cfg.cluster.max_gap + 1)):
                gap = np.arange(fr[q] + 1, fr[q + 1])
                a = (gap - fr[q]) / (fr[q + 1] - fr[q])
                sb = (1 - a)[:, None] * stab[q] + a[:, None] * stab[q + 1]
                back = transform_boxes_each(inv_A[gap - first], sb)
                f_all.append(gap)
                b_all.append(back.reshape(-1, 4))
                s_all.append(np.full(len(gap), 0.5 * min(score[q], score[q + 1])))
                w_all.append(np.full((len(gap), 3), np.nan))
                i_all.append(np.ones(len(gap), bool))
        f = np.concatenate(f_all)
        sel = (f >= lo) & (f <= hi)
        if not sel.any():
            continue
        out_f.append(f[sel])
        out_b.append(np.concatenate(b_all)[sel])
        out_s.append(np.concatenate(s_all)[sel])
        out_w.append(np.concatenate(w_all)[sel])
        out_i.append(np.concatenate(i_all)[sel])
        out_id.append(np.full(int(sel.sum()), tid))
        out_c.append(np.full(int(sel.sum()), cat))
    if not out_f:
        return Boxes.empty()
    res = Boxes.from_arrays(
        frame=np.concatenate(out_f),
        ltwh=np.concatenate(out_b),
        id=np.concatenate(out_id),
        score=np.concatenate(out_s),
        category=np.concatenate(out_c),
        world=np.concatenate(out_w),
        interpolated=np.concatenate(out_i),
    )
    return res.select(np.lexsort((res.id, res.frame)))


def tnt_track(
    dets: Boxes, frames: FrameReader | None = None, config: TntConfig | None = None
) -> Boxes:
    """Track a whole detection table offline (frames 1..max; gaps are empty frames).

    ``frames``: images (``frames(k)`` or ``frames.read(k)``, BGR) for appearance cues and
    image-based camera motion.  Returns the tracks' boxes, ids 1..K in order of appearance.
    """
    cfg = config or TntConfig()
    _model(cfg)  # a bad weights file fails here, before any work
    if len(dets) == 0:
        return Boxes.empty()
    tl = build_tracklets(dets, frames, cfg.tracklets)
    sol = _solve(tl, cfg)
    clusters = [c for c in np.unique(sol.cluster) if c >= 0]
    firsts = {c: int(tl.dets.frame[sol.cluster == c].min()) for c in clusters}
    ordered = sorted(clusters, key=lambda c: (firsts[c], c))
    ids = {int(c): i + 1 for i, c in enumerate(ordered)}
    return _track_boxes(sol, ids, cfg, (1, int(dets.frame.max())))


class TntTracker:
    """Online TNT over a sliding window: ``update(boxes of frame k) -> final boxes of frame
    k - lag``.

    Frames are counted from 1 by the calls to :meth:`update` (the boxes' own frame numbers
    are replaced by the count).  The boxes returned for a frame are final: never revised by
    later calls.  :meth:`flush` returns the frames still held back at the end.  Tracklets are
    linked causally as frames arrive; every ``step`` frames the last ``window`` frames'
    tracklets are clustered again.
    """

    def __init__(self, config: TntConfig | None = None) -> None:
        self.config = config or TntConfig()
        _model(self.config)  # a bad weights file fails when the tracker is built, not at frame ~16
        self._builder = TrackletBuilder(self.config.tracklets)
        self._k = 0
        # per frame in the window: boxes, tracklet labels, stabilised boxes, ref_A, hists, uids
        self._dets: list[Boxes] = []
        self._labels: list[IntArray] = []
        self._stab: list[Array] = []
        self._refA: list[Array] = []
        self._hists: list[Array | None] = []
        self._uid: list[IntArray] = []
        self._next_uid = 0
        self._emitted: dict[int, int] = {}  # detection uid -> track id
        self._next_id = 1
        self._emitted_upto = 0
        self._sol: _Solution | None = None
        self._sol_uid: IntArray = np.zeros(0, np.int64)
        self._sol_ids: dict[int, int] = {}
        self._sol_boxes = Boxes.empty()
        self._cache: dict[tuple[int, ...], float] = {}

    @property
    def frame(self) -> int:
        """The frames seen so far."""
        return self._k

    def update(self, frame_boxes: Boxes, image: np.ndarray | None = None) -> Boxes:
        """Add frame k's detections (and optionally its BGR image); return frame k - lag."""
        cfg = self.config
        self._k += 1
        k = self._k
        fb = frame_boxes.select(frame_boxes.score >= cfg.tracklets.min_score)
        boxes = Boxes.from_arrays(
            frame=np.full(len(fb), k),
            ltwh=fb.ltwh,
            score=fb.score,
            category=fb.category,
            visibility=fb.visibility,
            world=fb.world,
        )
        links = self._builder.add(boxes.ltwh, image=image)
        self._dets.append(boxes)
        self._labels.append(links.label)
        self._stab.append(links.stab_ltwh)
        self._refA.append(links.ref_A_frame)
        self._hists.append(links.hists)
        self._uid.append(np.arange(self._next_uid, self._next_uid + len(boxes)))
        self._next_uid += len(boxes)
        if len(self._dets) > cfg.window:
            for buf in (self._dets, self._labels, self._stab, self._refA, self._hists, self._uid):
                buf.pop(0)
        if (k - 1) % cfg.step == 0 or self._sol is None:
            self._resolve()
        return self._emit(k - cfg.lag)

    def flush(self) -> Boxes:
        """The frames not yet returned (end of the flight), from one last solve."""
        if self._k == 0:
            return Boxes.empty()
        self._resolve()
        out = [self._emit(e) for e in range(self._emitted_upto + 1, self._k + 1)]
        return Boxes.concat(out)

    def _window_tracklets(self) -> tuple[Tracklets, IntArray]:
        first = self._k - len(self._dets) + 1
        dets = Boxes.concat(self._dets)
        _, label = np.unique(np.concatenate(self._labels), return_inverse=True)
        hists = None
        if any(h is not None for h in self._hists):
            hists = np.concatenate(
                [
                    h if h is not None else np.zeros((len(d), HIST_BINS[0] * HIST_BINS[1]))
                    for h, d in zip(self._hists, self._dets, strict=True)
                ]
            )
        tl = Tracklets(
            dets,
            label.astype(np.int64),
            np.arange(first, self._k + 1, dtype=np.int64),
            np.array(self._refA).reshape(-1, 2, 3),
            np.concatenate(self._stab).reshape(-1, 4),
            hists,
        )
        return tl, np.concatenate(self._uid)

    def _resolve(self) -> None:
        cfg = self.config
        tl, tl_uid = self._window_tracklets()
        if len(tl.dets) == 0:
            self._sol, self._sol_uid, self._sol_ids = None, tl_uid, {}
            return
        glabel = np.concatenate(self._labels)
        live = set(glabel.tolist())
        self._cache = {key: p for key, p in self._cache.items() if key[0] in live}
        raw = _cluster(tl, cfg, self._cache, glabel)
        emitted = np.array([self._emitted.get(int(u), -1) for u in tl_uid], dtype=np.int64)
        votes: dict[int, Counter[int]] = {}
        for c, e in zip(raw, emitted, strict=True):
            if e >= 0:
                votes.setdefault(int(c), Counter())[int(e)] += 1
        self._emitted = {int(u): int(x) for u, x in zip(tl_uid, emitted, strict=True) if x >= 0}
        # clusters carrying emitted ids continue their tracks whatever their size here
        sol = _drop_clutter(_Solution(tl, raw), cfg, keep_clusters=set(votes))
        raw = sol.cluster
        clusters = {int(c): int(c) for c in np.unique(raw) if c >= 0}
        self._sol_boxes = _track_boxes(sol, clusters, cfg, (self._emitted_upto + 1, self._k))
        ids: dict[int, int] = {}
        taken: set[int] = set()
        ranked = sorted(
            ((n, c, tid) for c, cnt in votes.items() for tid, n in cnt.items()), reverse=True
        )
        for _, c, tid in ranked:
            if c not in ids and tid not in taken:
                ids[c] = tid
                taken.add(tid)
        for c in sorted(int(x) for x in np.unique(raw) if x >= 0):
            if c not in ids:
                ids[c] = -1  # a new id when first emitted
        self._sol, self._sol_uid, self._sol_ids = sol, tl_uid, ids

    def _emit(self, e: int) -> Boxes:
        if e < 1 or e <= self._emitted_upto:
            return Boxes.empty()
        self._emitted_upto = e
        if self._sol is None:
            return Boxes.empty()
        sol, boxes = self._sol, self._sol_boxes
        out = boxes.select(boxes.frame == e)  # id column: the window's cluster
        for c in out.id:
            if self._sol_ids.get(int(c), -1) < 0:
                self._sol_ids[int(c)] = self._next_id
                self._next_id += 1
        rows = np.flatnonzero(sol.tl.dets.frame == e)
        for r in rows:
            c = int(sol.cluster[r])
            if c >= 0:
                self._emitted[int(self._sol_uid[r])] = self._sol_ids[c]
        return out.with_ids([self._sol_ids[int(c)] for c in out.id])
