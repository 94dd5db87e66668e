"""Training TrackletNet on real drone trajectories (MDMT ground truth), seeded and reproducible.

For each training sequence, detections are made from the ground truth with a detector's faults
(:mod:`eyesky.tracking.faults`, miss rate drawn in [0.1, 0.3], ``realisations`` seeded draws),
cut into tracklets exactly as the tracker does (:func:`build_tracklets`), and each tracklet
is labelled with the ground-truth id most of its detections match (IoU >= 0.5, Hungarian per
frame).  Training pairs are the tracker's own candidate edges (:func:`candidate_pairs`):
positive when both tracklets carry the same id, negative when they differ or either is a
false-positive tracklet; impure tracklets (< 80 % one id) are left out.  Negatives are
subsampled to at most ``neg_per_pos`` per positive.  Binary cross-entropy, Adam, full
determinism from ``seed`` (``torch.manual_seed``, one numpy Generator, one thread).

The held-out sequences (:data:`HELD_OUT`, both drones' views of scenes 34, 57 and 62) are never
used for training: the benchmark reports on them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import nn

from eyesky.errors import EyeskyError
from eyesky.io.detections import read_ground_truth
from eyesky.records import Array, Boxes, IntArray
from eyesky.tracking.clustering import candidate_pairs
from eyesky.tracking.config import ClusterConfig, TrackletConfig
from eyesky.tracking.faults import DetectorFaults, detections_from_ground_truth
from eyesky.tracking.iou import iou_matrix
from eyesky.tracking.trackletnet import WEIGHTS, TrackletNet
from eyesky.tracking.tracklets import (
    build_tracklets,
    pair_feature_stack,
    tracklet_views,
)

log = logging.getLogger(__name__)

MDMT_DIR = (
    Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mdmt_multidrone_mot_gt"
).resolve() / "gt_mot"

#: Fewer training pairs than this is no training set (MDMT gives ~10^5).
MIN_PAIRS = 10

#: Held out from training (both drones of three scenes): the benchmark's test set.
HELD_OUT: tuple[str, ...] = ("34-1", "34-2", "57-1", "57-2", "62-1", "62-2")


def mdmt_sequences(root: Path = MDMT_DIR) -> list[str]:
    return sorted(p.stem for p in Path(root).glob("*.txt"))


def training_sequences(root: Path = MDMT_DIR) -> list[str]:
    """All MDMT sequences but :data:`HELD_OUT`."""
    return [s for s in mdmt_sequences(root) if s not in HELD_OUT]


def label_detections(dets: Boxes, gt: Boxes, min_iou: float = 0.5) -> IntArray:
    """Ground-truth id of each detection (-1 unmatched): Hungarian on IoU per frame."""
    out = np.full(len(dets), -1, np.int64)
    gt_by = gt.by_frame()
    for k, d in dets.by_frame().items():
        g = gt_by.get(k)
        if g is None:
            continue
        rows = np.flatnonzero(dets.frame == k)
        iou = iou_matrix(d.ltwh, g.ltwh)
        r, c = linear_sum_assignment(-iou)
        ok = iou[r, c] >= min_iou
        out[rows[r[ok]]] = g.id[c[ok]]
    return out


def tracklet_identities(labels: IntArray, members: list[IntArray], purity: float = 0.8) -> IntArray:
    """Per tracklet: its majority id, -1 (false positive), or -2 (impure: left out)."""
    out = np.full(len(members), -2, np.int64)
    for t, m in enumerate(members):
        ids, counts = np.unique(labels[m], return_counts=True)
        k = int(np.argmax(counts))
        if counts[k] >= purity * len(m):
            out[t] = ids[k]
    return out


@dataclass(frozen=True)
class PairSet:
    """Training pairs: ``x`` (P, 6, 64) features, ``y`` (P,) 1 same object / 0 not."""

    x: Array
    y: Array


def sequence_pairs(
    gt: Boxes,
    rng: np.random.Generator,
    neg_per_pos: float = 3.0,
    cluster: ClusterConfig | None = None,
    tracklet: TrackletConfig | None = None,
) -> PairSet:
    """Pairs from one ground-truth sequence with one seeded draw of detector faults."""
    faults = DetectorFaults(miss_rate=float(rng.uniform(0.1, 0.3)))
    dets = detections_from_ground_truth(gt, rng, faults)
    tl = build_tracklets(dets, config=tracklet)
    members = tl.members()
    ident = tracklet_identities(label_detections(tl.dets, gt), members)
    views = tracklet_views(tl)
    pairs = candidate_pairs(views, cluster)
    a, b = ident[pairs[:, 0]], ident[pairs[:, 1]]
    keep = (a != -2) & (b != -2)
    pairs, a, b = pairs[keep], a[keep], b[keep]
    y = ((a == b) & (a >= 0)).astype(float)
    pos, neg = np.flatnonzero(y == 1), np.flatnonzero(y == 0)
    n_neg = min(len(neg), int(neg_per_pos * max(len(pos), 1)))
    neg = rng.choice(neg, n_neg, replace=False) if n_neg < len(neg) else neg
    sel = np.sort(np.r_[pos, neg])
    return PairSet(pair_feature_stack(views, pairs[sel]), y[sel])


def build_pairs(gts: Sequence[Boxes], rng: np.random.Generator, realisations: int = 1) -> PairSet:
    xs, ys = [], []
    for _ in range(realisations):
        for gt in gts:
            p = sequence_pairs(gt, rng)
            xs.append(p.x)
            ys.append(p.y)
    if not xs:
        return PairSet(np.zeros((0, 6, 64)), np.zeros(0))
    return PairSet(np.concatenate(xs), np.concatenate(ys))


@dataclass(frozen=True)
class TrainResult:
    """What training did: ``pairs`` (train, of which positive), per-epoch ``losses``,
    ``val_accuracy`` on the held-out validation split of the pairs, ``seconds``."""

    model: TrackletNet
    pairs: int
    positives: int
    losses: list[float] = field(default_factory=list)
    val_accuracy: float = float("nan")
    seconds: float = 0.0


def fit(
    data: PairSet,
    seed: int = 0,
    epochs: int = 8,
    batch: int = 256,
    lr: float = 2e-3,
    max_steps: int | None = None,
) -> TrainResult:
    """Train a fresh TrackletNet on ``data`` (10 % kept for validation), deterministically."""
    tic = time.perf_counter()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    n = len(data.y)
    perm = rng.permutation(n)
    n_val = n // 10
    val, tr = perm[:n_val], perm[n_val:]
    x = torch.as_tensor(data.x, dtype=torch.float32)
    y = torch.as_tensor(data.y, dtype=torch.float32)
    model = TrackletNet()
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(epochs, 1))
    pos_frac = float(data.y[tr].mean()) if len(tr) else 0.5
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=torch.tensor((1 - pos_frac) / max(pos_frac, 1e-3)))
    losses: list[float] = []
    steps = 0
    for _ in range(epochs):
        model.train()
        order = tr[rng.permutation(len(tr))]
        total, count = 0.0, 0
        for i in range(0, len(order), batch):
            idx = torch.as_tensor(order[i : i + batch])
            xb = x[idx]
            # mirror left-right / up-down at random: drone footage has no preferred direction
            flip = torch.as_tensor(rng.integers(0, 2, (len(idx), 2)) * 2 - 1, dtype=torch.float32)
            xb = xb.clone()
            xb[:, 0] *= flip[:, 0:1]
            xb[:, 1] *= flip[:, 1:2]
            loss = loss_fn(model(xb), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
            steps += 1
            if max_steps is not None and steps >= max_steps:
                break
        sched.step()
        losses.append(total / max(count, 1))
        log.info("epoch %d: loss %.4f", len(losses), losses[-1])
        if max_steps is not None and steps >= max_steps:
            break
    model.eval()
    acc = float("nan")
    if n_val:
        with torch.no_grad():
            pred = model(x[torch.as_tensor(val)]) > 0
        acc = float((pred.numpy() == (data.y[val] > 0.5)).mean())
    return TrainResult(
        model,
        int(len(tr)),
        int(data.y[tr].sum()),
        losses,
        acc,
        time.perf_counter() - tic,
    )


def train_trackletnet(
    out: str | Path | None = WEIGHTS,
    seed: int = 0,
    epochs: int = 8,
    sequences: Sequence[str] | None = None,
    extra_gt: Sequence[str | Path] = (),
    realisations: int = 1,
    max_steps: int | None = None,
    root: Path = MDMT_DIR,
) -> TrainResult:
    """Build pairs from MDMT (``sequences``, default all but :data:`HELD_OUT`) and the ground
    truth files ``extra_gt`` (e.g. simulated flights' ``gt/gt.txt``), train, and write the
    state_dict to ``out`` (None: do not write).  Same seed, same weights."""
    torch.set_num_threads(1)
    tic = time.perf_counter()
    if sequences is None and not extra_gt and not Path(root).is_dir():
        raise EyeskyError(root, "training data folder not found (give it with --data)")
    names = list(sequences) if sequences is not None else training_sequences(root)
    held = sorted(set(names) & set(HELD_OUT))
    if held:
        log.warning("training on held-out sequences %s: their benchmark figures mean little", held)
    gts = [read_ground_truth(Path(root) / f"{s}.txt") for s in names]
    gts += [read_ground_truth(p) for p in extra_gt]
    rng = np.random.default_rng(seed)
    data = build_pairs(gts, rng, realisations)
    log.info("%d pairs (%d positive) from %d sequences", len(data.y), int(data.y.sum()), len(gts))
    if len(data.y) < MIN_PAIRS or data.y.sum() == 0 or data.y.sum() == len(data.y):
        # 0 pairs "trained" a network of random weights, which then replaced the shipped one
        raise EyeskyError(
            root,
            f"{len(data.y)} training pairs ({int(data.y.sum())} positive) from {len(gts)} "
            f"ground-truth files: nothing to train on (need {MIN_PAIRS}+, both kinds)",
        )
    res = fit(data, seed=seed, epochs=epochs, max_steps=max_steps)
    if out is not None:
        p = Path(out)
        p.parent.mkdir(parents=True, exist_ok=True)
        torch.save(res.model.state_dict(), p)
    return TrainResult(
        res.model,
        res.pairs,
        res.positives,
        res.losses,
        res.val_accuracy,
        time.perf_counter() - tic,
    )
