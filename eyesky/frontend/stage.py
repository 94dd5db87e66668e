"""The frontend as a run stage: images -> camera motion (VO) and ground planes -> measurements.

Per frame, :meth:`Frontend.track` runs the semi-direct VO (:mod:`eyesky.frontend.vo`) and
:meth:`Frontend.ground` the multi-view ground planes under the frame's detections
(:mod:`eyesky.frontend.ground`); both are optional (``frontend.vo.enabled`` /
``frontend.ground.enabled``; the ground needs the VO's poses), and each takes its own nested
config (``frontend.vo``, ``frontend.ground``) as it is.
The result, a :class:`FrameContext`, waits until the tracker has made the frame's tracks final;
:meth:`Frontend.measure` then turns it and the tracks into the frame's
:class:`~eyesky.records.FrameMeasurements` for the localiser.

With ``eyesky run --workers 2|3`` the frontend runs in a worker process (:mod:`eyesky.workers`)
and the run's own :class:`Frontend` only measures: after each frame the worker's
:meth:`Frontend.update` (what the frame changed that :meth:`Frontend.measure`, ``lost`` and
:meth:`Frontend.faults` read) is :meth:`Frontend.apply`'d to it, so it measures as the one that
tracked would at that frame.

The VO's own world has ENU axes from the first attitude and its origin under the camera; it is
moved onto the telemetry's ENU (by the GPS position where VO starts) so the ground cells
(regions) are the world's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from eyesky.frontend.config import FrontendConfig
from eyesky.frontend.frame_checks import FrameChecks
from eyesky.frontend.ground import GroundEstimator
from eyesky.frontend.vo import VisualOdometry
from eyesky.io.flight import FrameTelemetry
from eyesky.records import (
    Array,
    Boxes,
    Camera,
    CameraState,
    Category,
    FrameMeasurements,
    GroundObservation,
    RelativePose,
    SensorFault,
    TrackObservation,
)

__all__ = ["FrameContext", "Frontend", "FrontendUpdate"]


@dataclass(frozen=True)
class FrameContext:
    """What one frame measured before its tracks are final.

    ``state``: the camera pose from telemetry; ``vo``: the VO step from the previous frame
    (None: no VO, or lost); ``vo_pose``: (4, 4) world_T_cam from VO in the world's ENU, or None;
    ``ground``: plane observations made at this frame.
    """

    frame: int
    state: CameraState
    vo: RelativePose | None = None
    vo_pose: Array | None = None
    ground: tuple[GroundObservation, ...] = ()


@dataclass(frozen=True)
class FrontendUpdate:
    """What the frames since the last :meth:`Frontend.update` changed in the state a measuring
    copy reads: ``lost`` (the VO's lost frames so far), ``flags`` (the frames' check flags,
    :meth:`~eyesky.frontend.frame_checks.FrameChecks.flags`) and ``planes`` (the regions whose
    world plane was fitted anew: region -> (up-normal, point) [m], ENU)."""

    lost: int
    flags: dict[str, tuple[bool, ...]]
    planes: dict[int, tuple[Array, Array]]


class Frontend:
    """``track(frame, image)`` -> ``ground(context, image, detections)`` -> (tracks final)
    ``measure(context, tracks)``.  ``lost``: frames the VO reported lost; :meth:`faults`:
    the frames' faults so far (:mod:`eyesky.frontend.frame_checks`)."""

    def __init__(self, camera: Camera, config: FrontendConfig, telemetry: FrameTelemetry) -> None:
        self.camera = camera
        self.telemetry = telemetry
        self.vo: VisualOdometry | None = None
        self.ground_estimator: GroundEstimator | None = None
        self.lost = 0
        self._offset: Array | None = None
        self.checks = FrameChecks()
        self._sent_frames = 0  # frames whose check flags update() has given
        self._sent_planes: dict[int, tuple[Array, Array]] = {}
        if config.vo.enabled:
            self.vo = VisualOdometry(camera, config.vo)
            if config.ground.enabled:
                self.ground_estimator = GroundEstimator(camera, config.ground)

    @property
    def components(self) -> tuple[str | None, str | None]:
        """What runs: (VO, ground) names for the run summary, None where off."""
        return (
            "svo" if self.vo is not None else None,
            "mvs-planes" if self.ground_estimator is not None else None,
        )

    def track(self, frame: int, image: np.ndarray) -> FrameContext:
        """Frame ``frame`` (1-based): its telemetry pose and its VO step and pose."""
        i = frame - 1
        tel = self.telemetry
        state = tel.state(i)
        self.checks.image(image)
        if self.vo is None:
            return FrameContext(frame, state)
        baro = float(tel.baro_alt[i]) if np.isfinite(tel.baro_alt[i]) else None
        vf = self.vo.track(
            image, float(tel.times[i]), state.world_R_cam if state.valid else None, baro
        )
        if vf.status == "lost":
            self.lost += 1
        self.checks.vo(vf.status)
        pose = vf.world_T_cam
        if pose is None:
            return FrameContext(frame, state, vf.relative)
        if self._offset is None:
            gps = tel.gps_enu[i]
            xy = gps[:2] if np.all(np.isfinite(gps[:2])) else np.zeros(2)
            self._offset = np.r_[xy - pose[:2, 3], 0.0]
        pose = pose.copy()
        pose[:3, 3] += self._offset
        return FrameContext(frame, state, vf.relative, pose)

    def update(self) -> FrontendUpdate:
        """What the frames tracked since the last call changed (:class:`FrontendUpdate`)."""
        flags = self.checks.flags(self._sent_frames)
        self._sent_frames += max(map(len, flags.values()), default=0)
        planes: dict[int, tuple[Array, Array]] = {}
        if self.ground_estimator is not None:
            sent = self._sent_planes
            # a fit replaces the region's tuple: a new object is a new plane
            planes = {
                r: p for r, p in self.ground_estimator.world_planes.items() if sent.get(r) is not p
            }
            sent.update(planes)
        return FrontendUpdate(self.lost, flags, planes)

    def apply(self, update: FrontendUpdate) -> None:
        """Take another frontend's :meth:`update` (one that tracks the frames this one
        measures): ``lost``, :meth:`faults` and :meth:`measure` then hold its frames."""
        self.lost = update.lost
        self.checks.add_flags(update.flags)
        if self.ground_estimator is not None:
            self.ground_estimator.set_world_planes(update.planes)

    def faults(self) -> list[SensorFault]:
        """The frames' faults so far (:class:`~eyesky.frontend.frame_checks.FrameChecks`)."""
        return self.checks.faults(self.telemetry.times)

    def ground(self, ctx: FrameContext, image: np.ndarray, boxes: Boxes) -> FrameContext:
        """``ctx`` with the ground-plane observations under ``boxes`` (every
        ``frontend.ground.every`` frames; the detections, as the frame's tracks may come frames
        later)."""
        if self.ground_estimator is None:
            return ctx
        points = None
        if self.vo is not None and ctx.vo_pose is not None and self._offset is not None:
            points = self.vo.map_points + self._offset
        obs = self.ground_estimator.observe(image, ctx.vo_pose, boxes, points)[0]
        return dataclasses.replace(ctx, ground=obs)

    def regions(self, world_T_cam: Array | None, boxes: Boxes) -> np.ndarray:
        """The ground region (cell) under each box; 0 (the take-off ground) without a pose."""
        if self.ground_estimator is None or world_T_cam is None or len(boxes) == 0:
            return np.zeros(len(boxes), np.int64)
        return np.asarray(self.ground_estimator.regions(world_T_cam, boxes), np.int64)

    def measure(self, ctx: FrameContext, tracks: Boxes) -> FrameMeasurements:
        """The frame's measurements once its tracks are final (and ``measurements.jsonl``'s
        record): telemetry, the VO step, the planes, and each track's footpoint and region."""
        i = ctx.frame - 1
        tel = self.telemetry
        att_ok = bool(np.all(np.isfinite(tel.attitude[i])))
        uv = self.camera.undistort_points(tracks.bottom_centre)
        regions = self.regions(ctx.vo_pose, tracks)
        return FrameMeasurements(
            frame=ctx.frame,
            time=float(tel.times[i]),
            world_R_cam=ctx.state.world_R_cam if att_ok else None,
            baro_alt=float(tel.baro_alt[i]) if np.isfinite(tel.baro_alt[i]) else None,
            gps_enu=tel.gps_enu[i].copy() if np.all(np.isfinite(tel.gps_enu[i])) else None,
            tracks=tuple(
                TrackObservation(
                    int(tracks.id[j]),
                    Category.of(tracks.category[j]),
                    uv[j],
                    tracks.ltwh[j].copy(),
                    float(tracks.score[j]),
                    int(regions[j]),
                )
                for j in range(len(tracks))
            ),
            vo=ctx.vo,
            ground=ctx.ground,
            gps_velocity=tel.gps_velocity[i] if tel.gps_velocity else (),
        )
