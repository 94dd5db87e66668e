"""``flight.yaml`` (FORMATS.md "A flight"): the manifest, validated into frozen dataclasses."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from eyesky.config import from_dict, load_yaml
from eyesky.errors import FlightError
from eyesky.frames import world_R_cam
from eyesky.io.checks import (
    InputWarnings,
    boxes_off_image,
    check_log_overlap,
    detections_beyond_video,
    no_attitude,
)
from eyesky.records import (
    Array,
    Boxes,
    Camera,
    CameraState,
    Mount,
    SensorFault,
    Telemetry,
    TimeSeries,
    VelocityFix,
)

logger = logging.getLogger(__name__)

MANIFEST = "flight.yaml"


DetectionFormat = Literal["mot", "visdrone", "yolo", "coco", "supervision"]


@dataclass(frozen=True)
class DetectionsSpec:
    """The detection file: ``path`` (a file, or the folder of YOLO labels) and ``format``;
    ``classes``: how a ``yolo``/``coco``/``supervision`` file's classes map to eyesky's
    (``coco``, ``visdrone``, ``none`` or a class names file relative to the flight folder;
    default: the file's own names, else ``coco``; :mod:`eyesky.io.classes`)."""

    path: str
    format: DetectionFormat = "mot"
    classes: str | None = None

    def classes_at(self, root: Path) -> str | Path | None:
        """``classes`` with a names file resolved against the flight folder ``root``."""
        if self.classes is None or self.classes in CLASS_TABLES:
            return self.classes
        return root / self.classes


#: The built-in class tables ``detections.classes`` may name (else it is a names file).
CLASS_TABLES = ("coco", "visdrone", "none")


@dataclass(frozen=True)
class DetectorSpec:
    """The detector ``eyesky run`` runs where the flight has no detection file: ``weights``, a
    RetinaNet weights file (``.pt``) or an ONNX model (``.onnx``), relative to the flight
    folder, or ``small``: the weights shipped with eyesky."""

    weights: str


@dataclass(frozen=True)
class CameraSpec:
    """Intrinsics as given; missing values are filled by :meth:`Manifest.camera_for`."""

    width: int | None = None
    height: int | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    hfov_deg: float | None = None
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MountSpec:
    """Camera mount [deg]: ``gimbal`` (earth-stabilised) or ``fixed`` (rigid on the body).

    ``from_log``: where the log records the gimbal's angles (``MOUNT_STATUS``,
    ``GIMBAL_DEVICE_ATTITUDE_STATUS``, dataflash ``MNT``/``GIMB``), use them at each frame
    they cover instead of these angles (which stay for the frames they do not cover)."""

    mode: Literal["gimbal", "fixed"] = "gimbal"
    roll_deg: float = 0.0
    pitch_deg: float = -45.0
    yaw_deg: float = 0.0
    from_log: bool = True


@dataclass(frozen=True)
class BaroSpec:
    """``reference``: "first" (first pressure sample is z = 0) or a reference pressure [hPa]."""

    reference: Literal["first"] | float = "first"


@dataclass(frozen=True)
class Manifest:
    """A validated ``flight.yaml``; paths are resolved against the flight folder."""

    video: str
    telemetry: str
    first_frame_time: float
    detections: DetectionsSpec | None = None
    fps: float | None = None
    camera: CameraSpec = field(default_factory=CameraSpec)
    mount: MountSpec = field(default_factory=MountSpec)
    baro: BaroSpec = field(default_factory=BaroSpec)
    detector: DetectorSpec | None = None
    #: ``camera_trigger``: where the log's CAMERA_TRIGGER stamps place frame 1 off
    #: ``first_frame_time`` (one per frame, steady), the frames are put where they say
    #: (:func:`eyesky.io.sensor_checks.clock_offset`); ``manifest``: ``first_frame_time`` as given.
    clock_sync: Literal["camera_trigger", "manifest"] = "camera_trigger"

    def detections_path(self, root: Path) -> Path | None:
        """The detection file, None where the manifest names none."""
        return None if self.detections is None else root / self.detections.path

    def needs_detector(self, root: Path) -> bool:
        """Whether the flight has no detection file but names a detector to make one."""
        p = self.detections_path(root)
        return self.detector is not None and (p is None or not p.is_file())


@dataclass(frozen=True)
class Flight:
    """A loaded flight folder (see :func:`load_flight`).  ``warnings``: the odd-but-valid
    inputs met while loading it (counted in ``summary.json``).

    ``faults``: the sensor faults its log and detections show (:mod:`eyesky.io.sensor_checks`);
    ``masked``: per kind of the log ("baro", "attitude", "gps"), stretches of the log's clock
    [s] whose samples :func:`frame_telemetry` does not use (dropouts, steps, jumps).
    ``clock_correction_s``: what frame 1's log time was moved by from the manifest's
    ``first_frame_time`` (the camera triggers', ``clock_sync``; 0: none): :attr:`first_frame_time`.
    """

    root: Path
    manifest: Manifest
    camera: Camera
    telemetry: Telemetry
    detections: Boxes
    warnings: InputWarnings = field(default_factory=InputWarnings)
    faults: tuple[SensorFault, ...] = ()
    masked: dict[str, tuple[tuple[float, float], ...]] = field(default_factory=dict)
    clock_correction_s: float = 0.0

    @property
    def first_frame_time(self) -> float:
        """Frame 1's time on the log's clock [s], corrected (``clock_correction_s``)."""
        return self.manifest.first_frame_time + self.clock_correction_s


# Telemetry-free defaults a user is most likely to omit: hfov of a typical drone camera.
DEFAULT_HFOV_DEG = 84.0


def load_manifest(flight_dir: str | Path) -> Manifest:
    """Read and validate ``FLIGHT/flight.yaml``."""
    root = Path(flight_dir)
    if not root.exists():
        raise FlightError(root, "flight folder not found")
    if not root.is_dir():
        raise FlightError(root, "not a folder (a flight is a folder holding flight.yaml)")
    path = root / MANIFEST
    if not path.is_file():
        raise FlightError(path, "manifest not found (every flight folder needs a flight.yaml)")
    m = from_dict(Manifest, load_yaml(path), path)
    if m.fps is not None and not (m.fps > 0 and math.isfinite(m.fps)):
        raise FlightError(path, f"key 'fps': expected a positive number, got {m.fps}")
    if not math.isfinite(m.first_frame_time):
        raise FlightError(path, "key 'first_frame_time': expected a finite number")
    for name in ("width", "height"):
        v = getattr(m.camera, name)
        if v is not None and v <= 0:
            raise FlightError(path, f"key 'camera.{name}': expected a positive integer, got {v}")
    d = m.detections
    if d is not None and d.classes is not None and d.format in ("mot", "visdrone"):
        raise FlightError(
            path,
            f"key 'detections.classes': {d.format} files carry VisDrone category ids (or none); "
            "classes is for yolo, coco and supervision detections",
        )
    if m.detector is not None and not m.detector.weights.strip():
        raise FlightError(path, "key 'detector.weights': expected a file path or 'small'")
    if m.camera.hfov_deg is not None and not 1.0 < m.camera.hfov_deg < 179.0:
        raise FlightError(
            path, f"key 'camera.hfov_deg': expected (1, 179), got {m.camera.hfov_deg}"
        )
    _check_camera(m.camera, path)
    _check_mount(m.mount, path)
    ref = m.baro.reference
    if not isinstance(ref, str) and not (BARO_REFERENCE_HPA[0] <= ref <= BARO_REFERENCE_HPA[1]):
        lo, hi = BARO_REFERENCE_HPA
        raise FlightError(
            path,
            f"key 'baro.reference': expected 'first' or a pressure in hPa ({lo:g} to {hi:g}), "
            f"got {ref}",
        )
    return m


#: A reference pressure [hPa] outside this is a mistake (Pa given for hPa, a sign lost): the
#: lowest sea-level pressure on record is 870 hPa, the air at 10 km about 265 hPa.
BARO_REFERENCE_HPA = (100.0, 1200.0)
#: Mount angles beyond a full turn are a typo (720 for 72, radians given as degrees x 57).
MAX_MOUNT_DEG = 360.0


def _check_camera(c: CameraSpec, path: Path) -> None:
    for name in ("fx", "fy"):
        v = getattr(c, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise FlightError(path, f"key 'camera.{name}': expected a positive number, got {v}")
    for name in ("cx", "cy"):
        v = getattr(c, name)
        if v is not None and not math.isfinite(v):
            raise FlightError(path, f"key 'camera.{name}': expected a finite number, got {v}")
    if c.fy is not None and c.fx is None:
        raise FlightError(path, "key 'camera.fy': given without fx (give fx, or hfov_deg alone)")
    for i, v in enumerate(c.distortion):
        if not math.isfinite(v):
            raise FlightError(
                path, f"key 'camera.distortion[{i}]': expected a finite number, got {v}"
            )


def _check_mount(mount: MountSpec, path: Path) -> None:
    for name in ("roll_deg", "pitch_deg", "yaw_deg"):
        v = getattr(mount, name)
        if not (math.isfinite(v) and abs(v) <= MAX_MOUNT_DEG):
            raise FlightError(
                path,
                f"key 'mount.{name}': expected degrees in [-{MAX_MOUNT_DEG:g}, "
                f"{MAX_MOUNT_DEG:g}], got {v}",
            )
    # Ry(pitch) about the body's right axis (FRD, eyesky.frames): pitch < 0 tilts the optical
    # axis down (-90: straight down), pitch > 0 up, above the horizon, where no ground is.
    p = (mount.pitch_deg + 180.0) % 360.0 - 180.0
    if p > 0.0:
        logger.warning(
            "%s: mount.pitch_deg %g looks above the horizon (negative is down, -90 straight "
            "down): no ground will be seen",
            path,
            mount.pitch_deg,
        )


def camera_for(m: Manifest, width: int, height: int, where: str | Path) -> Camera:
    """Full intrinsics from the manifest, with the image size the video actually has."""
    c = m.camera
    if (c.width is not None and c.width != width) or (c.height is not None and c.height != height):
        raise FlightError(
            where,
            f"camera is {c.width}x{c.height} in flight.yaml but the video is {width}x{height}",
        )
    if c.fx is None:
        hfov = c.hfov_deg if c.hfov_deg is not None else DEFAULT_HFOV_DEG
        if c.hfov_deg is None:
            logger.warning("%s: no fx or hfov_deg given; assuming hfov %.0f°", where, hfov)
        base = Camera.from_hfov(width, height, hfov)
        fx = fy = base.fx
    else:
        fx = c.fx
        fy = c.fy if c.fy is not None else c.fx
    cx = c.cx if c.cx is not None else (width - 1) / 2.0
    cy = c.cy if c.cy is not None else (height - 1) / 2.0
    dist = tuple(c.distortion)
    if len(dist) not in (4, 5, 8):
        raise FlightError(
            where, f"key 'camera.distortion': expected 4, 5 or 8 numbers, got {len(dist)}"
        )
    return Camera(width, height, float(fx), float(fy), float(cx), float(cy), dist)


def load_flight(
    flight_dir: str | Path,
    allow_empty_detections: bool = True,
    detections: Boxes | None = None,
) -> Flight:
    """Load a flight folder: manifest, camera, telemetry and detections (frames stay lazy).

    ``detections``: use these instead of the manifest's file (a detector's, made by
    :func:`eyesky.pipeline.run_flight` where the flight has none).  Open the frames with
    :func:`eyesky.io.video.open_frames`.
    """
    from eyesky.io.detections import read_detection_file
    from eyesky.io.sensor_checks import check_flight
    from eyesky.io.telemetry import load_telemetry
    from eyesky.io.video import open_frames

    root = Path(flight_dir)
    m = load_manifest(root)
    frames = open_frames(root / m.video, fps=m.fps)
    camera = camera_for(m, frames.width, frames.height, root / MANIFEST)
    ref = m.baro.reference
    telemetry = load_telemetry(root / m.telemetry, baro_reference=ref)
    correction = clock_correction(telemetry, m, len(frames), frames.fps)
    # the video against the log before anything is run: no overlap is an error here
    log_times = m.first_frame_time + correction + np.arange(len(frames)) / frames.fps
    overlap = check_log_overlap(
        telemetry, log_times, root / m.video, root / m.telemetry, root / MANIFEST
    )
    duplicates = 0
    if detections is not None:  # made by a detector for this run
        det_path: Path = root / MANIFEST
    elif m.detections is None:
        raise FlightError(
            root / MANIFEST,
            "names no detections: add 'detections: {path: ..., format: ...}', or "
            "'detector: {weights: ...}' to run a detector (eyesky run --detector W does too)",
        )
    else:
        det_path = root / m.detections.path
        if m.detector is not None and not det_path.is_file():
            raise FlightError(
                det_path,
                "detection file not found (flight.yaml names a detector: eyesky run runs it)",
            )
        read = read_detection_file(
            det_path,
            m.detections.format,
            allow_empty=allow_empty_detections,
            image_size=(camera.width, camera.height),
            frame_names=frame_names_of(frames),
            classes=m.detections.classes_at(root),
        )
        detections, duplicates = read.boxes, read.duplicates
    warnings = InputWarnings(
        duplicate_detections=duplicates,
        detections_off_image=boxes_off_image(detections, camera.width, camera.height, det_path),
        detections_beyond_video=detections_beyond_video(detections, len(frames), det_path),
        frames_outside_log=len(overlap.outside),
        no_attitude=no_attitude(telemetry, root / m.telemetry),
    )
    check = check_flight(
        telemetry, detections, m.first_frame_time, len(frames), frames.fps, correction
    )
    return Flight(
        root, m, camera, telemetry, detections, warnings, check.faults, check.masked, correction
    )


def clock_correction(telemetry: Telemetry, m: Manifest, n_frames: int, fps: float) -> float:
    """What frame 1's log time is moved by [s]: the camera triggers' offset from
    ``first_frame_time`` where they measure one beyond the tolerance (and within the largest
    correction, ``sensor_checks.CLOCK_MAX_CORRECTION_S``) and ``clock_sync`` is
    ``camera_trigger``, else 0."""
    from eyesky.io.sensor_checks import CLOCK_MAX_CORRECTION_S, CLOCK_TOLERANCE_S, clock_offset

    if m.clock_sync != "camera_trigger":
        return 0.0
    offset = clock_offset(telemetry.camera_triggers, m.first_frame_time, n_frames, fps)
    if offset is None or not CLOCK_TOLERANCE_S < abs(offset) <= CLOCK_MAX_CORRECTION_S:
        return 0.0
    return offset


def frame_names_of(frames: object) -> dict[str, int] | None:
    """Image name (no suffix) -> frame number for a folder of images; None for a video."""
    from eyesky.io.video import ImageFolder

    if not isinstance(frames, ImageFolder):
        return None
    return {p.stem: k for k, p in enumerate(frames.files, start=1)}


# --- telemetry at the video's frames: what every stage reads per frame ----------------------


def mount_of(m: Manifest) -> Mount:
    """The manifest's camera mount in radians."""
    return Mount(
        m.mount.mode,
        math.radians(m.mount.roll_deg),
        math.radians(m.mount.pitch_deg),
        math.radians(m.mount.yaw_deg),
    )


def camera_state(
    attitude: Array | None, baro_alt: float | None, gps_en: Array | None, mount: Mount
) -> CameraState:
    """Camera pose from one telemetry sample.

    ``attitude``: (3,) roll, pitch, yaw [rad] or None/NaN.  ``baro_alt``: height above the
    barometer zero [m].  ``gps_en``: (2,) east, north [m] (None without GPS: the camera stays
    above the origin, FORMATS.md).
    """
    valid = True
    if attitude is None or not np.all(np.isfinite(attitude)):
        valid = False
        attitude = np.zeros(3)
    R = world_R_cam(*attitude, mount.roll, mount.pitch, mount.yaw, mount.mode)
    if baro_alt is None or not math.isfinite(baro_alt):
        valid = False
        baro_alt = math.nan
    en = np.zeros(2) if gps_en is None or not np.all(np.isfinite(gps_en)) else np.asarray(gps_en)
    return CameraState(R, np.array([en[0], en[1], baro_alt]), valid)


@dataclass(frozen=True)
class FrameTelemetry:
    """A flight's telemetry interpolated at each video frame (vectorised once, read per frame).

    Frame ``k`` (1-based) is row ``k - 1``.  ``times``: (N,) video time [s] (the log time is
    ``first_frame_time + times``); ``attitude``: (N, 3) roll, pitch, yaw [rad]; ``baro_alt``:
    (N,) [m]; ``gps_enu``: (N, 3) [m]; NaN where the log has no sample.  ``gps_velocity``:
    per row, the GPS velocity fixes since the previous frame (each fix once; empty: none).
    ``mount``: the manifest's mount; ``gimbal``: (N, 3) the log's gimbal angles at each frame
    (roll, pitch, yaw relative to the heading [rad], mount mode ``gimbal``), NaN where the
    log has none (there ``mount``), or None: the mount alone.
    """

    times: Array
    attitude: Array
    baro_alt: Array
    gps_enu: Array
    mount: Mount
    gps_velocity: tuple[tuple[VelocityFix, ...], ...] = ()
    gimbal: Array | None = None

    def __len__(self) -> int:
        return len(self.times)

    def mount_at(self, i: int) -> Mount:
        """The camera mount at row ``i``: the log's gimbal angles there, else the manifest's."""
        if self.gimbal is not None and np.all(np.isfinite(self.gimbal[i])):
            roll, pitch, yaw = (float(v) for v in self.gimbal[i])
            return Mount("gimbal", roll, pitch, yaw)
        return self.mount

    def state(self, i: int) -> CameraState:
        """The camera pose from telemetry at row ``i`` (frame ``i + 1``)."""
        return camera_state(
            self.attitude[i], self.baro_alt[i], self.gps_enu[i, :2], self.mount_at(i)
        )

    @property
    def missing(self) -> np.ndarray:
        """Rows (0-based) without a barometer or attitude sample: no 3D there."""
        return np.flatnonzero(
            ~np.isfinite(self.baro_alt) | ~np.all(np.isfinite(self.attitude), axis=1)
        )


def velocity_fixes_at_frames(
    gps_velocity: TimeSeries | None, log_times: Array
) -> tuple[tuple[VelocityFix, ...], ...]:
    """Each GPS velocity fix given to one frame only: the first whose log time is at or after
    the fix (fixes before the first frame or after the last are dropped).

    ``log_times``: (N,) the frames' times on the log's clock [s], increasing; video time is
    log time minus ``log_times[0]``.  Returns N tuples of fixes, in time order.
    """
    if gps_velocity is None or not len(gps_velocity) or not len(log_times):
        return ((),) * len(log_times)
    out: list[list[VelocityFix]] = [[] for _ in range(len(log_times))]
    cols = [gps_velocity.columns.index(c) for c in ("east", "north", "up")]
    t0 = float(log_times[0])
    idx = np.searchsorted(np.asarray(log_times, float), gps_velocity.t, side="left")
    for j in np.flatnonzero((gps_velocity.t >= t0) & (idx < len(log_times))):
        v = gps_velocity.values[j, cols]
        out[int(idx[j])].append(VelocityFix(float(gps_velocity.t[j]) - t0, v.copy()))
    return tuple(tuple(x) for x in out)


def frame_telemetry(flight: Flight, n_frames: int, fps: float) -> FrameTelemetry:
    """Telemetry at the first ``n_frames`` frames of ``flight`` (video at ``fps``; frame 1 at
    ``flight.first_frame_time``, clock-corrected); NaN at the frames inside a kind's
    ``flight.masked`` stretches (no sample there)."""
    times = np.arange(n_frames) / fps
    log_t = flight.first_frame_time + times
    tel = flight.telemetry
    n = n_frames
    att = tel.attitude.at(log_t) if tel.attitude is not None else np.full((n, 3), np.nan)
    if tel.baro is not None:
        baro = tel.baro.at(log_t)[:, tel.baro.columns.index("alt")]
    else:
        baro = np.full(n, np.nan)
    if tel.gps is not None and len(tel.gps) > 1:
        idx = [tel.gps.columns.index(c) for c in ("east", "north", "up")]
        gps = tel.gps.at(log_t)[:, idx]
    else:
        gps = np.full((n, 3), np.nan)
    for kind, values in (("attitude", att), ("baro", baro), ("gps", gps)):
        for t0, t1 in flight.masked.get(kind, ()):
            values[(log_t > t0) & (log_t < t1)] = np.nan
    vel = velocity_fixes_at_frames(tel.gps_velocity, log_t)
    gimbal = None
    if tel.gimbal is not None and flight.manifest.mount.from_log:
        gimbal = gimbal_at(tel.gimbal, log_t)
    return FrameTelemetry(times, att, baro, gps, mount_of(flight.manifest), vel, gimbal)


#: Frames between two gimbal samples further apart than this [s] take the manifest's mount:
#: a gimbal moves faster than a straight line over such a gap would say (a log dropout).
GIMBAL_MAX_GAP_S = 2.0


def gimbal_at(gimbal: TimeSeries, log_t: Array) -> Array:
    """The gimbal's angles at the times ``log_t`` (M,) [s, the log's clock]: (M, 3)
    interpolated, NaN outside its samples and inside gaps over :data:`GIMBAL_MAX_GAP_S`."""
    out = gimbal.at(log_t)
    t = gimbal.t
    if len(t) > 1:
        k = np.clip(np.searchsorted(t, log_t), 1, len(t) - 1)
        # absolute tolerance only: unix times are 1.7e9 s, where any relative one is seconds
        exact = (np.abs(t[k] - log_t) < 1e-6) | (np.abs(t[k - 1] - log_t) < 1e-6)
        out[(t[k] - t[k - 1] > GIMBAL_MAX_GAP_S) & ~exact] = np.nan
    return out
