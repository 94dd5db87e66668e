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
import math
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

#: tracked frames after a VO (re)start over which its scale is checked against the GPS speed
SCALE_CHECK_FRAMES = 15
#: a map off the GPS distance by more than this fraction is rescaled ...
SCALE_CHECK_TOLERANCE = 0.05
#: [m] ... where the GPS flew at least this far in those frames (the fixes' 0.1 m/s noise)
SCALE_CHECK_MIN_M = 0.5


@dataclass(frozen=True)
class FrameContext:
    """What one frame measured before its tracks are final.

    ``state``: the camera pose from telemetry; ``vo``: the VO step from the previous frame
    (None: no VO, or lost); ``vo_pose``: (4, 4) world_T_cam from VO in the world's ENU, or None;
    ``ground``: plane observations made at this frame; ``frozen``: the image repeats the one
    before (a camera stall, :class:`~eyesky.frontend.frame_checks.FrameChecks`): it measures
    nothing, so it has no VO step, adds nothing to the ground's window and its tracks'
    boxes are not footpoints.
    """

    frame: int
    state: CameraState
    vo: RelativePose | None = None
    vo_pose: Array | None = None
    ground: tuple[GroundObservation, ...] = ()
    frozen: bool = False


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
        self._turning = False  # in a stretch without baseline (FrameChecks.motion)
        self._gps_v: tuple[float, Array] | None = None  # the last GPS velocity fix (t, v)
        # a new map's scale check: [GPS distance, VO distance, frames] (None: none running)
        self._scale: list[float] | None = None
        self._fps = 1.0 / float(np.median(np.diff(telemetry.times))) if len(telemetry) > 1 else 30.0
        self.rescaled: list[float] = []  # the scale factors the checks applied
        self._vo_prev: tuple[float, Array] | None = None  # the VO's last camera centre (t, p)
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
        # A stalled camera repeats its last image while the drone flies on: the VO passes
        # over the copies, and the first new image's step spans the whole stall, which is
        # not a step between frames (telemetry bridges them).
        frozen = self.checks.frozen
        if self.vo is None:
            return FrameContext(frame, state, frozen=frozen)
        if frozen:
            self.vo.skip()
            self.checks.vo(self.vo.state)  # as it stood: the copy changes nothing
            return FrameContext(frame, state, frozen=True)
        baro = float(tel.baro_alt[i]) if np.isfinite(tel.baro_alt[i]) else None
        vf = self.vo.track(
            image, float(tel.times[i]), state.world_R_cam if state.valid else None, baro
        )
        if vf.status == "lost":
            self.lost += 1
        self.checks.vo(vf.status)
        relative = vf.relative
        if self._no_baseline(i, state, vf.world_T_cam) and relative is not None:
            relative = None  # the estimator bridges the frame with telemetry
        if self.checks.stall_ended:
            relative = None
        self._check_scale(i, vf.status, vf.relative)
        pose = vf.world_T_cam
        if pose is None:
            return FrameContext(frame, state, relative, frozen=frozen)
        if self._offset is None:
            gps = tel.gps_enu[i]
            xy = gps[:2] if np.all(np.isfinite(gps[:2])) else np.zeros(2)
            self._offset = np.r_[xy - pose[:2, 3], 0.0]
        pose = pose.copy()
        pose[:3, 3] += self._offset
        return FrameContext(frame, state, relative, pose, frozen=frozen)

    def _velocity(self, i: int) -> Array | None:
        """The camera's velocity at row ``i`` from the last GPS velocity fix (at most 0.5 s
        old; its vertical 0 where the log has none) [m/s], or None."""
        tel = self.telemetry
        fixes = tel.gps_velocity[i] if tel.gps_velocity else ()
        if fixes and np.all(np.isfinite(fixes[-1].world_v[:2])):
            self._gps_v = (fixes[-1].time, np.nan_to_num(fixes[-1].world_v))
        if self._gps_v is not None and float(tel.times[i]) - self._gps_v[0] <= 0.5:
            return self._gps_v[1]
        return None

    def _no_baseline(self, i: int, state: CameraState, vo_pose: Array | None) -> bool:
        """Whether row ``i`` is in a stretch without baseline (``FrameChecks.motion``: the
        logged turn against the translation, at the distance to the ground the camera looks
        at); when such a stretch ends the VO starts a new map (``VisualOdometry.restart``):
        the old one holds the few points that stayed in view and seeds that never
        triangulated.  The velocity is the last GPS velocity fix's (within 0.5 s), else the
        VO's last step's."""
        assert self.vo is not None
        tel = self.telemetry
        t = float(tel.times[i])
        R = state.world_R_cam if bool(np.all(np.isfinite(tel.attitude[i]))) else None
        h = float(tel.baro_alt[i])
        depth = math.nan
        if R is not None and math.isfinite(h):
            depth = h / max(-float(R[2, 2]), 0.2)  # along the optical axis to level ground
        v = self._velocity(i)
        if v is None and vo_pose is not None and self._vo_prev is not None:
            dt = max(t - self._vo_prev[0], 1e-3)
            v = (vo_pose[:3, 3] - self._vo_prev[1]) / dt
        self._vo_prev = None if vo_pose is None else (t, vo_pose[:3, 3].copy())
        flag = self.checks.motion(t, R, v, depth)
        if self._turning and not flag:
            self.vo.restart()
        self._turning = flag
        return flag

    def _check_scale(self, i: int, status: str, relative: RelativePose | None) -> None:
        """After each VO (re)start, its map's scale against the GPS speed: over the first
        :data:`SCALE_CHECK_FRAMES` tracked frames, the distance the GPS velocity fixes fly
        against the VO's steps.  The two-view start takes its scale from the barometer and
        the densest height among its points, which is the take-off ground only where the
        view is level with it: a start over raised ground (after a white-out, a stretch
        without texture) made the map 10-15 % too large, and with it every later ground
        plane metres off.  Off by more than :data:`SCALE_CHECK_TOLERANCE` with at least
        :data:`SCALE_CHECK_MIN_M` flown, the map is rescaled (``VisualOdometry.rescale``).
        Until the check ends no ground planes are made (their window would mix scales)."""
        assert self.vo is not None
        if status != "ok":
            self._scale = [0.0, 0.0, 0]  # initialising: the new map is to be checked
            return
        if self._scale is None or relative is None:
            return
        v = self._velocity(i)
        dt = 1.0 / self._fps
        if v is not None:
            self._scale[0] += float(np.linalg.norm(v)) * dt
            self._scale[1] += float(np.linalg.norm(relative.prev_T_cur[:3, 3]))
        self._scale[2] += 1
        if self._scale[2] < SCALE_CHECK_FRAMES:
            return
        gps_m, vo_m, _ = self._scale
        self._scale = None
        if gps_m >= SCALE_CHECK_MIN_M and vo_m > 0:
            r = gps_m / vo_m
            if abs(r - 1.0) > SCALE_CHECK_TOLERANCE:
                self.vo.rescale(r)
                self.rescaled.append(r)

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
        if self.ground_estimator is None or ctx.frozen:  # a copy: no parallax, wrong depths
            return ctx
        points = None
        if self.vo is not None and ctx.vo_pose is not None and self._offset is not None:
            points = self.vo.map_points + self._offset
        pose = None if self._scale is not None else ctx.vo_pose  # a scale being checked
        obs = self.ground_estimator.observe(image, pose, boxes, points)[0]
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
                    bool(tracks.interpolated[j]) or ctx.frozen,
                )
                for j in range(len(tracks))
            ),
            vo=ctx.vo,
            ground=ctx.ground,
            gps_velocity=tel.gps_velocity[i] if tel.gps_velocity else (),
        )
