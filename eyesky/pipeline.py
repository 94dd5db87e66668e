"""``eyesky run``: io -> frontend -> tracking -> localisation -> outputs, streamed frame by frame.

Per frame: the image -> semi-direct VO (:mod:`eyesky.frontend.vo`) -> tracking -> ground
planes under the tracked boxes (:mod:`eyesky.frontend.ground`) -> the joint estimator
(:mod:`eyesky.backend.estimator`, sliding-window iSAM2; ``--offline``: batch LM over the whole
flight) -> outputs.  ``localizer.method: flat`` swaps the estimator for the paper's
``Det+Flat_Ground_Asmp`` back-projection (:mod:`eyesky.frontend.flatground`).  Outputs are
appended as each frame is final (a killed run keeps every frame already written) and
``summary.json`` records how far the run got.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eyesky import __version__
from eyesky.backend.estimator import (
    Estimator,
    FrameEstimate,
    GroundPlane,
    ObjectState,
    batch_estimate,
)
from eyesky.backend.measurements import (
    FrameMeasurements,
    GroundObservation,
    RelativePose,
    TrackObservation,
)
from eyesky.config import FrontendConfig, PipelineConfig, to_dict
from eyesky.errors import EyeskyError
from eyesky.frames import enu_to_geodetic
from eyesky.frontend.flatground import CameraState, Mount, backproject_flat, camera_state
from eyesky.io.flight import load_flight
from eyesky.io.outputs import ObjectEstimate, RunWriter
from eyesky.io.video import open_frames
from eyesky.records import (
    CATEGORY_IDS,
    Boxes,
    Camera,
    GeoPoint,
    Telemetry,
    Trajectory,
    category_name,
)
from eyesky.tracking.iou import IouTracker

logger = logging.getLogger(__name__)

#: progress(frames_done, frames_total, info) — info holds e.g. "objects" in view.
Progress = Callable[[int, int, dict[str, Any]], None]


@dataclass(frozen=True)
class RunResult:
    """What a run did: where it wrote, how far it got, and how fast."""

    out_dir: Path
    frames_done: int
    frames_total: int
    tracks: int
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.frames_done == self.frames_total

    @property
    def fps(self) -> float:
        total = self.timings_s.get("total", math.nan)
        return self.frames_done / total if total > 0 else math.nan


@dataclass(frozen=True)
class _TelemetryAtFrames:
    """Telemetry interpolated at every frame time (vectorised once, read per frame)."""

    attitude: np.ndarray  # (N, 3) rad, NaN where missing
    baro_alt: np.ndarray  # (N,) m
    gps_enu: np.ndarray  # (N, 3) m


def _sample(telemetry: Telemetry, log_times: np.ndarray) -> _TelemetryAtFrames:
    n = len(log_times)
    att = (
        telemetry.attitude.at(log_times)
        if telemetry.attitude is not None
        else np.full((n, 3), np.nan)
    )
    baro = (
        telemetry.baro.at(log_times)[:, telemetry.baro.columns.index("alt")]
        if telemetry.baro is not None
        else np.full(n, np.nan)
    )
    if telemetry.gps is not None and len(telemetry.gps) > 1:
        g = telemetry.gps
        idx = [g.columns.index(c) for c in ("east", "north", "up")]
        gps = g.at(log_times)[:, idx]
    else:
        gps = np.full((n, 3), np.nan)
    return _TelemetryAtFrames(att, baro, gps)


def run_flight(
    flight_dir: str | Path,
    out_dir: str | Path,
    config: PipelineConfig | None = None,
    progress: Progress | None = None,
    offline: bool = False,
) -> RunResult:
    """Run the pipeline over a flight folder and write the run folder (FORMATS.md).

    ``offline``: no sliding window — every frame's measurements are gathered (and written to
    ``measurements.jsonl`` as they come) and the whole flight is solved at once (batch LM)
    when the video ends; the best accuracy, when latency does not matter.  With the flat
    localiser there is nothing to solve and ``offline`` changes nothing.
    """
    config = config or PipelineConfig()
    t_start = time.perf_counter()
    flight = load_flight(flight_dir)
    m = flight.manifest
    frames = open_frames(flight.root / m.video, fps=m.fps)  # type: ignore[attr-defined]
    n = len(frames)
    mount = Mount(
        m.mount.mode,  # type: ignore[attr-defined]
        math.radians(m.mount.roll_deg),  # type: ignore[attr-defined]
        math.radians(m.mount.pitch_deg),  # type: ignore[attr-defined]
        math.radians(m.mount.yaw_deg),  # type: ignore[attr-defined]
    )
    video_t = (np.arange(1, n + 1) - 1) / frames.fps
    log_t = m.first_frame_time + video_t  # type: ignore[attr-defined]
    tel = _sample(flight.telemetry, log_t)
    missing = np.flatnonzero(
        ~np.isfinite(tel.baro_alt) | ~np.all(np.isfinite(tel.attitude), axis=1)
    )
    if len(missing):
        logger.warning(
            "%s: no barometer/attitude sample at %d of %d frames (first: %d): no 3D there",
            flight.telemetry.source,
            len(missing),
            n,
            missing[0] + 1,
        )
    home = flight.telemetry.home
    dets_by_frame = flight.detections.by_frame()
    tracker = _Tracking(config, flight.detections, offline, frames.fps)
    frontend = _Frontend(flight.camera, config.frontend)
    timings = {
        "read_frames": 0.0,
        "vo": 0.0,
        "ground": 0.0,
        "tracking": 0.0,
        "localization": 0.0,
        "write": 0.0,
    }
    load_s = time.perf_counter() - t_start
    track_ids: set[int] = set()
    done = 0
    estimator = None
    written = 0
    status = "running"
    error = None

    def summary() -> dict[str, Any]:
        total = time.perf_counter() - t_start
        return {
            "eyesky_version": __version__,
            "flight": str(Path(flight_dir).resolve()),
            "status": status,
            "error": error,
            "frames_done": done,
            "frames_total": n,
            "frames_written": written,
            "last_frame": written,
            "tracks": len(track_ids),
            "detections": len(flight.detections),
            "telemetry": {
                "source": str(flight.telemetry.source),
                "baro": len(flight.telemetry.baro or ()),
                "attitude": len(flight.telemetry.attitude or ()),
                "gps": len(flight.telemetry.gps or ()),
                "home": None if home is None else list(home.as_tuple()),
                "frames_without_telemetry": len(missing),
            },
            "mode": "offline (batch LM)" if batch else "online",
            "components": {
                "vo": "svo" if frontend.vo is not None else None,
                "ground": "mvs-planes" if frontend.ground_est is not None else None,
                "vo_frames_lost": frontend.lost,
                "tracker": tracker.name,
                "localizer": config.localizer.method,
                "camera": "telemetry" if config.localizer.method == "flat" else "joint",
            },
            "estimator": None
            if estimator is None
            else {
                "recoveries": estimator.stats.recoveries,
                "vo_rejected": estimator.vo_rejected,
                "update_ms_median": float(np.median(estimator.stats.update_s) * 1e3)
                if estimator.stats.update_s
                else None,
                "update_ms_p99": float(np.percentile(estimator.stats.update_s, 99) * 1e3)
                if estimator.stats.update_s
                else None,
            },
            "timings_s": {"load": load_s, **timings, "total": total},
            "fps": {
                "end_to_end": done / total if total > 0 else None,
                **{k: (done / v if v > 0 else None) for k, v in timings.items()},
            },
            "camera": dataclasses.asdict(flight.camera),
            "config": to_dict(config),
        }

    joint = config.localizer.method == "joint"
    batch = joint and offline
    estimator = (
        Estimator(flight.camera, config.estimator, keep_history=False)
        if joint and not offline
        else None
    )
    recorded: list[FrameMeasurements] = []  # offline: the whole flight, solved at the end
    written = 0

    def write(fe: FrameEstimate) -> None:
        nonlocal written
        write_estimate(writer, fe, home)
        if fe.ground:
            ground_latest[:] = list(fe.ground)
        written = fe.frame

    ground_latest: list[GroundPlane] = []
    held: deque[_FrameContext] = deque()  # frames read whose tracks are not final yet

    def localize(ctx: _FrameContext, tracks: Boxes) -> None:
        """A frame whose tracks are final: its measurements, estimate and outputs."""
        k, i, state = ctx.frame, ctx.frame - 1, ctx.state
        t2 = time.perf_counter()
        regions = frontend.regions(ctx.vo_pose, tracks)
        m_k = _measurements(k, float(video_t[i]), tel, i, state, tracks, flight.camera)
        m_k = dataclasses.replace(
            m_k,
            vo=ctx.vo,
            ground=ctx.ground,
            tracks=tuple(
                dataclasses.replace(o, region=int(r))
                for o, r in zip(m_k.tracks, regions, strict=True)
            ),
        )
        writer.measurements(m_k.to_json())
        if batch:
            recorded.append(m_k)
            finals = []
        elif estimator is None:
            world, rng = backproject_flat(
                flight.camera, state, tracks.bottom_centre, config.localizer
            )
            states = tuple(
                ObjectState(
                    int(tracks.id[j]),
                    category_name(tracks.category[j]),
                    world[j],
                    None,
                    np.full(3, np.nan),
                    float(rng[j]),
                    tracks.ltwh[j],
                    float(tracks.score[j]),
                )
                for j in range(len(tracks))
            )
            pose = np.eye(4) if state.valid else None
            if pose is not None:
                pose[:3, :3], pose[:3, 3] = state.world_R_cam, state.world_p_cam
            finals = [FrameEstimate(k, float(video_t[i]), pose, states)]
        else:
            finals = estimator.add_frame(m_k)
        t3 = time.perf_counter()
        for fe in finals:
            write(fe)
        track_ids.update(int(x) for x in tracks.id)
        timings["localization"] += t3 - t2
        timings["write"] += time.perf_counter() - t3

    def release(final: list[tuple[int, Boxes]]) -> None:
        for frame, tracks in final:
            ctx = held.popleft()
            if ctx.frame != frame:  # the tracker's frames are ours, in order
                raise RuntimeError(f"tracker returned frame {frame}, expected {ctx.frame}")
            localize(ctx, tracks)

    with RunWriter(out_dir) as writer:
        writer.ground(ground_json(config, video_t, ground_latest))
        writer.summary(summary())
        try:
            for k in range(1, n + 1):
                i = k - 1
                t0 = time.perf_counter()
                image = frames.read(k)
                t1 = time.perf_counter()
                state = camera_state(tel.attitude[i], tel.baro_alt[i], tel.gps_enu[i, :2], mount)
                vo_rel, vo_pose = frontend.track(image, float(video_t[i]), tel, i, state)
                t_vo = time.perf_counter()
                dets = dets_by_frame.get(k, Boxes.empty())
                # The ground under the detections (tracks may come frames later).
                ground = frontend.ground(image, vo_pose, dets)
                t_gr = time.perf_counter()
                held.append(_FrameContext(k, state, vo_rel, vo_pose, ground))
                final = tracker.step(dets, image)
                t_trk = time.perf_counter()
                timings["read_frames"] += t1 - t0
                timings["vo"] += t_vo - t1
                timings["ground"] += t_gr - t_vo
                timings["tracking"] += t_trk - t_gr
                release(final)
                done = k
                if progress is not None:
                    progress(k, n, {"objects": len(dets)})
                if k % config.output.summary_every == 0:
                    writer.summary(summary())
            release(tracker.finish())
            if estimator is not None:
                t2 = time.perf_counter()
                finals = estimator.finish()
                timings["localization"] += time.perf_counter() - t2
                for fe in finals:
                    write(fe)
            if batch:
                t2 = time.perf_counter()
                logger.info("offline: solving %d frames at once (batch LM)", len(recorded))
                finals = batch_estimate(flight.camera, recorded, config.estimator)
                timings["localization"] += time.perf_counter() - t2
                for fe in finals:
                    write(fe)
            status = "complete"
        except EyeskyError as e:
            status, error = "failed", str(e)
            raise
        except KeyboardInterrupt:
            status, error = "interrupted", "interrupted by the user"
            if batch:
                error += "; its measurements are kept: `eyesky reoptimize` solves them"
            raise
        finally:
            if status != "complete" and held:
                try:  # the frames read before the failure: their tracks, as they stand
                    release(tracker.finish())
                except Exception:  # noqa: BLE001 - never lose the error that stopped us
                    logger.exception("could not finish the frames held by the tracker")
            if estimator is not None and status != "complete":
                try:  # what the window holds is estimated already: keep it
                    for fe in estimator.finish():
                        write(fe)
                except Exception:  # noqa: BLE001 - never lose the error that stopped us
                    logger.exception("could not flush the estimator window")
            if batch and status == "failed" and recorded:
                try:  # the frames before the failure are measured: solve them
                    for fe in batch_estimate(flight.camera, recorded, config.estimator):
                        write(fe)
                except Exception:  # noqa: BLE001 - never lose the error that stopped us
                    logger.exception("could not solve the frames recorded before the failure")
            writer.ground(ground_json(config, video_t, ground_latest))
            writer.summary(summary())
    total = time.perf_counter() - t_start
    return RunResult(
        Path(out_dir), done, n, len(track_ids), {"load": load_s, **timings, "total": total}
    )


@dataclass(frozen=True)
class _FrameContext:
    """What a frame measured before its tracks are final."""

    frame: int
    state: CameraState
    vo: RelativePose | None
    vo_pose: np.ndarray | None
    ground: tuple[GroundObservation, ...]


class _Tracking:
    """The tracker as the pipeline drives it: ``step(detections, image)`` returns the frames
    whose tracks became final, as ``[(frame, tracks)]`` in frame order, ``finish()`` the rest.

    ``iou``: every frame at once.  ``tnt`` online: frame k - ``tnt.lag`` at frame k (TNT
    clusters a sliding window; its boxes are never revised).  ``tnt`` offline: the whole
    flight clustered at once before the first frame (no images: geometry cues only).
    """

    def __init__(
        self, config: PipelineConfig, detections: Boxes, offline: bool, fps: float
    ) -> None:
        self.name = config.tracker.method
        self._k = 0
        self._iou = None
        self._tnt = None
        self._done: dict[int, Boxes] | None = None
        if self.name == "iou":
            self._iou = IouTracker(config.tracker)
            return
        cfg = dataclasses.replace(config.tnt, fps=fps)
        if offline:
            from eyesky.tracking.tnt import tnt_track

            self.name = "tnt-offline"
            self._done = tnt_track(detections, None, cfg).by_frame()
        else:
            from eyesky.tracking.tnt import TntTracker

            self._tnt = TntTracker(cfg)

    def step(self, dets: Boxes, image: np.ndarray | None) -> list[tuple[int, Boxes]]:
        self._k += 1
        if self._iou is not None:
            return [(self._k, self._iou.update(dets))]
        if self._done is not None:
            return [(self._k, self._done.get(self._k, Boxes.empty()))]
        assert self._tnt is not None
        out = self._tnt.update(dets, image)
        e = self._k - self._tnt.config.lag
        return [(e, out)] if e >= 1 else []

    def finish(self) -> list[tuple[int, Boxes]]:
        if self._tnt is None:
            return []
        start = max(1, self._k - self._tnt.config.lag + 1)
        rest = self._tnt.flush().by_frame()
        return [(j, rest.get(j, Boxes.empty())) for j in range(start, self._k + 1)]


class _Frontend:
    """VO and ground planes from the images (``frontend.vo`` / ``frontend.ground``).

    The VO's own world has ENU axes from the first attitude and its origin under the camera;
    it is moved onto the telemetry's ENU (by the GPS position where VO starts) so the ground
    cells (regions) are the world's.
    """

    def __init__(self, camera: Camera, config: FrontendConfig) -> None:
        self.vo = None
        self.ground_est = None
        self.lost = 0
        self._offset: np.ndarray | None = None
        if config.vo:
            from eyesky.frontend.vo import VisualOdometry, VoConfig

            self.vo = VisualOdometry(
                camera, dataclasses.replace(VoConfig(), max_features=config.vo_max_features)
            )
            if config.ground:
                from eyesky.frontend.ground import GroundConfig, GroundEstimator

                self.ground_est = GroundEstimator(
                    camera,
                    dataclasses.replace(
                        GroundConfig(), every=config.ground_every, window=config.ground_window
                    ),
                )

    def track(
        self, image: np.ndarray, t: float, tel: _TelemetryAtFrames, i: int, state: CameraState
    ) -> tuple[RelativePose | None, np.ndarray | None]:
        """This frame's VO: (relative pose from the previous frame, world_T_cam in ENU)."""
        if self.vo is None:
            return None, None
        baro = float(tel.baro_alt[i]) if np.isfinite(tel.baro_alt[i]) else None
        vf = self.vo.track(image, t, state.world_R_cam if state.valid else None, baro)
        if vf.status == "lost":
            self.lost += 1
        pose = vf.world_T_cam
        if pose is None:
            return vf.relative, None
        if self._offset is None:
            gps = tel.gps_enu[i]
            xy = gps[:2] if np.all(np.isfinite(gps[:2])) else np.zeros(2)
            self._offset = np.r_[xy - pose[:2, 3], 0.0]
        pose = pose.copy()
        pose[:3, 3] += self._offset
        return vf.relative, pose

    def ground(
        self, image: np.ndarray, world_T_cam: np.ndarray | None, boxes: Boxes
    ) -> tuple[GroundObservation, ...]:
        """Ground-plane observations under ``boxes`` (every ``ground_every`` frames)."""
        if self.ground_est is None:
            return ()
        return self.ground_est.observe(image, world_T_cam, boxes)[0]

    def regions(self, world_T_cam: np.ndarray | None, boxes: Boxes) -> np.ndarray:
        """The ground region (cell) under each box; 0 (the take-off ground) without a pose."""
        if self.ground_est is None or world_T_cam is None or len(boxes) == 0:
            return np.zeros(len(boxes), np.int64)
        return np.asarray(self.ground_est.regions(world_T_cam, boxes), np.int64)


