"""``eyesky import``: a flight folder (FORMATS.md "A flight") from a video and a foreign log.

- ``dji``: a DJI SRT subtitle file (:mod:`.dji_srt`) -> ``telemetry.tlog``;
- ``ulog``: a PX4 ULog (:mod:`.ulog`) -> ``telemetry.tlog``;
- ``tlog`` / ``bin``: a MAVLink .tlog or ArduPilot dataflash .bin, copied as it is.

The video (or image folder) is copied (or linked), detections are checked and copied,
intrinsics come from a calibration file (:mod:`.intrinsics`) or a field of view, and the
folder is loaded back with :func:`eyesky.io.flight.load_flight` before returning, so what
is written is a flight eyesky reads.

Frame sync (``first_frame_time``, the log time of frame 1): DJI: the SRT's own video times;
the others: ``first_frame_time`` given on the log's own clock (ULog and .bin: seconds since
boot; .tlog: unix seconds), else the first camera trigger in the log (``CAMERA_TRIGGER``,
dataflash ``CAM``, ULog ``camera_capture``) is frame 1.
"""

from __future__ import annotations

import datetime as dt
import logging
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import yaml

from eyesky.errors import EyeskyError, FlightError, TelemetryError
from eyesky.io.flight import CLASS_TABLES, DetectionFormat
from eyesky.io.importers.dji_srt import SrtTrack, read_srt
from eyesky.io.importers.intrinsics import Intrinsics, read_intrinsics
from eyesky.io.importers.samples import LogSamples, write_tlog
from eyesky.io.telemetry import pressure_at_altitude
from eyesky.records import GeoPoint

logger = logging.getLogger(__name__)

__all__ = [
    "DJI_BARO_REFERENCE_HPA",
    "ImportKind",
    "ImportOptions",
    "ImportResult",
    "Intrinsics",
    "dji_samples",
    "import_flight",
    "read_intrinsics",
    "read_srt",
]

ImportKind = Literal["dji", "ulog", "tlog", "bin"]
#: The reference pressure a DJI import's barometer is written against [hPa]: the SRT's
#: height above take-off becomes a pressure at this reference, and flight.yaml's
#: ``baro.reference`` gives it back, so z = the SRT's height.
DJI_BARO_REFERENCE_HPA = 1013.25


@dataclass(frozen=True)
class ImportOptions:
    """What ``eyesky import`` takes besides the video and the log.

    - ``detections``, ``detections_format``: a detection file (or YOLO label folder) to
      check and copy (else an empty MOT file); ``detections_classes``: its class table
      (``coco``, ``visdrone``, ``none`` or a names file, copied too; see
      :mod:`eyesky.io.classes`);
    - ``intrinsics``: an OpenCV / ROS / COLMAP calibration file; else ``hfov_deg``;
    - ``fps``: the frame rate of an image folder;
    - ``first_frame_time``: log time of frame 1 on the log's own clock [s] (not for dji);
    - ``mount_mode``, ``mount_pitch_deg``, ``mount_yaw_deg``, ``mount_roll_deg``: the
      camera mount where the log does not give the camera's angles [deg];
    - ``ground_alt``: MSL altitude of the take-off ground [m] for a DJI SRT that gives
      absolute altitude only, or none (then heights are above take-off);
    - ``link``: symlink the video instead of copying it; ``force``: replace a flight in out.
    """

    detections: Path | None = None
    detections_format: DetectionFormat = "mot"
    detections_classes: str | None = None
    intrinsics: Path | None = None
    hfov_deg: float | None = None
    fps: float | None = None
    first_frame_time: float | None = None
    mount_mode: Literal["gimbal", "fixed"] = "gimbal"
    mount_pitch_deg: float = -90.0
    mount_yaw_deg: float = 0.0
    mount_roll_deg: float = 0.0
    ground_alt: float | None = None
    link: bool = False
    force: bool = False


@dataclass(frozen=True)
class ImportResult:
    """What was written: the flight folder, its frame count, how frame 1 was synchronised."""

    flight: Path
    frames: int
    fps: float
    first_frame_time: float
    sync: str
    notes: tuple[str, ...] = field(default_factory=tuple)


# --- DJI -----------------------------------------------------------------------------------


