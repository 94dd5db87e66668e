"""MOTChallenge / VisDrone-MOT text files: detections, ground truth and tracker results.

(Detections in other tools' formats, YOLO txt, COCO json and supervision's sinks, are read
by :mod:`eyesky.io.detection_formats`; :func:`read_detection_file` reads them all.)

All three are comma-separated rows with a frame number first (1-based) and a box
``bb_left, bb_top, bb_width, bb_height`` in 0-based OpenCV pixels (FORMATS.md).

- detections, ``mot``:      ``frame,-1,l,t,w,h,score,-1,-1,-1``
- detections, ``visdrone``: ``frame,-1,l,t,w,h,score,category,truncation,occlusion``
- ground truth (gt.txt):    ``frame,id,l,t,w,h,1,class,visibility``
- results (tracks.txt):     ``frame,id,l,t,w,h,conf,east,north,up``
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eyesky.errors import DetectionsError
from eyesky.io._cut import drop_cut_line
from eyesky.records import Boxes

logger = logging.getLogger(__name__)

#: Detection file formats: MOTChallenge / VisDrone-MOT text (written and read here), and
#: other tools' (read by :mod:`eyesky.io.detection_formats`).
FORMATS = ("mot", "visdrone", "yolo", "coco", "supervision")
TEXT_FORMATS = ("mot", "visdrone")


#: Larger frame numbers or pixel coordinates are a misread file, not a video.
MAX_FRAME = 10_000_000
MAX_PIXELS = 1e7


def _parse_line(path: Path, lineno: int, s: str, min_cols: int) -> list[float]:
    """One row's numbers, else an error naming the line."""
    parts = [p.strip() for p in s.replace(";", ",").split(",")]
    if len(parts) == 1:  # whitespace-separated variant
        parts = s.split()
    if len(parts) < min_cols:
        raise DetectionsError(
            path, f"line {lineno}: expected at least {min_cols} columns, got {len(parts)}"
        )
    try:
        return [float(p) if p not in ("", "nan", "NaN") else np.nan for p in parts]
    except ValueError:
        raise DetectionsError(path, f"line {lineno}: not a number in {s[:60]!r}") from None


