"""Training the RetinaNet: seeded, reproducible, resumable.

Each step draws ``batch`` random crops (:func:`eyesky.detect.data.random_crop`) from the
training images with a numpy Generator seeded by ``(seed, step)`` alone, so a run resumed from a
checkpoint at step k draws exactly the crops the uninterrupted run drew after step k, and ends
with the same weights.  Network initialisation is ``torch.manual_seed(seed)``; AdamW with a
linear warm-up and a cosine decay computed from the step (no scheduler state to save); one
intra-op thread by default (the same float sums in the same order every run).

A checkpoint (written every ``checkpoint_every`` steps, and at the end) is the weights file
plus ``optimizer`` and ``step``; the final weights file is the same without them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eyesky.detect.boxes import level_anchors
from eyesky.detect.config import TrainConfig
from eyesky.detect.data import Sample, load_samples, random_crop
from eyesky.detect.detector import WEIGHTS_FORMAT, DetectorError, build_model, load_weights
from eyesky.detect.losses import LossConfig, assign, detection_loss
from eyesky.detect.model import CLASSES, SPECS, ModelSpec, RetinaNet
from eyesky.errors import EyeskyError

log = logging.getLogger(__name__)

__all__ = ["TrainConfig", "TrainResult", "checkpoint_path", "fit", "train_detector"]

#: progress(step_done, steps_total, {"loss": ..., ...})
Progress = Callable[[int, int, dict[str, Any]], None]


@dataclass(frozen=True)
class TrainResult:
    model: RetinaNet
    steps: int
    images: int
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    resumed_from: int = 0


def checkpoint_path(out: Path) -> Path:
    """Where training on ``out`` keeps its checkpoint: ``W.ckpt`` beside ``W.pt``."""
    return out.with_suffix(".ckpt")


def _weights_dict(model: RetinaNet, meta: dict[str, Any]) -> dict[str, Any]:
    return {
        "format": WEIGHTS_FORMAT,
        "spec": model.spec.to_dict(),
        "classes": [int(c) for c in CLASSES],
        "state_dict": model.state_dict(),
        "meta": meta,
    }


@dataclass(frozen=True)
class _ObjectIndex:
    """Every object of the training set: ``sample`` and ``box`` indices, per class; and
    ``p_class``, the chance a crop centred on an object centres on each class."""

    by_class: list[tuple[np.ndarray, np.ndarray]]
    p_class: np.ndarray

    @classmethod
    def of(cls, samples: Sequence[Sample], power: float) -> _ObjectIndex:
        si = np.concatenate([np.full(len(s.labels), i) for i, s in enumerate(samples)] or [[]])
        bi = np.concatenate([np.arange(len(s.labels)) for s in samples] or [[]])
        lab = np.concatenate([s.labels for s in samples] or [[]])
        classes = np.unique(lab).astype(int)
        by = [(si[lab == c].astype(int), bi[lab == c].astype(int)) for c in classes]
        n = np.array([len(b[0]) for b in by], float)
        p = n**power / np.sum(n**power) if len(n) else n
        return cls(by, p)


def _batch(
    samples: Sequence[Sample], cfg: TrainConfig, step: int, index: _ObjectIndex
) -> list[Any]:
    """The crops of ``step``: each centred on an object with probability
    ``cfg.object_centred`` (the class drawn from ``index.p_class``: rare classes, buses,
    are centred on more often than their share), else anywhere in a random image."""
    rng = np.random.default_rng([cfg.seed, step])
    out = []
    for _ in range(cfg.batch):
        if len(index.p_class) and rng.random() < cfg.object_centred:
            s_idx, b_idx = index.by_class[int(rng.choice(len(index.p_class), p=index.p_class))]
            j = int(rng.integers(len(s_idx)))
            out.append(random_crop(samples[s_idx[j]], rng, cfg.crop, centre=int(b_idx[j])))
        else:
            out.append(random_crop(samples[int(rng.integers(len(samples)))], rng, cfg.crop))
    return out


def fit(
    samples: Sequence[Sample],
    config: TrainConfig | None = None,
    spec: ModelSpec | None = None,
    checkpoint: Path | None = None,
    resume: bool = False,
    progress: Progress | None = None,
    meta: dict[str, Any] | None = None,
) -> TrainResult:
    """Train a fresh RetinaNet (``spec``, default ``SPECS[config.size]``) on ``samples``;
    with ``resume``, continue from ``checkpoint``."""
    cfg = config or TrainConfig()
    if not samples:
        raise EyeskyError(None, "no training images")
    tic = time.perf_counter()
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        torch.manual_seed(cfg.seed)
        spec = spec or SPECS[cfg.size]
        model = RetinaNet(spec)
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        start = 0
        if resume:
            if checkpoint is None or not checkpoint.is_file():
                raise DetectorError(checkpoint, "no checkpoint to resume from")
            obj = load_weights(checkpoint)
            if "optimizer" not in obj or "step" not in obj:
                raise DetectorError(checkpoint, "a weights file, not a training checkpoint")
            model = build_model(obj, checkpoint)
            if model.spec != spec:
                raise DetectorError(checkpoint, f"checkpoint of the {model.spec.name} model")
            opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
            opt.load_state_dict(obj["optimizer"])
            start = int(obj["step"])
            log.info("resumed from %s at step %d", checkpoint, start)
        loss_cfg = LossConfig(box_loss=cfg.box_loss)
        index = _ObjectIndex.of(samples, cfg.class_power)
        anchors_of: dict[tuple[tuple[int, int], ...], torch.Tensor] = {}
        losses: list[float] = []
        model.train()
        meta = {**(meta or {}), "train": asdict(cfg)}
        for step in range(start, cfg.steps):
            crops = _batch(samples, cfg, step, index)
            # contiguous: the CPU build's convolution backward corrupts memory on the
            # channels-last strides a permuted (B, H, W, 3) array has (torch 2.13)
            x = torch.from_numpy(np.stack([c.image for c in crops]))
            x = x.permute(0, 3, 1, 2).float().contiguous()
            logits, deltas, shapes = model(x)
            key = tuple(shapes)
            if key not in anchors_of:
                anchors_of[key] = torch.cat(level_anchors(spec.anchors, shapes))
            anchors = anchors_of[key]
            targets = [
                assign(
                    anchors,
                    torch.as_tensor(c.boxes, dtype=torch.float32),
                    torch.as_tensor(c.labels, dtype=torch.int64),
                    torch.as_tensor(c.ignore, dtype=torch.float32),
                    loss_cfg,
                )
                for c in crops
            ]
            loss, parts = detection_loss(logits, deltas, anchors, targets, loss_cfg)
            for g in opt.param_groups:
                g["lr"] = cfg.lr_at(step)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            losses.append(float(loss.detach()))
            if progress is not None:
                progress(step + 1, cfg.steps, {"loss": losses[-1], **parts})
            done = step + 1
            if checkpoint is not None and (done % cfg.checkpoint_every == 0 or done == cfg.steps):
                state = _weights_dict(model, {**meta, "step": done})
                state["optimizer"] = opt.state_dict()
                state["step"] = done
                _save(state, checkpoint)
        model.eval()
        return TrainResult(model, cfg.steps, len(samples), losses, time.perf_counter() - tic, start)
    finally:
        torch.set_num_threads(threads)


def _save(obj: dict[str, Any], path: Path) -> None:
    """Atomically: a killed run leaves the previous file, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    tmp.replace(path)


def train_detector(
    data: Sequence[str | Path],
    out: str | Path,
    config: TrainConfig | None = None,
    resume: bool = False,
    progress: Progress | None = None,
) -> TrainResult:
    """Train on the folders ``data`` (VisDrone-DET folders, flights with ground truth, or
    folders of them) and write the weights to ``out`` (its checkpoint beside it)."""
    cfg = config or TrainConfig()
    out = Path(out)
    samples = load_samples(data, cfg.flight_every)
    n_obj = sum(len(s.boxes) for s in samples)
    if n_obj == 0:
        raise EyeskyError(data[0] if data else None, "the training images hold no objects")
    log.info("%d training images, %d objects", len(samples), n_obj)
    meta = {"data": [str(Path(d)) for d in data], "images": len(samples), "objects": n_obj}
    res = fit(
        samples, cfg, checkpoint=checkpoint_path(out), resume=resume, progress=progress, meta=meta
    )
    _save(_weights_dict(res.model, {**meta, "train": asdict(cfg)}), out)
    return res