def dji_samples(
    track: SrtTrack, ground_alt: float | None = None
) -> tuple[LogSamples, float, list[str]]:
    """A DJI SRT's blocks as log samples on the unix clock of its wall-clock times.

    Returns (samples, the log time of video time 0 [s], notes).  The drone's clock has no
    zone; it is taken as UTC (exports' UTC is off by the drone's zone offset).  Heights:
    the height above take-off becomes the barometer (at ``DJI_BARO_REFERENCE_HPA``); the
    GPS altitude is the SRT's absolute altitude, else take-off altitude + height.  The
    attitude written is the gimbal's absolute angles (G.PRY) where the SRT gives them
    (flight.yaml then says ``mount: fixed`` with zero angles), else the aircraft's (F.PRY).
    """
    notes: list[str] = []
    b = track.blocks
    t = track.t
    w0 = b[0].wall
    base = (w0.replace(tzinfo=dt.UTC).timestamp() - b[0].t) if w0 is not None else 0.0
    log_t = base + t
    rel = track.column("rel_alt")
    absolute = track.column("abs_alt")
    if not np.any(np.isfinite(rel)) and np.any(np.isfinite(absolute)):
        ok = np.isfinite(absolute)
        g = ground_alt if ground_alt is not None else float(absolute[ok][0])
        if ground_alt is None:
            notes.append(
                "the SRT gives absolute altitude only: the first block's altitude is taken as "
                "the take-off ground (give --ground-alt if the video starts in the air)"
            )
        rel = absolute - g
    home_alt = ground_alt
    both = np.isfinite(rel) & np.isfinite(absolute)
    if home_alt is None and np.any(both):
        home_alt = float(np.median((absolute - rel)[both]))
    if home_alt is None:
        hb = next((x.home for x in b if x.home is not None and math.isfinite(x.home[2])), None)
        home_alt = hb[2] if hb is not None else None
    if home_alt is None:
        home_alt = 0.0
        notes.append(
            "the SRT gives no absolute altitude: heights (and exports) are above the take-off "
            "ground, not mean sea level (give --ground-alt)"
        )
    alt = np.where(np.isfinite(absolute), absolute, home_alt + rel)
    has_alt = np.isfinite(alt)
    if not np.any(np.isfinite(rel)):
        notes.append("the SRT gives no height: no barometer, so no 3D positions")
    home_block = next((x.home for x in b if x.home is not None), None)
    home_ll = (home_block[0], home_block[1]) if home_block is not None else (b[0].lat, b[0].lon)
    home = GeoPoint(home_ll[0], home_ll[1], home_alt)

    gimbal = [x.gimbal for x in b]
    aircraft = [x.aircraft for x in b]
    att_t: list[float] = []
    att: list[tuple[float, float, float]] = []
    source = "gimbal" if any(g is not None for g in gimbal) else "aircraft"
    for k, (gm, ac) in enumerate(zip(gimbal, aircraft, strict=True)):
        pry = gm if source == "gimbal" else ac
        if pry is not None:
            pitch, roll, yaw = (math.radians(v) for v in pry)
            yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
            att_t.append(float(log_t[k]))
            att.append((roll, pitch, yaw))
    if not att:
        notes.append(
            "the SRT gives no attitude (no F.PRY / G.PRY): the camera's heading is unknown, "
            "so no 3D positions"
        )
    baro_ok = np.isfinite(rel)
    samples = LogSamples(
        baro_t=log_t[baro_ok],
        baro_hpa=pressure_at_altitude(rel[baro_ok], DJI_BARO_REFERENCE_HPA),
        att_t=np.array(att_t),
        att=np.array(att).reshape(-1, 3),
        gps_t=log_t[has_alt],
        gps=np.stack([track.column("lat"), track.column("lon"), alt, np.nan_to_num(rel)], axis=1)[
            has_alt
        ],
        gps_sats=track.column("satellites")[has_alt],
        gps_hdop=np.full(int(has_alt.sum()), np.nan),
        gps_vel=None,
        home=home,
        clock="unix" if w0 is not None else "boot",
    )
    if source == "gimbal" and att:
        notes.append("attitude: the gimbal's absolute angles (G.PRY), mount fixed at zero")
    return samples, base, notes


# --- the folder ----------------------------------------------------------------------------