def _read_table(
    path: Path, min_cols: int, what: str, allow_empty: bool, cut_last: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Parse a comma-separated numeric file into an (N, C) float array and the (N,) line
    number of each row, with clear errors naming the line.

    ``cut_last`` (a file a run appends, ``tracks.txt``): a last line without its newline that
    does not read as a full row (short of the first row's columns, not numbers, a bad box) is
    cut short by a killed run: dropped with a warning (:mod:`eyesky.io._cut`)."""
    path = Path(path)
    if not path.is_file():
        raise DetectionsError(path, f"{what} file not found")
    rows: list[list[float]] = []
    linenos: list[int] = []
    ncols = None
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            cut = cut_last and not line.endswith("\n")
            try:
                vals = _parse_line(path, lineno, s, min_cols)
                if cut and ncols is not None and len(vals) < ncols:
                    raise DetectionsError(path, f"line {lineno}: a short row")
                if cut:
                    _check_rows(path, np.array([vals[:6]]), np.array([lineno]))
            except DetectionsError:
                if not cut:
                    raise
                drop_cut_line(path, lineno)
                break
            if ncols is None:
                ncols = len(vals)
            # Rows shorter or longer than the first one: pad with NaN / cut to its width.
            vals = (vals + [np.nan] * ncols)[:ncols]
            rows.append(vals)
            linenos.append(lineno)
    if not rows:
        if allow_empty:
            return np.zeros((0, min_cols)), np.zeros(0, np.int64)
        raise DetectionsError(path, f"{what} file holds no rows")
    a = np.asarray(rows, dtype=float)
    lines = np.asarray(linenos, dtype=np.int64)
    _refuse_visdrone_det(path, a)
    _check_rows(path, a, lines)
    return a, lines


def _check_rows(path: Path, a: np.ndarray, lines: np.ndarray) -> None:
    """Frame numbers and boxes in range, else an error naming the first bad row's line."""

    def first(bad: np.ndarray) -> int:
        return int(lines[np.flatnonzero(bad)[0]])

    bad = ~np.all(np.isfinite(a[:, :6]), axis=1)
    if bad.any():
        raise DetectionsError(path, f"line {first(bad)}: frame/id/box has a NaN or infinite value")
    bad = (a[:, 0] < 1) | (a[:, 0] != np.round(a[:, 0])) | (a[:, 0] > MAX_FRAME)
    if bad.any():
        raise DetectionsError(
            path,
            f"line {first(bad)}: frame {a[bad][0, 0]:g} is not an integer in 1..{MAX_FRAME} "
            "(MOTChallenge frame numbers are 1-based)",
        )
    bad = (a[:, 4] <= 0) | (a[:, 5] <= 0)
    if bad.any():
        raise DetectionsError(path, f"line {first(bad)}: box width and height must be positive")
    bad = np.any(np.abs(a[:, 2:6]) > MAX_PIXELS, axis=1)
    if bad.any():
        raise DetectionsError(path, f"line {first(bad)}: box beyond {MAX_PIXELS:g} px")


def _read_rows(path: Path, min_cols: int, what: str, allow_empty: bool) -> np.ndarray:
    """:func:`_read_table` without the line numbers."""
    return _read_table(path, min_cols, what, allow_empty)[0]


def _refuse_visdrone_det(path: Path, a: np.ndarray) -> None:
    """VisDrone-DET annotations (one image per file, ``l,t,w,h,score,category,truncation,
    occlusion``: 8 columns, no frame number) read as MOT would take box x for the frame.
    Their shape gives them away: 8 columns, and column 6 (MOT: the box height) all VisDrone
    category ids 0..11, or column 1 not sorted like frame numbers while column 2 (MOT: the id,
    -1 in detections) varies like a box top."""
    if a.shape[1] != 8:
        return
    c5 = a[:, 5]
    categories = bool(np.all(np.isfinite(c5) & (c5 == np.round(c5)) & (c5 >= 0) & (c5 <= 11)))
    unsorted = len(a) > 1 and bool(np.any(np.diff(a[:, 0]) < 0)) and bool(np.any(a[:, 1] != -1))
    if categories or unsorted:
        raise DetectionsError(
            path,
            "looks like a VisDrone-DET image annotation (8 columns: l,t,w,h,score,category,"
            "truncation,occlusion; no frame number), not a MOT or VisDrone-MOT file "
            "(frame,id,l,t,w,h,score,...); convert it to one row per box with its frame first",
        )


def _drop_duplicates(path: Path, a: np.ndarray, lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows repeated exactly (a file concatenated twice, a detector run twice) dropped, the
    first kept, with a warning: two identical boxes make every link ambiguous."""
    if len(a) < 2:
        return a, lines
    key = np.where(np.isnan(a), np.inf, a)  # NaN rows compare equal
    _, first = np.unique(key, axis=0, return_index=True)
    if len(first) == len(a):
        return a, lines
    keep = np.sort(first)
    dup = np.ones(len(a), bool)
    dup[keep] = False
    logger.warning(
        "%s: %d rows repeat an earlier row exactly (first: line %d); dropped",
        path,
        int(dup.sum()),
        int(lines[np.flatnonzero(dup)[0]]),
    )
    return a[keep], lines[keep]


@dataclass(frozen=True)
class DetectionFile:
    """A detection file as read: its boxes and the rows dropped as exact duplicates."""

    boxes: Boxes
    duplicates: int = 0


def read_detections(
    path: str | Path,
    format: str = "mot",
    allow_empty: bool = False,
    **kwargs: Any,
) -> Boxes:
    """Read a detection file (any of :data:`FORMATS`) into :class:`Boxes` (id = -1).

    VisDrone categories 0 (ignored region) and 11 (others) are dropped.  An empty file is an
    error unless ``allow_empty`` (a flight where the detector saw nothing is legal, but an
    empty file is more often a mistake: it is logged as a warning).  Rows repeated exactly
    are dropped with a warning.  A VisDrone-DET (image) annotation is refused.  ``kwargs``:
    see :func:`read_detection_file`.
    """
    return read_detection_file(path, format, allow_empty, **kwargs).boxes


def read_detection_file(
    path: str | Path,
    format: str = "mot",
    allow_empty: bool = False,
    *,
    image_size: tuple[int, int] | None = None,
    frame_names: Mapping[str, int] | None = None,
    classes: str | Path | None = None,
) -> DetectionFile:
    """:func:`read_detections` with the count of duplicated rows it dropped.

    For the other tools' formats (:mod:`eyesky.io.detection_formats`): ``image_size``
    (width, height) [px], needed by ``yolo`` (normalised boxes); ``frame_names``: image
    name (no suffix) -> frame, the flight's frames folder, for per-image files (``yolo``,
    a COCO dataset); ``classes``: ``coco``, ``visdrone``, ``none`` or a class names file
    (:mod:`eyesky.io.classes`; default: the file's own names, else ``coco``).
    """
    if format not in FORMATS:
        raise DetectionsError(
            path, f"unknown detection format {format!r}; expected one of {', '.join(FORMATS)}"
        )
    path = Path(path)
    if classes is not None and format in TEXT_FORMATS:
        raise ValueError(f"classes is for yolo, coco and supervision detections, not {format}")
    if format not in TEXT_FORMATS:
        return _read_other(path, format, allow_empty, image_size, frame_names, classes)
    if path.is_dir():
        raise DetectionsError(
            path, f"a folder, not a {format} file (a folder of YOLO labels: format yolo)"
        )
    a, lines = _read_table(path, 7, "detection", allow_empty)
    if len(a) == 0:
        logger.warning("%s: the detection file holds no detections", path)
        return DetectionFile(Boxes.empty())
    n_rows = len(a)
    a, lines = _drop_duplicates(path, a, lines)
    duplicates = n_rows - len(a)
    category = None
    if format == "visdrone":
        if a.shape[1] < 8:
            raise DetectionsError(path, "visdrone rows need 8+ columns (category in column 8)")
        c = a[:, 7]
        bad = ~np.isfinite(c) | (c != np.round(c)) | (np.abs(c) > 1000)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise DetectionsError(
                path,
                f"line {lines[k]}: expected a VisDrone category id in column 8, got "
                f"{'nothing' if np.isnan(c[k]) else f'{c[k]:g}'} (a short row?)",
            )
        category = c.astype(np.int64)
        keep = (category != 0) & (category != 11)
        a, category, lines = a[keep], category[keep], lines[keep]
        if len(a) == 0:
            logger.warning("%s: every row is an ignored region or 'others'", path)
    score = a[:, 6]
    bad = ~np.isfinite(score)
    if bad.any():
        raise DetectionsError(path, f"line {lines[np.flatnonzero(bad)[0]]}: a score is NaN")
    b = Boxes.from_arrays(frame=a[:, 0], ltwh=a[:, 2:6], score=score, category=category)
    logger.debug("%s: %d detections in %d frames", path, len(b), len(b.frames))
    return DetectionFile(b, duplicates)


def _read_other(
    path: Path,
    format: str,
    allow_empty: bool,
    image_size: tuple[int, int] | None,
    frame_names: Mapping[str, int] | None,
    classes: str | Path | None,
) -> DetectionFile:
    from eyesky.io import detection_formats as df

    if format == "yolo":
        rows, table = df.read_yolo(path, image_size, frame_names, classes)
    elif format == "coco":
        rows, table = df.read_coco(path, frame_names, classes)
    else:
        rows, table = df.read_supervision(path, classes)
    if not rows.frame:
        if not allow_empty:
            raise DetectionsError(path, f"the {format} detections hold no boxes")
        logger.warning("%s: the detection file holds no detections", path)
        return DetectionFile(Boxes.empty())
    boxes, repeats = df.finish(path, rows, table, MAX_FRAME, MAX_PIXELS)
    if len(boxes) == 0:
        logger.warning("%s: no box is of a class eyesky tracks", path)
    logger.debug("%s: %d detections in %d frames (%s)", path, len(boxes), len(boxes.frames), format)
    return DetectionFile(boxes, repeats)


def write_detections(path: str | Path, boxes: Boxes, format: str = "visdrone") -> None:
    """Write detections in ``mot`` or ``visdrone`` format (sorted by frame)."""
    if format not in TEXT_FORMATS:
        raise ValueError(f"format must be mot or visdrone, not {format!r}")
    order = np.lexsort((np.arange(len(boxes)), boxes.frame))
    with open(path, "w", encoding="utf-8") as f:
        for i in order:
            l, t, w, h = boxes.ltwh[i]
            head = f"{boxes.frame[i]},-1,{l:.2f},{t:.2f},{w:.2f},{h:.2f},{boxes.score[i]:.4f}"
            if format == "mot":
                f.write(head + ",-1,-1,-1\n")
            else:
                vis = boxes.visibility[i]
                occl = 0 if not np.isfinite(vis) else (0 if vis > 0.99 else 1 if vis > 0.5 else 2)
                f.write(head + f",{max(int(boxes.category[i]), 0)},0,{occl}\n")


def read_ground_truth(path: str | Path) -> Boxes:
    """Read MOTChallenge ``gt.txt`` (frame,id,l,t,w,h,conf,class,visibility)."""
    a = _read_rows(Path(path), 6, "ground-truth", allow_empty=False)
    n = a.shape[1]
    return Boxes.from_arrays(
        frame=a[:, 0],
        id=a[:, 1],
        ltwh=a[:, 2:6],
        score=a[:, 6] if n > 6 else None,
        category=a[:, 7] if n > 7 else None,
        visibility=a[:, 8] if n > 8 else None,
    )


def write_ground_truth(path: str | Path, boxes: Boxes) -> None:
    """Write MOTChallenge ``gt.txt``: ``frame,id,l,t,w,h,1,class,visibility``."""
    order = np.lexsort((boxes.id, boxes.frame))
    with open(path, "w", encoding="utf-8") as f:
        for i in order:
            l, t, w, h = boxes.ltwh[i]
            vis = boxes.visibility[i] if np.isfinite(boxes.visibility[i]) else 1.0
            f.write(
                f"{boxes.frame[i]},{boxes.id[i]},{l:.2f},{t:.2f},{w:.2f},{h:.2f},1,"
                f"{int(boxes.category[i])},{vis:.3f}\n"
            )


def read_tracks(path: str | Path, allow_empty: bool = True) -> Boxes:
    """Read MOTChallenge results with world columns (``tracks.txt``); -1/empty world -> NaN.

    A last line cut short by a killed run is dropped with a warning (:func:`_read_table`)."""
    a = _read_table(Path(path), 6, "tracks", allow_empty=allow_empty, cut_last=True)[0]
    if len(a) == 0:
        return Boxes.empty()
    n = a.shape[1]
    world = np.full((len(a), 3), np.nan)
    if n >= 10:
        world = a[:, 7:10].copy()
        # MOTChallenge puts -1 in unused x,y,z columns: all three -1 means "no estimate".
        world[np.all(world == -1, axis=1)] = np.nan
    return Boxes.from_arrays(
        frame=a[:, 0], id=a[:, 1], ltwh=a[:, 2:6], score=a[:, 6] if n > 6 else None, world=world
    )


def format_track_row(frame: int, id: int, ltwh: np.ndarray, conf: float, world: np.ndarray) -> str:
    """One ``tracks.txt`` row; a missing world estimate is written as empty fields."""
    l, t, w, h = ltwh
    if np.all(np.isfinite(world)):
        xyz = f"{world[0]:.3f},{world[1]:.3f},{world[2]:.3f}"
    else:
        xyz = ",,"
    return f"{frame},{id},{l:.2f},{t:.2f},{w:.2f},{h:.2f},{conf:.4f},{xyz}\n"


def write_tracks(path: str | Path, boxes: Boxes, no_world: str = "") -> None:
    """Write ``tracks.txt`` (MOTChallenge results + east,north,up).

    ``no_world``: what to write in the world columns where there is no estimate: empty
    fields (default, FORMATS.md) or ``"-1"`` (the MOTChallenge convention for 2D-only
    results, used by ``eyesky track``).
    """
    order = np.lexsort((boxes.id, boxes.frame))
    with open(path, "w", encoding="utf-8") as f:
        for i in order:
            if no_world == "-1" and not np.all(np.isfinite(boxes.world[i])):
                l, t, w, h = boxes.ltwh[i]
                f.write(
                    f"{boxes.frame[i]},{boxes.id[i]},{l:.2f},{t:.2f},{w:.2f},{h:.2f},"
                    f"{boxes.score[i]:.4f},-1,-1,-1\n"
                )
            else:
                f.write(
                    format_track_row(
                        int(boxes.frame[i]),
                        int(boxes.id[i]),
                        boxes.ltwh[i],
                        float(boxes.score[i]),
                        boxes.world[i],
                    )
                )
