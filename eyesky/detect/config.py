"""The detector's settings (``detector:`` in ``configs/default.yaml``): how raw RetinaNet outputs
become detections.  Dependency-free (no numpy, torch), like the other components' configs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from eyesky._validate import at_least, fraction, positive

__all__ = ["DetectorConfig"]


@dataclass(frozen=True)
class DetectorConfig:
    """Post-processing of :mod:`eyesky.detect` (the weights come from ``flight.yaml``'s
    ``detector:`` or ``--detector``, never from here).

    ``score_threshold``: detections scoring below it after Soft-NMS are dropped.
    ``candidate_threshold``/``candidates_per_level``: anchors kept per FPN level before
    Soft-NMS (the top ones above the threshold).  ``nms``: ``gaussian`` or ``linear``
    Soft-NMS (Bodla et al. 2017) or ``hard`` NMS, per class; ``nms_iou``: the overlap at
    which linear Soft-NMS and hard NMS start to act; ``nms_sigma``: the Gaussian's width.
    ``max_detections``: per image, the highest scores kept.  ``track_min_confidence``: the
    tracks' confidence threshold (``tnt.min_confidence``) in a run on this detector's boxes:
    that key is on the scale of the simulator's and MDMT's scores (true boxes ~0.5-1), this
    detector's true boxes score a median 0.44, and at 0.56 a walkthrough run's HOTA fell from
    0.63 to 0.48 (campus seed 2; 0.0 and 0.4 both gave 0.63).
    """

    score_threshold: float = 0.3
    candidate_threshold: float = 0.05
    candidates_per_level: int = 1000
    nms: Literal["gaussian", "linear", "hard"] = "gaussian"
    nms_iou: float = 0.5
    nms_sigma: float = 0.5
    max_detections: int = 300
    track_min_confidence: float = 0.0

    def __post_init__(self) -> None:
        fraction(self, "score_threshold", "candidate_threshold", "nms_iou", "track_min_confidence")
        positive(self, "nms_sigma")
        at_least(self, "candidates_per_level", 1)
        at_least(self, "max_detections", 1)


@dataclass(frozen=True)
class TrainConfig:
    """``size``: a :data:`SPECS` name.  ``steps`` of ``batch`` crops of ``crop`` px; ``lr``
    peak learning rate after ``warmup`` steps, cosine to ``lr * final_lr`` at the end.
    ``flight_every``: every how many frames of a flight are used (neighbours are alike).
    ``object_centred``: share of crops centred on an object; its class is drawn with
    probability proportional to (objects of the class)^``class_power`` (0.5: a class with a
    quarter of the pedestrians' objects is centred on half as often, not a quarter)."""

    size: Literal["small", "paper"] = "small"
    steps: int = 3000
    batch: int = 8
    crop: int = 320
    lr: float = 2e-3
    final_lr: float = 0.02
    warmup: int = 100
    weight_decay: float = 1e-4
    box_loss: Literal["giou", "smooth_l1"] = "giou"
    seed: int = 0
    checkpoint_every: int = 100
    flight_every: int = 1
    threads: int = 1
    object_centred: float = 0.7
    class_power: float = 0.5

    def lr_at(self, step: int) -> float:
        if step < self.warmup:
            return self.lr * (step + 1) / self.warmup
        t = (step - self.warmup) / max(self.steps - self.warmup, 1)
        return self.lr * (self.final_lr + (1 - self.final_lr) * 0.5 * (1 + math.cos(math.pi * t)))