def write_estimate(writer: RunWriter, fe: FrameEstimate, home: GeoPoint | None) -> None:
    """Append one finalised frame to a run folder (tracks.txt, objects.csv, camera.tum)."""
    objs = fe.objects
    world = np.array([o.world_p for o in objs]).reshape(-1, 3)
    boxes = Boxes.from_arrays(
        frame=np.full(len(objs), fe.frame),
        ltwh=np.array([o.ltwh for o in objs]).reshape(-1, 4),
        id=[o.id for o in objs],
        score=[o.score for o in objs],
        category=[CATEGORY_IDS.get(o.category, -1) for o in objs],
        world=world,
    )
    geo = enu_to_geodetic(world, home.as_tuple()) if home is not None and len(world) else None
    rows = [
        ObjectEstimate(
            frame=fe.frame,
            time=fe.time,
            id=o.id,
            category=o.category,
            world_p_obj=o.world_p,
            sigma=np.sqrt(np.diag(o.covariance))
            if o.covariance is not None
            else np.full(3, np.nan),
            range_m=o.range_m,
            geodetic=None if geo is None else tuple(geo[j]),
        )
        for j, o in enumerate(objs)
        if np.all(np.isfinite(o.world_p))
    ]
    cam = None
    if fe.world_T_cam is not None:
        q = Trajectory.from_matrices(
            [fe.time], fe.world_T_cam[None, :3, :3], fe.world_T_cam[None, :3, 3]
        )
        cam = (fe.time, fe.world_T_cam[:3, 3], q.world_q_cam[0])
    writer.frame(boxes, rows, cam, None)