def _check_out(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise EyeskyError(out, "exists and is not a folder (--out names the flight folder)")
    if out.is_dir() and (out / "flight.yaml").exists():
        if not force:
            raise EyeskyError(out, "holds a flight already; --force replaces it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def _place_video(video: Path, out: Path, link: bool) -> str:
    name = "frames" if video.is_dir() else f"video{video.suffix.lower()}"
    dst = out / name
    if link:
        dst.symlink_to(video.resolve(), target_is_directory=video.is_dir())
    elif video.is_dir():
        shutil.copytree(video, dst)
    else:
        shutil.copy2(video, dst)
    return name + ("/" if video.is_dir() else "")


def _place_detections(src: Path, format: str, out: Path) -> str:
    """Copy the detections into the flight folder under a name that says their kind."""
    if src.is_dir():  # YOLO labels (an ultralytics run folder holds them in labels/)
        labels = src if any(src.glob("*.txt")) or not (src / "labels").is_dir() else src / "labels"
        shutil.copytree(labels, out / "labels", ignore=shutil.ignore_patterns("*.cache"))
        return "labels/"
    name = "detections" + (src.suffix.lower() if format not in ("mot", "visdrone") else ".txt")
    shutil.copy2(src, out / name)
    return name


def _first_trigger(log: Path) -> float | None:
    from eyesky.io.telemetry import load_telemetry

    trig = load_telemetry(log).camera_triggers
    return float(trig[0]) if len(trig) else None


def import_flight(
    kind: ImportKind, video: str | Path, log: str | Path, out: str | Path, opts: ImportOptions
) -> ImportResult:
    """Write the flight folder ``out`` from ``video`` and the ``kind`` log ``log``."""
    from eyesky.io.detections import read_detections
    from eyesky.io.flight import load_flight
    from eyesky.io.video import open_frames

    if kind not in get_args(ImportKind):
        raise ValueError(f"kind must be one of {list(get_args(ImportKind))}, got {kind!r}")
    video, log, out = Path(video), Path(log), Path(out)
    if not video.exists():
        raise EyeskyError(video, "video not found")
    if not log.is_file():
        raise TelemetryError(log, "log not found")
    if kind == "dji" and opts.first_frame_time is not None:
        raise EyeskyError("--first-frame-time", "a DJI SRT gives its own frame times")
    frames = open_frames(video, fps=opts.fps)
    n, fps = len(frames), float(frames.fps)
    intr = read_intrinsics(opts.intrinsics) if opts.intrinsics is not None else None
    if (
        intr is not None
        and intr.width is not None
        and (intr.width, intr.height)
        != (
            frames.width,
            frames.height,
        )
    ):
        raise FlightError(
            opts.intrinsics,
            f"calibrated for {intr.width}x{intr.height} but the video is "
            f"{frames.width}x{frames.height}",
        )
    dets = None
    classes = opts.detections_classes
    if classes is not None and opts.detections_format in ("mot", "visdrone"):
        raise EyeskyError(
            "--detections-classes",
            f"is for yolo, coco and supervision detections, not {opts.detections_format}",
        )
    if opts.detections is not None:
        from eyesky.io.flight import frame_names_of

        dets = read_detections(
            opts.detections,
            opts.detections_format,
            allow_empty=True,
            image_size=(frames.width, frames.height),
            frame_names=frame_names_of(frames),
            classes=classes if classes in (None, *CLASS_TABLES) else Path(str(classes)),
        )

    notes: list[str] = []
    mount: dict[str, Any] = {
        "mode": opts.mount_mode,
        "roll_deg": opts.mount_roll_deg,
        "pitch_deg": opts.mount_pitch_deg,
        "yaw_deg": opts.mount_yaw_deg,
    }
    baro: dict[str, Any] = {"reference": "first"}
    _check_out(out, opts.force)
    if kind == "dji":
        track = read_srt(log)
        samples, first, dji_notes = dji_samples(track, opts.ground_alt)
        notes += dji_notes
        if any(b.gimbal is not None for b in track.blocks):
            mount = {"mode": "fixed", "roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0}
        baro = {"reference": DJI_BARO_REFERENCE_HPA}
        write_tlog(samples, out / "telemetry.tlog")
        telemetry = "telemetry.tlog"
        sync = "SRT video times"
        span = float(track.t[-1] - track.t[0])
        video_span = (n - 1) / fps
        step = track.interval if len(track) > 1 else 1.0 / fps
        if track.per_frame and len(track) != n:
            notes.append(f"the SRT has {len(track)} frame blocks but the video {n} frames")
        elif abs(span - video_span) > max(step, 1.0 / fps) + 1e-6 and not track.per_frame:
            notes.append(f"the SRT spans {span:.1f} s but the video {video_span:.1f} s")
    elif kind == "ulog":
        from eyesky.io.importers.ulog import read_ulog

        samples, offset = read_ulog(log)
        if samples.clock == "boot":
            offset = 0.0
        if opts.first_frame_time is not None:
            first = opts.first_frame_time + offset
            sync = "--first-frame-time"
        elif len(samples.triggers):
            first = float(samples.triggers[0])
            sync = "first camera trigger"
        else:
            raise EyeskyError(
                log,
                "no camera trigger in the log to place frame 1: give --first-frame-time "
                "(seconds since boot, as the ULog's timestamps)",
            )
        write_tlog(samples, out / "telemetry.tlog")
        telemetry = "telemetry.tlog"
    else:
        telemetry = f"telemetry.{kind}"
        shutil.copy2(log, out / telemetry)
        if opts.first_frame_time is not None:
            first, sync = opts.first_frame_time, "--first-frame-time"
        else:
            trig = _first_trigger(out / telemetry)
            if trig is None:
                clock = "unix seconds" if kind == "tlog" else "seconds since boot, TimeUS/1e6"
                raise EyeskyError(
                    log,
                    f"no camera trigger in the log to place frame 1: give --first-frame-time "
                    f"({clock})",
                )
            first, sync = trig, "first camera trigger"

    video_entry = _place_video(video, out, opts.link)
    det_entry: dict[str, Any] = {"path": "detections.txt", "format": opts.detections_format}
    if opts.detections is not None:
        det_entry["path"] = _place_detections(opts.detections, opts.detections_format, out)
        if classes is not None and classes not in CLASS_TABLES:
            names = Path(classes)
            det_entry["classes"] = "classes" + names.suffix.lower()
            shutil.copy2(names, out / det_entry["classes"])
        elif classes is not None:
            det_entry["classes"] = classes
    else:
        (out / "detections.txt").write_text("", encoding="utf-8")
        det_entry["format"] = "mot"
    camera: dict[str, Any] = {"width": frames.width, "height": frames.height}
    if intr is not None:
        camera.update(intr.to_manifest())
    elif opts.hfov_deg is not None:
        camera["hfov_deg"] = opts.hfov_deg
    manifest: dict[str, Any] = {
        "video": video_entry,
        **({"fps": fps} if video.is_dir() else {}),
        "telemetry": telemetry,
        "first_frame_time": float(first),
        "detections": det_entry,
        "camera": camera,
        "mount": mount,
        "baro": baro,
    }
    header = f"# eyesky import {kind}: {log.name} + {video.name}; frame 1 from {sync}\n"
    (out / "flight.yaml").write_text(
        header + yaml.safe_dump(manifest, sort_keys=False), encoding="utf-8"
    )
    for note in notes:
        logger.warning("%s: %s", log, note)
    flight = load_flight(out)  # what was written is a flight eyesky reads
    if dets is not None and len(dets) and int(dets.frame.max()) > n:
        notes.append(f"detections reach frame {int(dets.frame.max())}, the video has {n}")
    tel = flight.telemetry
    if tel.gimbal is not None and kind in ("tlog", "bin"):
        notes.append(
            f"the log gives the gimbal's angles ({len(tel.gimbal)} samples): the camera mount "
            "at each frame they cover (mount: in flight.yaml for the frames they do not)"
        )
        logger.info("%s: %s", log, notes[-1])
    log_end = max(
        (float(s.t[-1]) for s in (tel.baro, tel.attitude, tel.gps) if s is not None and len(s)),
        default=math.nan,
    )
    if math.isfinite(log_end) and first > log_end:
        notes.append(f"frame 1 at {first:.3f} s is after the log's last sample ({log_end:.3f} s)")
        logger.warning("%s: %s", log, notes[-1])
    return ImportResult(out, n, fps, float(first), sync, tuple(notes))
