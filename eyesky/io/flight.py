"""``flight.yaml`` (FORMATS.md "A flight"): the manifest, validated into frozen dataclasses."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from eyesky.config import from_dict, load_yaml
from eyesky.errors import FlightError
from eyesky.records import Boxes, Camera, Flight

logger = logging.getLogger(__name__)

MANIFEST = "flight.yaml"


@dataclass(frozen=True)
class DetectionsSpec:
    path: str
    format: Literal["mot", "visdrone"] = "mot"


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
    """Camera mount [deg]: ``gimbal`` (earth-stabilised) or ``fixed`` (rigid on the body)."""

    mode: Literal["gimbal", "fixed"] = "gimbal"
    roll_deg: float = 0.0
    pitch_deg: float = -45.0
    yaw_deg: float = 0.0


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
    detections: DetectionsSpec
    fps: float | None = None
    camera: CameraSpec = field(default_factory=CameraSpec)
    mount: MountSpec = field(default_factory=MountSpec)
    baro: BaroSpec = field(default_factory=BaroSpec)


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
    if m.camera.hfov_deg is not None and not 1.0 < m.camera.hfov_deg < 179.0:
        raise FlightError(
            path, f"key 'camera.hfov_deg': expected (1, 179), got {m.camera.hfov_deg}"
        )
    return m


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


def load_flight(flight_dir: str | Path, allow_empty_detections: bool = True) -> Flight:
    """Load a flight folder: manifest, camera, telemetry and detections (frames stay lazy).

    Open the frames with :func:`eyesky.io.video.open_frames`.
    """
    from eyesky.io.detections import read_detections
    from eyesky.io.telemetry import load_telemetry
    from eyesky.io.video import open_frames

    root = Path(flight_dir)
    m = load_manifest(root)
    frames = open_frames(root / m.video, fps=m.fps)
    camera = camera_for(m, frames.width, frames.height, root / MANIFEST)
    ref = m.baro.reference
    telemetry = load_telemetry(root / m.telemetry, baro_reference=ref)
    det_path = root / m.detections.path
    detections: Boxes = read_detections(
        det_path, m.detections.format, allow_empty=allow_empty_detections
    )
    if len(detections) and detections.frame.max() > len(frames):
        logger.warning(
            "%s: detections reach frame %d but the video has %d frames",
            det_path,
            detections.frame.max(),
            len(frames),
        )
    return Flight(root=root, manifest=m, camera=camera, telemetry=telemetry, detections=detections)
