"""The frames' own faults, found as a run reads them (``summary.json``'s ``faults``).

Per frame, from the image alone (about a millisecond at 960x540):

- ``frozen``: the image repeats the one before, not over-exposed (mean |difference| below
  :data:`FROZEN_MEAN_DIFF` grey levels: a camera stall the encoder filled with copies; a
  still camera's sensor noise alone differs by more);
- ``overexposed``: more than :data:`SATURATED_FRACTION` of the pixels at 250 or brighter;
- ``low_detail``: the image's sharpness (the smaller of the mean |difference| between
  horizontal and between vertical neighbours, at half size, so that blur along either axis
  shows) below :data:`LOW_DETAIL_RATIO` of its median over the last :data:`REFERENCE_FRAMES`
  frames without a fault: blur, or a stretch of ground without texture.

and from the VO: ``vo_lost``, from a frame where it lost itself until it tracks again.
"""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np

from eyesky.records import Array, FaultKind, SensorFault

__all__ = ["FrameChecks"]

#: [grey levels] mean |difference| below which a frame is a copy of the one before
FROZEN_MEAN_DIFF = 0.05
#: the fraction of saturated pixels (>= 250) that makes a frame over-exposed
SATURATED_FRACTION = 0.5
#: a frame whose sharpness is below this fraction of the recent median has lost its detail
LOW_DETAIL_RATIO = 0.65
#: frames (without a fault) whose median sharpness is the reference
REFERENCE_FRAMES = 60

_DETAIL: dict[str, str] = {
    "frozen": "{n} frames repeat the one before (a camera stall)",
    "overexposed": "{n} frames over-exposed (most pixels saturated)",
    "low_detail": "{n} frames with little image detail (blur, or ground without texture)",
    "vo_lost": "no VO in {n} frames (lost, then re-initialising)",
}


class FrameChecks:
    """Feed each frame's image (:meth:`image`) and VO status (:meth:`vo`); :meth:`faults`
    gives the stretches found so far."""

    def __init__(self) -> None:
        self._flags: dict[str, list[bool]] = {k: [] for k in _DETAIL}
        self._prev: np.ndarray | None = None
        self._sharpness: deque[float] = deque(maxlen=REFERENCE_FRAMES)
        self._vo_lost = False  # from a loss until the VO tracks again

    def image(self, image: np.ndarray) -> None:
        """One frame's image (H, W, 3) BGR or (H, W) grey, uint8, in frame order."""
        prev, self._prev = self._prev, image
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        over = float(np.count_nonzero(gray >= 250)) > SATURATED_FRACTION * gray.size
        frozen = bool(  # saturated frames are alike without being copies
            not over
            and prev is not None
            and prev.shape == image.shape
            and cv2.norm(image, prev, cv2.NORM_L1) < FROZEN_MEAN_DIFF * image.size
        )
        small = cv2.pyrDown(gray).astype(np.float32)
        sharp = min(
            float(np.abs(np.diff(small, axis=1)).mean()),
            float(np.abs(np.diff(small, axis=0)).mean()),
        )
        low = bool(
            not frozen
            and not over
            and self._sharpness
            and sharp < LOW_DETAIL_RATIO * float(np.median(self._sharpness))
        )
        if not (frozen or over or low):
            self._sharpness.append(sharp)
        for kind, flag in (("frozen", frozen), ("overexposed", over), ("low_detail", low)):
            self._flags[kind].append(flag)

    def vo(self, status: str) -> None:
        """The VO's status for the frame (``eyesky.frontend.vo.VoStatus``)."""
        if status == "lost":
            self._vo_lost = True
        elif status == "ok":
            self._vo_lost = False
        self._flags["vo_lost"].append(self._vo_lost)

    def flags(self, start: int = 0) -> dict[str, tuple[bool, ...]]:
        """Each kind's per-frame flags from the ``start``-th frame on (0-based), for a copy of
        the checks kept in another process (:meth:`add_flags`; :mod:`eyesky.workers`)."""
        return {kind: tuple(f[start:]) for kind, f in self._flags.items()}

    def add_flags(self, flags: dict[str, tuple[bool, ...]]) -> None:
        """Append flags made by another instance's :meth:`flags`: :meth:`faults` then holds
        its frames too (the images are not needed)."""
        for kind, f in flags.items():
            self._flags[kind].extend(f)

    def faults(self, times: Array) -> list[SensorFault]:
        """The stretches of each kind, ``start_s``/``end_s`` the first and the last such
        frame's video time (``times``: (N,) [s] per frame, row k frame k + 1)."""
        from eyesky.io.sensor_checks import frame_runs

        out = []
        for kind, flags in self._flags.items():
            k: FaultKind = kind  # type: ignore[assignment]
            for s, e, n in frame_runs(np.array(flags, bool), times[: len(flags)]):
                out.append(
                    SensorFault("camera", k, round(s, 3), round(e, 3), _DETAIL[kind].format(n=n))
                )
        return sorted(out, key=lambda f: (f.start_s, f.kind))
