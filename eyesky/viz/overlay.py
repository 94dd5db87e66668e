"""The overlay video (paper Fig. 7): each frame with its tracked boxes, ids and ranges.

Every box of ``tracks.txt`` is drawn in its track's colour (:mod:`eyesky.viz.colours`) with
the track id in a tag above it and, beneath it, the distance from the camera centre to the
object in metres (``range_m`` of ``objects.csv`` at that frame and id; ``-`` where there is
none: OpenCV's Hershey fonts have no en dash).  A header band gives the frame number, the
video time and the number of objects in view.

Frames are streamed: one is read, drawn and written at a time, so memory does not grow with
the flight.  The video is written under a temporary name and renamed when complete, so a
failed or interrupted render never leaves a file that looks finished.

The video is H.264 (High profile, yuv420p, the ``moov`` index before the data:
``+faststart``), the one codec every browser plays in an ``.mp4``, encoded by the FFmpeg that
PyAV's wheels bundle (``libx264``; ``libopenh264`` where a PyAV built on a system FFmpeg has
only that).  OpenCV's own writer cannot: its wheels carry no H.264 encoder.  Odd image sizes
are padded by one edge pixel (yuv420p needs even ones).  Where PyAV is missing or has no H.264
encoder, OpenCV writes MPEG-4 Part 2 (``mp4v``, which browsers do not play) with a warning,
and Motion-JPEG ``.avi`` where it cannot even do that.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from eyesky.errors import EyeskyError
from eyesky.io.detections import read_tracks
from eyesky.io.flight import load_manifest
from eyesky.io.outputs import read_json, read_objects
from eyesky.io.video import open_frames
from eyesky.records import Boxes
from eyesky.viz.colours import track_colour_bgr

logger = logging.getLogger(__name__)

#: progress(frames_done, frames_total, info), as in :mod:`eyesky.pipeline`.
Progress = Callable[[int, int, dict[str, Any]], None]

NO_RANGE = "-"


def render_overlay(
    run_dir: str | Path,
    flight_dir: str | Path | None = None,
    out_path: str | Path | None = None,
    progress: Progress | None = None,
    codec: str = "h264",
) -> Path:
    """Draw a run's tracks over its flight's frames and write the video; returns its path.

    ``run_dir``: a run folder (needs ``tracks.txt``; ``objects.csv`` for the ranges — without
    it every range reads ``-`` and a warning is logged).  ``flight_dir``: the flight folder,
    by default ``summary.json``'s ``"flight"``.  ``out_path``: default ``RUN/overlay.mp4``.
    ``codec``: ``h264`` (default; plays in browsers) or ``mp4v`` (OpenCV's MPEG-4 Part 2).
    The video is at the flight's frame rate; where H.264 cannot be written it falls back to
    ``mp4v``, and where OpenCV cannot open an mp4 writer to Motion-JPEG in ``.avi`` (each
    logged as a warning; the returned path says which file).  Raises :class:`EyeskyError`
    for a missing run file, a flight whose frames are missing, or tracks past the last frame.
    """
    if codec not in CODECS:
        raise ValueError(f"codec must be one of {CODECS}, not {codec!r}")
    import cv2

    run = Path(run_dir)
    if not run.is_dir():
        raise EyeskyError(run, "run folder not found")
    tracks_path = run / "tracks.txt"
    if not tracks_path.is_file():
        raise EyeskyError(tracks_path, "tracks.txt not found (is this a run folder?)")
    flight = Path(flight_dir) if flight_dir is not None else _flight_of(run)
    manifest = load_manifest(flight)
    frames = open_frames(flight / manifest.video, fps=manifest.fps)
    tracks = read_tracks(tracks_path)
    if len(tracks) and int(tracks.frame.max()) > len(frames):
        raise EyeskyError(
            flight / manifest.video,
            f"{len(frames)} frames, but {tracks_path} has boxes up to frame "
            f"{int(tracks.frame.max())} (frames missing?)",
        )
    ranges = _ranges(run / "objects.csv")

    out = Path(out_path) if out_path is not None else run / "overlay.mp4"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise EyeskyError(out.parent, f"cannot create output folder ({e.strerror})") from None
    size = (frames.width, frames.height)
    writer, out = _open_writer(cv2, out, frames.fps, size, codec)
    partial = out.with_name(out.stem + ".partial" + out.suffix)
    by_frame = tracks.by_frame()
    total = len(frames)
    t0 = time.perf_counter()
    try:
        for k in range(1, total + 1):
            image = frames.read(k)
            boxes = by_frame.get(k, Boxes.empty())
            draw_frame(image, k, frames.time_of(k), boxes, ranges)
            writer.write(image)
            if progress is not None:
                progress(k, total, {"objects": len(boxes)})
    except BaseException:
        with contextlib.suppress(Exception):  # the first error is the one to report
            writer.release()
        partial.unlink(missing_ok=True)
        raise
    writer.release()
    partial.replace(out)
    dt = time.perf_counter() - t0
    logger.info(
        "%s: %d frames %dx%d in %.1f s (%.1f frames/s)",
        out,
        total,
        size[0],
        size[1],
        dt,
        total / dt if dt > 0 else math.nan,
    )
    return out


def _flight_of(run: Path) -> Path:
    """The flight folder recorded in ``summary.json``."""
    path = run / "summary.json"
    if not path.is_file():
        raise EyeskyError(path, "summary.json not found; give the flight folder (--flight)")
    flight = read_json(path).get("flight")
    if not isinstance(flight, str) or not flight:
        raise EyeskyError(path, 'no "flight" entry; give the flight folder (--flight)')
    return Path(flight)


def _ranges(path: Path) -> dict[tuple[int, int], float]:
    """(frame, id) -> range_m [m] where finite; empty (with a warning) without objects.csv."""
    if not path.is_file():
        logger.warning("%s not found: every distance is shown as %r", path, NO_RANGE)
        return {}
    return {
        (o.frame, o.id): float(o.range_m) for o in read_objects(path) if math.isfinite(o.range_m)
    }


#: The overlay codecs :func:`render_overlay` writes.
CODECS = ("h264", "mp4v")
#: FFmpeg's H.264 encoders, in the order tried (PyAV's wheels have libx264).
H264_ENCODERS = ("libx264", "libopenh264")


class _H264Writer:
    """cv2.VideoWriter's ``write``/``release`` over PyAV: H.264, yuv420p, ``+faststart``."""

    def __init__(self, av: Any, path: Path, fps: float, size: tuple[int, int], encoder: str):
        from fractions import Fraction

        self.size = size
        self.even = (size[0] + size[0] % 2, size[1] + size[1] % 2)
        options = (
            {"movflags": "+faststart"} if path.suffix.lower() in (".mp4", ".m4v", ".mov") else {}
        )
        self.container = av.open(str(path), mode="w", options=options)
        try:
            self.stream = self.container.add_stream(
                encoder, rate=Fraction(fps).limit_denominator(1_000_000)
            )
            self.stream.width, self.stream.height = self.even
            self.stream.pix_fmt = "yuv420p"
            if encoder == "libx264":
                # visually lossless for drawn boxes and text; veryfast: ~3x realtime at 1080p
                self.stream.options = {"crf": "20", "preset": "veryfast"}
            self.stream.codec_context.open()  # fails here, not at the first frame
        except BaseException:
            self.container.close()
            raise
        self.av = av
        self.count = 0

    def write(self, image: np.ndarray) -> None:
        import cv2

        if self.even != self.size:
            dx, dy = self.even[0] - self.size[0], self.even[1] - self.size[1]
            image = cv2.copyMakeBorder(image, 0, dy, 0, dx, cv2.BORDER_REPLICATE)
        frame = self.av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
        frame.pts = self.count
        self.count += 1
        for packet in self.stream.encode(frame):
            self.container.mux(packet)

    def release(self) -> None:
        try:
            for packet in self.stream.encode():
                self.container.mux(packet)
        finally:
            self.container.close()


def _h264_writer(out: Path, fps: float, size: tuple[int, int]) -> tuple[Any, str | None]:
    """An H.264 writer on ``out`` and None, or None and why there is none."""
    try:
        import av
    except ImportError:
        return None, "PyAV (the av package) is not installed"
    errors = []
    for encoder in H264_ENCODERS:
        try:
            av.Codec(encoder, "w")
        except Exception:
            continue
        try:
            return _H264Writer(av, out, fps, size, encoder), None
        except Exception as e:  # an encoder that is there but will not open (no licence, ...)
            errors.append(
                f"{encoder}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            )
            out.unlink(missing_ok=True)
    return None, "PyAV has no working H.264 encoder" + (f" ({'; '.join(errors)})" if errors else "")


def _open_writer(
    cv2: Any, out: Path, fps: float, size: tuple[int, int], codec: str = "h264"
) -> tuple[Any, Path]:
    """An open writer on the partial name of ``out``: H.264 (PyAV), else mp4v, else MJPG
    ``.avi`` (OpenCV); returns it and the final path."""
    partial = out.with_name(out.stem + ".partial" + out.suffix)
    if codec == "h264":
        writer, why = _h264_writer(partial, fps, size)
        if writer is not None:
            return writer, out
        logger.warning(
            "%s: cannot write H.264 (%s): writing MPEG-4 Part 2 (mp4v), which web browsers do "
            "not play (pip install av)",
            out,
            why,
        )
    tries = [(out, "mp4v"), (out.with_suffix(".avi"), "MJPG")]
    for k, (path, fourcc) in enumerate(tries):
        partial = path.with_name(path.stem + ".partial" + path.suffix)
        writer = cv2.VideoWriter(str(partial), cv2.VideoWriter_fourcc(*fourcc), fps, size)
        if writer.isOpened():
            if k > 0:
                logger.warning(
                    "%s: OpenCV cannot write mp4 (mp4v) here; wrote Motion-JPEG %s instead",
                    out,
                    path.name,
                )
            return writer, path
        writer.release()
        partial.unlink(missing_ok=True)
    raise EyeskyError(out, "OpenCV can open no video writer (tried mp4v .mp4 and MJPG .avi)")


def _text_colour(bgr: tuple[int, int, int]) -> tuple[int, int, int]:
    """Black or white, whichever reads better on ``bgr``."""
    b, g, r = bgr
    return (0, 0, 0) if 0.299 * r + 0.587 * g + 0.114 * b > 140 else (255, 255, 255)


def _tag(
    image: np.ndarray,
    text: str,
    x: int,
    y: int,
    below: bool,
    bg: tuple[int, int, int],
    scale: float,
    thickness: int,
) -> None:
    """A filled text tag with its left edge at x, its bottom (or top if ``below``) at y."""
    import cv2

    font = cv2.FONT_HERSHEY_SIMPLEX
    (tw, th), base = cv2.getTextSize(text, font, scale, thickness)
    pad = max(1, round(th * 0.25))
    h = th + base + 2 * pad
    top = y if below else y - h
    # Keep the tag inside the image so ids of boxes at the border stay readable.
    top = int(min(max(top, 0), image.shape[0] - h))
    left = int(min(max(x, 0), max(image.shape[1] - tw - 2 * pad, 0)))
    cv2.rectangle(image, (left, top), (left + tw + 2 * pad, top + h), bg, cv2.FILLED)
    cv2.putText(
        image,
        text,
        (left + pad, top + pad + th),
        font,
        scale,
        _text_colour(bg),
        thickness,
        cv2.LINE_AA,
    )


def draw_frame(
    image: np.ndarray,
    number: int,
    time_s: float,
    boxes: Boxes,
    ranges: dict[tuple[int, int], float],
) -> np.ndarray:
    """Draw one frame's boxes, ids, ranges and header onto ``image`` (BGR, in place).

    ``ranges``: (frame, id) -> range [m].  Returns ``image``.  Sizes scale with the image
    height so the picture reads the same at 120 and 1080 lines.
    """
    import cv2

    h_img = image.shape[0]
    unit = h_img / 720.0
    line = max(2, round(3 * unit))
    scale = max(0.3, 0.6 * unit)
    thick = max(1, round(1.5 * unit))
    header = f"frame {number}  t {time_s:.2f} s  objects {len(boxes)}"
    (tw, th), base = cv2.getTextSize(header, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    pad = max(2, round(6 * unit))
    band = image[: th + base + 2 * pad, : tw + 2 * pad]
    band[:] = (band * 0.35).astype(image.dtype)  # darken rather than hide the frame
    cv2.putText(
        image,
        header,
        (pad, pad + th),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        (255, 255, 255),
        thick,
        cv2.LINE_AA,
    )
    # Boxes after the header, so a box at the top keeps its id tag readable.
    for i in range(len(boxes)):
        tid = int(boxes.id[i])
        colour = track_colour_bgr(tid)
        l, t, w, h = boxes.ltwh[i]
        p0 = (round(l), round(t))
        p1 = (round(l + w), round(t + h))
        cv2.rectangle(image, p0, p1, colour, line)
        _tag(image, str(tid), p0[0], p0[1], False, colour, scale, thick)
        r = ranges.get((number, tid))
        text = f"{r:.1f} m" if r is not None else NO_RANGE
        _tag(image, text, p0[0], p1[1] + 1, True, (30, 30, 30), scale, thick)
    return image


__all__ = ["CODECS", "NO_RANGE", "draw_frame", "render_overlay"]