def _measurements(
    k: int,
    t: float,
    tel: _TelemetryAtFrames,
    i: int,
    state: CameraState,
    tracks: Boxes,
    camera: Camera,
) -> FrameMeasurements:
    """One frame's measurements for the estimator (and for ``measurements.jsonl``)."""
    att_ok = bool(np.all(np.isfinite(tel.attitude[i])))
    uv = camera.undistort_points(tracks.bottom_centre)
    return FrameMeasurements(
        frame=k,
        time=t,
        world_R_cam=state.world_R_cam if att_ok else None,
        baro_alt=float(tel.baro_alt[i]) if np.isfinite(tel.baro_alt[i]) else None,
        gps_enu=tel.gps_enu[i].copy() if np.all(np.isfinite(tel.gps_enu[i])) else None,
        tracks=tuple(
            TrackObservation(
                int(tracks.id[j]),
                category_name(tracks.category[j]),
                uv[j],
                tracks.ltwh[j].copy(),
                float(tracks.score[j]),
            )
            for j in range(len(tracks))
        ),
    )


def ground_json(
    config: PipelineConfig, video_t: np.ndarray, planes: list[GroundPlane]
) -> dict[str, Any]:
    t0 = float(video_t[0]) if len(video_t) else 0.0
    t1 = float(video_t[-1]) if len(video_t) else 0.0
    if config.localizer.method == "flat" or not planes:
        return {
            "model": "flat",
            "planes": [
                {
                    "region": 0,
                    "t_start": t0,
                    "t_end": t1,
                    "normal": [0.0, 0.0, 1.0],
                    "height": config.localizer.ground_height,
                    "point": [0.0, 0.0, config.localizer.ground_height],
                    "covariance": None,
                }
            ],
        }
    return {
        "model": "local_planes",
        "planes": [
            {
                "region": p.region,
                "t_start": t0,
                "t_end": t1,
                "normal": p.world_n.tolist(),
                "point": p.world_point.tolist(),
                "height": float(p.world_point[2]),
                "covariance": None if p.covariance is None else p.covariance.tolist(),
                "covariance_axes": ["tilt_east_rad", "tilt_north_rad", "height_m"],
            }
            for p in planes
        ],
    }
