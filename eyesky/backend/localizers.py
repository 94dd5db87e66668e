"""The localiser as a run stage: a frame's measurements in, final frame estimates out.

Three implementations of one small interface (:class:`Localizer`):

- :class:`FlatLocalizer` — the paper's ``Det+Flat_Ground_Asmp``: each footpoint back-projected
  onto flat ground with the camera pose from telemetry, frame by frame
  (:mod:`eyesky.frontend.flatground`);
- :class:`OnlineLocalizer` — the joint estimator's sliding-window iSAM2
  (:class:`eyesky.backend.estimator.Estimator`): a frame is final when it leaves the window;
- :class:`BatchLocalizer` — the whole flight solved at once when it ends (batch LM,
  :func:`eyesky.backend.estimator.batch_estimate`).

``add(m)`` returns the frames that became final, ``finish()`` the rest; ``salvage()`` is the
partial flush after a failure: what can still be estimated from the frames measured so far.
"""

from __future__ import annotations

import logging
import math
from typing import Literal, Protocol

import numpy as np

from eyesky.backend.estimator import Estimator, batch_estimate
from eyesky.config import PipelineConfig
from eyesky.frontend.flatground import backproject_flat
from eyesky.records import (
    Camera,
    CameraState,
    EstimatorSummary,
    FrameEstimate,
    FrameMeasurements,
    ObjectState,
    bottom_centre,
)

__all__ = [
    "BatchLocalizer",
    "FlatLocalizer",
    "Localizer",
    "OnlineLocalizer",
    "make_localizer",
]

logger = logging.getLogger(__name__)


class Localizer(Protocol):
    #: "online" or "offline (batch LM)", as summary.json says
    mode: str
    #: the camera poses written: from telemetry alone, or estimated jointly
    camera: Literal["telemetry", "joint"]

    def add(self, m: FrameMeasurements) -> list[FrameEstimate]: ...

    def finish(self) -> list[FrameEstimate]: ...

    def salvage(self, interrupted: bool) -> list[FrameEstimate]: ...

    def summary(self) -> EstimatorSummary | None: ...


class FlatLocalizer:
    """Footpoints onto ``z = localizer.ground_height`` with the telemetry camera, per frame."""

    mode = "online"
    camera: Literal["telemetry", "joint"] = "telemetry"

    def __init__(self, camera: Camera, config: PipelineConfig) -> None:
        self._camera = camera
        self._config = config.localizer

    def add(self, m: FrameMeasurements) -> list[FrameEstimate]:
        valid = m.world_R_cam is not None and m.baro_alt is not None
        R = m.world_R_cam if m.world_R_cam is not None else np.eye(3)
        en = m.gps_enu[:2] if m.gps_enu is not None else np.zeros(2)
        alt = m.baro_alt if m.baro_alt is not None else np.nan
        state = CameraState(R, np.array([en[0], en[1], alt]), valid)
        # The raw (distorted) bottom-centre pixel: ``Camera.rays`` undistorts.
        uv = bottom_centre([t.ltwh for t in m.tracks])
        world, rng = backproject_flat(self._camera, state, uv, self._config)
        objects = tuple(
            ObjectState(
                t.id, t.category, world[j], None, np.full(3, np.nan), float(rng[j]), t.ltwh, t.score
            )
            for j, t in enumerate(m.tracks)
        )
        pose = None
        if valid:
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = state.world_R_cam, state.world_p_cam
        return [FrameEstimate(m.frame, m.time, pose, objects)]

    def finish(self) -> list[FrameEstimate]:
        return []

    def salvage(self, interrupted: bool) -> list[FrameEstimate]:
        return []

    def summary(self) -> EstimatorSummary | None:
        return None


class OnlineLocalizer:
    """The sliding-window joint estimator: frames are final as they leave the window."""

    mode = "online"
    camera: Literal["telemetry", "joint"] = "joint"

    def __init__(self, camera: Camera, config: PipelineConfig) -> None:
        self.estimator = Estimator(camera, config.estimator, keep_history=False)
        self._finished = False

    def add(self, m: FrameMeasurements) -> list[FrameEstimate]:
        return self.estimator.add_frame(m)

    def finish(self) -> list[FrameEstimate]:
        if self._finished:
            return []
        self._finished = True
        return self.estimator.finish()

    def salvage(self, interrupted: bool) -> list[FrameEstimate]:
        """What the window holds is estimated already: keep it, interrupted or not."""
        return self.finish()

    def summary(self) -> EstimatorSummary | None:
        s = self.estimator.stats
        upd = np.asarray(s.update_s) * 1e3
        return EstimatorSummary(
            recoveries=s.recoveries,
            vo_rejected=self.estimator.vo_rejected,
            update_ms_median=float(np.median(upd)) if len(upd) else None,
            update_ms_p99=float(np.percentile(upd, 99)) if len(upd) else None,
            yaw_bias_deg=None if (b := self.estimator.yaw_bias) is None else math.degrees(b),
        )


class BatchLocalizer:
    """Gathers every frame's measurements and solves the whole flight at once at the end."""

    mode = "offline (batch LM)"
    camera: Literal["telemetry", "joint"] = "joint"

    def __init__(self, camera: Camera, config: PipelineConfig) -> None:
        self._camera = camera
        self._config = config.estimator
        self.recorded: list[FrameMeasurements] = []

    def add(self, m: FrameMeasurements) -> list[FrameEstimate]:
        self.recorded.append(m)
        return []

    def finish(self) -> list[FrameEstimate]:
        logger.info("offline: solving %d frames at once (batch LM)", len(self.recorded))
        frames, self.recorded = self.recorded, []
        return batch_estimate(self._camera, frames, self._config) if frames else []

    def salvage(self, interrupted: bool) -> list[FrameEstimate]:
        """After a failure, solve the frames measured before it.  Not after an interrupt: the
        user wants out now, and ``eyesky reoptimize`` solves the recorded measurements."""
        return [] if interrupted else self.finish()

    def summary(self) -> EstimatorSummary | None:
        return None


def make_localizer(camera: Camera, config: PipelineConfig, offline: bool) -> Localizer:
    """``localizer.method`` and ``--offline`` -> the localiser (``flat`` ignores offline)."""
    if config.localizer.method == "flat":
        return FlatLocalizer(camera, config)
    return BatchLocalizer(camera, config) if offline else OnlineLocalizer(camera, config)
