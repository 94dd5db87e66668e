"""Inputs that are valid but odd: each kind warned about once, with the rows or frames it hits,
and counted for ``summary.json``'s ``warnings`` (FORMATS.md "summary.json").

Invalid values are refused where they are read (the readers of :mod:`eyesky.io`); what is
here is legal and still worth a look: boxes off the image, detections on frames the video does
not have, rows repeated exactly (dropped by the reader), frames outside the log's time span.
A video and a log that do not overlap at all are an error (:func:`check_log_overlap`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from eyesky.errors import TelemetryError
from eyesky.records import Boxes, Telemetry

if TYPE_CHECKING:
    from eyesky.config import PipelineConfig

logger = logging.getLogger(__name__)

__all__ = [
    "InputWarnings",
    "LogOverlap",
    "boxes_off_image",
    "check_log_overlap",
    "detections_beyond_video",
    "frame_ranges",
    "log_span",
    "no_attitude",
    "without_missing_sensors",
]


@dataclass(frozen=True)
class InputWarnings:
    """``summary.json``'s ``warnings``: how many of each odd-but-valid input a run met.

    ``duplicate_detections``: detection rows dropped as exact repeats of an earlier row;
    ``detections_off_image``: boxes whose centre lies outside the image; ``detections_beyond_
    video``: boxes on frames after the video's last; ``frames_outside_log``: frames whose time
    lies before the log's first sample or after its last (no telemetry there: no 3D with the
    flat localiser, only what VO carries on with the joint one).
    ``no_attitude``: the log holds no attitude at all (no 3D anywhere).
    """

    duplicate_detections: int = 0
    detections_off_image: int = 0
    detections_beyond_video: int = 0
    frames_outside_log: int = 0
    no_attitude: bool = False


def frame_ranges(frames: np.ndarray, limit: int = 4) -> str:
    """``"1-45, 280-300"``: sorted frame numbers as runs, the first ``limit`` of them."""
    f = np.unique(np.asarray(frames, dtype=np.int64))
    if len(f) == 0:
        return "none"
    breaks = np.flatnonzero(np.diff(f) != 1)
    starts = np.r_[f[0], f[breaks + 1]]
    ends = np.r_[f[breaks], f[-1]]
    runs = [f"{a}" if a == b else f"{a}-{b}" for a, b in zip(starts, ends, strict=True)]
    more = f" and {len(runs) - limit} more" if len(runs) > limit else ""
    return ", ".join(runs[:limit]) + more


def boxes_off_image(boxes: Boxes, width: int, height: int, where: str | Path) -> int:
    """Count (and warn about) boxes whose centre lies outside the ``width`` x ``height`` image:
    a box cut by the edge is normal, one centred off the image is a wrong image size or
    another image's coordinates."""
    if len(boxes) == 0:
        return 0
    cx = boxes.ltwh[:, 0] + boxes.ltwh[:, 2] / 2.0
    cy = boxes.ltwh[:, 1] + boxes.ltwh[:, 3] / 2.0
    off = (cx < -0.5) | (cx > width - 0.5) | (cy < -0.5) | (cy > height - 0.5)
    n = int(off.sum())
    if n:
        logger.warning(
            "%s: %d of %d boxes lie off the %dx%d image (centre outside it; frames %s)",
            where,
            n,
            len(boxes),
            width,
            height,
            frame_ranges(boxes.frame[off]),
        )
    return n


def detections_beyond_video(boxes: Boxes, n_frames: int, where: str | Path) -> int:
    """Count (and warn about) boxes on frames after the video's last, ``n_frames``."""
    beyond = boxes.frame > n_frames
    n = int(beyond.sum())
    if n:
        logger.warning(
            "%s: %d detections on frames %s, beyond the video's %d frames: not used",
            where,
            n,
            frame_ranges(boxes.frame[beyond]),
            n_frames,
        )
    return n


def log_span(telemetry: Telemetry) -> tuple[float, float] | None:
    """The log's time span [s, its own clock]: the first to the last sample of any kind
    (barometer, attitude, GPS); None without a sample."""
    ts = [s.t for s in (telemetry.baro, telemetry.attitude, telemetry.gps) if s is not None]
    ts = [t for t in ts if len(t)]
    if not ts:
        return None
    return float(min(t[0] for t in ts)), float(max(t[-1] for t in ts))


#: Times beyond this [s] are unix times (2001 onwards); below it, seconds since boot.
UNIX_CLOCK_S = 1e9


def _clock(t: float) -> str:
    return "unix time" if t > UNIX_CLOCK_S else "seconds since boot"


@dataclass(frozen=True)
class LogOverlap:
    """Which frames the log covers: ``outside`` (0-based rows of frames before its first or
    after its last sample) of ``n_frames``."""

    outside: np.ndarray
    n_frames: int


def check_log_overlap(
    telemetry: Telemetry,
    log_times: np.ndarray,
    video: str | Path,
    log: str | Path,
    manifest: str | Path,
) -> LogOverlap:
    """The frames' log times ``log_times`` (N,) against the log's span.

    None inside: a :class:`TelemetryError` naming the video, the log and both spans (and the
    clocks where they differ: a dataflash ``.bin`` counts from boot, a ``.tlog`` in unix time).
    Some outside: a warning naming the frames.  A log without attitude: a warning (no 3D).
    """
    span = log_span(telemetry)
    n = len(log_times)
    if span is None or n == 0:
        return LogOverlap(np.zeros(0, np.int64), n)
    lo, hi = span
    t0, t1 = float(log_times[0]), float(log_times[-1])
    outside = np.flatnonzero((log_times < lo - 1e-9) | (log_times > hi + 1e-9))
    if len(outside) == n:
        hint = ""
        if _clock(t0) != _clock(lo):
            hint = (
                f"; first_frame_time is {_clock(t0)} but the log counts {_clock(lo)}"
                " (a dataflash .bin's clock is seconds since boot, a .tlog's unix time)"
            )
        raise TelemetryError(
            video,
            f"the video (log time {t0:.3f} to {t1:.3f} s by first_frame_time in {manifest}) "
            f"does not overlap the log {log} ({lo:.3f} to {hi:.3f} s){hint}",
        )
    if len(outside):
        logger.warning(
            "%s: frames %s (%d of %d) lie outside the log %s's time span (%.3f to %.3f s): "
            "no telemetry there (no 3D with the flat localiser, only what VO carries on with "
            "the joint one)",
            video,
            frame_ranges(outside + 1),
            len(outside),
            n,
            log,
            lo,
            hi,
        )
    return LogOverlap(outside, n)


def no_attitude(telemetry: Telemetry, log: str | Path) -> bool:
    """Whether the log holds no attitude sample at all (warned about: 2-D tracks only)."""
    att = telemetry.attitude
    if att is not None and len(att) > 0 and np.any(np.isfinite(att.values)):
        return False
    logger.warning(
        "%s: the log holds no attitude (ATTITUDE / ATT): the camera's orientation is unknown, "
        "so there are no 3D positions, 2-D tracks only",
        log,
    )
    return True


def without_missing_sensors(warnings: InputWarnings, config: PipelineConfig) -> PipelineConfig:
    """The config a run can keep to with what its log lacks: without any attitude the joint
    estimator has no orientation to solve about (every window fails, and its frames, 2-D tracks
    too, would be lost), so the flat localiser writes the 2-D tracks without 3D positions."""
    if warnings.no_attitude and config.localizer.method == "joint":
        logger.warning("no attitude in the log: the flat localiser instead of the joint one")
        return replace(config, localizer=replace(config.localizer, method="flat"))
    return config
