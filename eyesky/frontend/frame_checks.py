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

From the camera's motion (:meth:`FrameChecks.motion`): ``no_baseline``, from the camera
turning by :data:`NO_BASELINE_MIN_TURN_DEG` or more over the last :data:`BASELINE_WINDOW_S`
while its translation over that second subtends less than
:data:`NO_BASELINE_MAX_PARALLAX_DEG` at the ground it looks at (a hover while yawing) until
it moves again (:data:`BASELINE_RESUME_PARALLAX_DEG`): what comes into view cannot be
triangulated, the VO's map empties and its steps are not to be trusted
(:class:`~eyesky.frontend.stage.Frontend` drops them and restarts the VO after it).
"""

from __future__ import annotations

import math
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
#: [s] the window over which the camera's turn and its translation are compared
BASELINE_WINDOW_S = 1.0
#: [deg] a turn this large in the window ...
NO_BASELINE_MIN_TURN_DEG = 5.0
#: [deg] ... with a translation subtending less than this at the viewed ground: no baseline
#: (a 2.3 deg two-view start needs about 5 s of this; flying at 2 m/s from 35 m gives 3.3)
NO_BASELINE_MAX_PARALLAX_DEG = 0.5
#: [deg] the stretch ends when the translation over the window subtends this again
BASELINE_RESUME_PARALLAX_DEG = 1.0

_DETAIL: dict[str, str] = {
    "frozen": "{n} frames repeat the one before (a camera stall)",
    "overexposed": "{n} frames over-exposed (most pixels saturated)",
    "low_detail": "{n} frames with little image detail (blur, or ground without texture)",
    "vo_lost": "no VO in {n} frames (lost, then re-initialising)",
    "no_baseline": "{n} frames turning without moving (no baseline: VO steps not used)",
}


class FrameChecks:
    """Feed each frame's image (:meth:`image`) and VO status (:meth:`vo`); :meth:`faults`
    gives the stretches found so far."""

    def __init__(self) -> None:
        self._flags: dict[str, list[bool]] = {k: [] for k in _DETAIL}
        self._prev: np.ndarray | None = None
        self._sharpness: deque[float] = deque(maxlen=REFERENCE_FRAMES)
        self._vo_lost = False  # from a loss until the VO tracks again
        self._motion: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._no_baseline = False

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

    @property
    def frozen(self) -> bool:
        """Whether the latest :meth:`image` repeats the one before it (a stalled camera's copy:
        no new measurement in it)."""
        flags = self._flags["frozen"]
        return bool(flags and flags[-1])

    @property
    def stall_ended(self) -> bool:
        """Whether the latest :meth:`image` is the first new one after a stall's copies."""
        flags = self._flags["frozen"]
        return len(flags) >= 2 and flags[-2] and not flags[-1]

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

    def motion(
        self, time: float, world_R_cam: Array | None, world_v: Array | None, depth_m: float
    ) -> bool:
        """One frame's camera orientation ``world_R_cam`` (3, 3), horizontal-and-vertical
        velocity ``world_v`` (3,) [m/s] and distance to the ground it looks at ``depth_m``
        [m] (None / NaN where unknown) at video ``time`` [s]: whether the frame is in a
        stretch without baseline (module docstring).  The stretch starts on a turn of
        :data:`NO_BASELINE_MIN_TURN_DEG` in :data:`BASELINE_WINDOW_S` with the window's
        translation (its mean velocity times its length) under
        :data:`NO_BASELINE_MAX_PARALLAX_DEG`, and lasts until the camera moves again (the
        translation over :data:`BASELINE_RESUME_PARALLAX_DEG`) or its pose is unknown."""
        known = (
            world_R_cam is not None
            and world_v is not None
            and bool(np.all(np.isfinite(world_R_cam)) and np.all(np.isfinite(world_v)))
            and math.isfinite(depth_m)
            and depth_m > 0
        )
        if not known:
            self._motion.clear()
            self._no_baseline = False
        else:
            assert world_R_cam is not None and world_v is not None
            self._motion.append((time, np.asarray(world_R_cam, float), np.asarray(world_v)))
            while len(self._motion) > 1 and self._motion[1][0] <= time - BASELINE_WINDOW_S:
                self._motion.popleft()
            t0, R0, _ = self._motion[0]
            if time - t0 >= BASELINE_WINDOW_S - 1e-6:
                cos = (np.trace(R0.T @ world_R_cam) - 1.0) / 2.0
                turn = math.degrees(math.acos(float(np.clip(cos, -1.0, 1.0))))
                v = np.mean([m[2] for m in self._motion], axis=0)
                moved = float(np.linalg.norm(v)) * (time - t0)
                parallax = math.degrees(math.atan2(moved, depth_m))
                if self._no_baseline:
                    self._no_baseline = parallax < BASELINE_RESUME_PARALLAX_DEG
                else:
                    self._no_baseline = (
                        turn >= NO_BASELINE_MIN_TURN_DEG and parallax < NO_BASELINE_MAX_PARALLAX_DEG
                    )
        self._flags["no_baseline"].append(self._no_baseline)
        return self._no_baseline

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
