"""Detections from other tools: YOLO txt, COCO json and supervision's sinks (FORMATS.md).

- ``yolo``: a folder of ``.txt`` files, one per frame that has boxes, each line
  ``class cx cy w h [conf]`` normalised to the image size (0..1) — what ultralytics writes
  with ``save_txt=True`` (``save_conf=True`` adds the confidence; without it every box
  scores 1).  A file's frame: the frames folder's image of the same name where the flight
  is a folder of images, else the number its name ends in (``video_12.txt`` is frame 12:
  ultralytics counts a video's frames from 1).  ``classes.txt`` in the folder (LabelImg,
  Darknet) names the classes; else ``classes:`` does (default ``coco``).
- ``coco``: a COCO json file, either a dataset (``images``, ``annotations``,
  ``categories``: an image's frame by its ``file_name`` as for YOLO, classes by the
  categories' names; ``iscrowd``/``ignore`` boxes dropped) or a results list
  (``[{image_id, category_id, bbox, score}]``: ``image_id`` is the frame, ``category_id``
  COCO's own ids unless ``classes:`` says otherwise).  ``bbox`` is ``[x, y, w, h]`` [px];
  a box without ``score`` scores 1.
- ``supervision``: the rows ``sv.CSVSink`` (``.csv``) or ``sv.JSONSink`` (``.json``) write
  for ``sv.Detections``: ``x_min, y_min, x_max, y_max, class_id, confidence, tracker_id``
  [px], plus the frame as custom data: ``frame_index`` (0-based, as ``enumerate`` over
  ``sv.get_video_frames_generator`` counts) or ``frame`` (1-based, eyesky's).  The
  ``class_name`` column ``sv.Detections.from_ultralytics`` adds wins over ``class_id``.

Classes map to eyesky's categories through :mod:`eyesky.io.classes`; boxes of classes that
are none of them are dropped with a warning.  Every box then passes the checks the MOT
reader makes (frame 1.., positive size, finite values; exact repeats dropped), and a bad
file is a :class:`DetectionsError` naming the file (and the line or entry) and the problem.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eyesky.errors import DetectionsError
from eyesky.io.classes import ClassTable, category_of_name, class_table
from eyesky.records import Boxes

logger = logging.getLogger(__name__)

__all__ = ["read_coco", "read_supervision", "read_yolo"]

_TRAILING_NUMBER = re.compile(r"(\d+)$")
#: YOLO's normalised values may overshoot 1 by rounding; beyond this they are pixels.
_NORM_SLACK = 1e-3


@dataclass
class _Rows:
    """Boxes as read, before class mapping and checks; ``where``: (file, "line 3") per row."""

    frame: list[float] = field(default_factory=list)
    ltwh: list[tuple[float, float, float, float]] = field(default_factory=list)
    score: list[float] = field(default_factory=list)
    cls: list[int | str | None] = field(default_factory=list)  # an id, a name, or unknown
    where: list[tuple[Path, str]] = field(default_factory=list)

    def add(
        self,
        frame: float,
        ltwh: tuple[float, float, float, float],
        score: float,
        cls: int | str | None,
        where: tuple[Path, str],
    ) -> None:
        self.frame.append(frame)
        self.ltwh.append(ltwh)
        self.score.append(score)
        self.cls.append(cls)
        self.where.append(where)


def _frame_of_name(file: Path, stem: str, frame_names: Mapping[str, int] | None) -> int:
    """The frame a per-image file (or COCO image) belongs to, by its name."""
    if frame_names is not None:
        k = frame_names.get(stem)
        if k is None:
            raise DetectionsError(
                file,
                f"no image named {stem!r} in the flight's frames folder (per-image "
                "detections are named after their images)",
            )
        return k
    m = _TRAILING_NUMBER.search(stem)
    if m is None:
        raise DetectionsError(
            file,
            f"no frame number at the end of the name {stem!r} (NAME_12 is frame 12, as "
            "ultralytics names the labels of a video's frames)",
        )
    n = int(m.group(1))
    if n < 1:
        raise DetectionsError(
            file,
            f"frame number {n} in the name {stem!r}: frames count from 1 (ultralytics names "
            "a video's labels NAME_1, NAME_2, ...); for a folder of images the image names "
            "give the frames",
        )
    return n


def _number(s: Any, file: Path, where: str, what: str) -> float:
    try:
        v = float(s)
    except (TypeError, ValueError):
        raise DetectionsError(file, f"{where}: {what} is not a number: {str(s)[:40]!r}") from None
    if not math.isfinite(v):
        raise DetectionsError(file, f"{where}: {what} is {v}")
    return v


def _class_id(s: Any, file: Path, where: str) -> int:
    v = _number(s, file, where, "the class")
    if v != round(v) or v < 0:
        raise DetectionsError(file, f"{where}: the class {v:g} is not an id (0, 1, ...)")
    return int(v)


# --- YOLO ----------------------------------------------------------------------------------


def read_yolo(
    path: Path,
    image_size: tuple[int, int] | None,
    frame_names: Mapping[str, int] | None = None,
    classes: str | Path | None = None,
) -> tuple[_Rows, ClassTable]:
    """Read a YOLO label folder (module docstring); returns rows and the class table."""
    if not path.exists():
        raise DetectionsError(path, "YOLO label folder not found")
    if not path.is_dir():
        raise DetectionsError(
            path,
            "YOLO detections are a folder of per-frame .txt files (ultralytics' labels/), "
            "not one file",
        )
    if image_size is None:
        raise DetectionsError(
            path,
            "YOLO boxes are normalised to the image: the image size is needed (the flight's "
            "video gives it; eyesky track: --video or --width/--height)",
        )
    folder = path
    if not any(folder.glob("*.txt")) and (folder / "labels").is_dir():
        folder = folder / "labels"  # an ultralytics run folder: runs/detect/predict/
    names_file = folder / "classes.txt"
    files = sorted(p for p in folder.glob("*.txt") if p.name != "classes.txt")
    if classes is None:
        classes = names_file if names_file.is_file() else "coco"
    table = class_table(classes)
    width, height = image_size
    rows = _Rows()
    for file in files:
        frame = _frame_of_name(file, file.stem, frame_names)
        text = file.read_text(encoding="utf-8", errors="replace")
        for lineno, line in enumerate(text.splitlines(), start=1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            where = f"line {lineno}"
            if len(parts) not in (5, 6):
                hint = (
                    " (a segmentation polygon or oriented box: eyesky reads boxes)"
                    if len(parts) > 6
                    else ""
                )
                raise DetectionsError(
                    file,
                    f"{where}: expected 'class cx cy w h [conf]', got {len(parts)} values{hint}",
                )
            cls = _class_id(parts[0], file, where)
            cx, cy, w, h = (_number(p, file, where, "a box value") for p in parts[1:5])
            if not all(-_NORM_SLACK <= v <= 1.0 + _NORM_SLACK for v in (cx, cy, w, h)):
                raise DetectionsError(
                    file,
                    f"{where}: box {cx:g} {cy:g} {w:g} {h:g} is not normalised to 0..1 "
                    "(YOLO txt divides by the image size; pixel boxes: use mot or coco)",
                )
            score = _number(parts[5], file, where, "the confidence") if len(parts) == 6 else 1.0
            ltwh = ((cx - w / 2) * width, (cy - h / 2) * height, w * width, h * height)
            rows.add(frame, ltwh, score, cls, (file, where))
    return rows, table


# --- COCO ----------------------------------------------------------------------------------


def _load_json(path: Path) -> Any:
    if not path.is_file():
        raise DetectionsError(path, "detection file not found")
    try:
        return json.loads(path.read_text(encoding="utf-8", errors="replace"))
    except json.JSONDecodeError as e:
        raise DetectionsError(path, f"not valid JSON (line {e.lineno}: {e.msg})") from None


def _bbox(a: Any, path: Path, where: str) -> tuple[float, float, float, float]:
    if not isinstance(a, Sequence) or isinstance(a, str) or len(a) != 4:
        raise DetectionsError(path, f"{where}: 'bbox' must be [x, y, width, height]")
    x, y, w, h = (_number(v, path, where, "a bbox value") for v in a)
    return x, y, w, h


def read_coco(
    path: Path,
    frame_names: Mapping[str, int] | None = None,
    classes: str | Path | None = None,
) -> tuple[_Rows, ClassTable]:
    """Read a COCO dataset or results json (module docstring)."""
    data = _load_json(path)
    rows = _Rows()
    anns: list[Any]
    if isinstance(data, list):
        anns, frames_of_image = data, None
        if data and isinstance(data[0], dict) and "x_min" in data[0]:
            raise DetectionsError(
                path,
                "rows with x_min/y_min/x_max/y_max: a supervision JSONSink file (format "
                "supervision), not COCO",
            )
        table = class_table(classes if classes is not None else "coco", coco_ids=True)
    elif isinstance(data, dict):
        listed = data.get("annotations")
        if not isinstance(listed, list):
            raise DetectionsError(
                path, "no 'annotations' list (a COCO dataset json, or a list of results)"
            )
        anns = listed
        frames_of_image = _coco_images(path, data.get("images"), frame_names)
        cats = data.get("categories")
        if classes is not None:
            table = class_table(classes, coco_ids=True)
        elif isinstance(cats, list) and cats:
            table = _coco_categories(path, cats)
        else:
            table = class_table("coco", coco_ids=True)
    else:
        raise DetectionsError(path, "expected a COCO dataset (an object) or a results list")
    for i, a in enumerate(anns):
        where = f"annotation {i + 1}"
        if not isinstance(a, dict):
            raise DetectionsError(path, f"{where}: expected an object, got {type(a).__name__}")
        for key in ("image_id", "bbox"):
            if key not in a:
                raise DetectionsError(path, f"{where}: no {key!r}")
        if a.get("iscrowd") or a.get("ignore"):
            continue  # a crowd or ignored region, not one object
        image = a["image_id"]
        if frames_of_image is not None:
            _check_image_id(image, path, where, "image_id")
            if image not in frames_of_image:
                raise DetectionsError(path, f"{where}: image_id {image!r} is not in 'images'")
            frame: float = frames_of_image[image]
        else:
            frame = _number(image, path, where, "image_id (the frame number)")
        cat = a.get("category_id")
        cls = None if cat is None else _class_id(cat, path, where)
        score = _number(a["score"], path, where, "the score") if "score" in a else 1.0
        rows.add(frame, _bbox(a["bbox"], path, where), score, cls, (path, where))
    return rows, table


def _coco_images(
    path: Path, images: Any, frame_names: Mapping[str, int] | None
) -> dict[Any, int] | None:
    """image id -> frame, by each image's file name; None without an images table."""
    if images is None:
        return None
    if not isinstance(images, list):
        raise DetectionsError(path, "'images' must be a list")
    out: dict[Any, int] = {}
    for i, im in enumerate(images):
        if not isinstance(im, dict) or "id" not in im or "file_name" not in im:
            raise DetectionsError(path, f"image {i + 1}: needs 'id' and 'file_name'")
        name = Path(str(im["file_name"]))
        _check_image_id(im["id"], path, f"image {i + 1}", "id")
        try:
            out[im["id"]] = _frame_of_name(path, name.stem, frame_names)
        except DetectionsError as e:
            raise DetectionsError(path, f"image {i + 1} ({name}): {e.problem}") from None
    return out


def _check_image_id(v: Any, path: Path, where: str, key: str) -> None:
    """An image id is a number or a name: a list or an object can key no image."""
    if isinstance(v, list | dict):
        raise DetectionsError(
            path, f"{where}: {key!r} must be a number or a string, not a {type(v).__name__}"
        )


def _coco_categories(path: Path, cats: list[Any]) -> ClassTable:
    names: dict[int, str] = {}
    for i, c in enumerate(cats):
        if not isinstance(c, dict) or "id" not in c or "name" not in c:
            raise DetectionsError(path, f"category {i + 1}: needs 'id' and 'name'")
        names[_class_id(c["id"], path, f"category {i + 1}")] = str(c["name"])
    return ClassTable(names, "its categories")


# --- supervision ---------------------------------------------------------------------------

_SV_BOX = ("x_min", "y_min", "x_max", "y_max")


def read_supervision(path: Path, classes: str | Path | None = None) -> tuple[_Rows, ClassTable]:
    """Read ``sv.CSVSink`` / ``sv.JSONSink`` rows (module docstring)."""
    if not path.is_file():
        raise DetectionsError(path, "detection file not found")
    suffix = path.suffix.lower()
    records: list[tuple[str, Mapping[str, Any]]]
    if suffix == ".json":
        data = _load_json(path)
        if not isinstance(data, list) or not all(isinstance(r, dict) for r in data):
            raise DetectionsError(path, "expected a list of rows (sv.JSONSink writes one)")
        records = [(f"row {i + 1}", r) for i, r in enumerate(data)]
    elif suffix == ".csv":
        with open(path, encoding="utf-8", errors="replace", newline="") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            records = [(f"line {i + 2}", r) for i, r in enumerate(reader)]
        missing = [c for c in _SV_BOX if c not in header]
        if missing:
            raise DetectionsError(
                path,
                f"no {', '.join(missing)} column in the header line (sv.CSVSink writes "
                "x_min,y_min,x_max,y_max,class_id,confidence,tracker_id,...)",
            )
    else:
        raise DetectionsError(
            path, f"a supervision sink file is .csv or .json, not {path.suffix or 'no suffix'}"
        )
    table = class_table(classes if classes is not None else "coco")
    rows = _Rows()
    for where, r in records:
        for c in _SV_BOX:
            if c not in r:
                raise DetectionsError(path, f"{where}: no {c!r}")
        if _given(r.get("frame_index")):
            frame = _number(r["frame_index"], path, where, "frame_index") + 1.0
        elif _given(r.get("frame")):
            frame = _number(r["frame"], path, where, "frame")
            if frame == 0:
                raise DetectionsError(
                    path,
                    f"{where}: frame 0: eyesky's frames count from 1; name a 0-based index "
                    "'frame_index' (custom_data={'frame_index': i})",
                )
        else:
            raise DetectionsError(
                path,
                f"{where}: no frame_index or frame: append each frame's detections with "
                "custom_data={'frame_index': i} (0-based) or {'frame': k} (1-based)",
            )
        x0, y0, x1, y1 = (_number(r[c], path, where, c) for c in _SV_BOX)
        name = r.get("class_name")
        cls: int | str | None
        if _given(name):
            cls = str(name)
        elif _given(r.get("class_id")):
            cls = _class_id(r["class_id"], path, where)
        else:
            cls = None
        conf = r.get("confidence")
        score = _number(conf, path, where, "confidence") if _given(conf) else 1.0
        rows.add(frame, (x0, y0, x1 - x0, y1 - y0), score, cls, (path, where))
    return rows, table


def _given(v: Any) -> bool:
    return v is not None and not (isinstance(v, str) and not v.strip())


# --- common: classes, checks, duplicates ---------------------------------------------------


def finish(
    path: Path, rows: _Rows, table: ClassTable, max_frame: int, max_px: float
) -> tuple[Boxes, int]:
    """Map classes, check every box, drop exact repeats: (boxes, repeats dropped)."""
    n = len(rows.frame)
    category = np.full(n, -1, np.int64)
    keep = np.ones(n, bool)
    dropped: Counter[str] = Counter()
    if not table.keep_all:
        cats = table.categories
        for i, c in enumerate(rows.cls):
            if c is None:
                continue  # no class given: unknown, kept as a MOT file's boxes are
            if isinstance(c, str):
                cat, name = category_of_name(c), c
            elif c in cats:
                cat, name = cats[c], table.names[c]
            else:
                file, where = rows.where[i]
                raise DetectionsError(
                    file,
                    f"{where}: class {c} is not one of {table.what} (give the class names: "
                    "detections.classes / --detections-classes)",
                )
            if cat is None:
                keep[i] = False
                dropped[name] += 1
            else:
                category[i] = int(cat)
    if dropped:
        logger.warning(
            "%s: %d boxes of classes that are no eyesky category dropped (%s)",
            path,
            sum(dropped.values()),
            ", ".join(f"{k}: {v}" for k, v in dropped.most_common(5)),
        )
    frame = np.asarray(rows.frame, float).reshape(-1)
    ltwh = np.asarray(rows.ltwh, float).reshape(-1, 4)
    score = np.asarray(rows.score, float).reshape(-1)
    for i in range(n):
        if not keep[i]:
            continue
        file, where = rows.where[i]
        f = frame[i]
        if f != round(f) or not 1 <= f <= max_frame:
            raise DetectionsError(file, f"{where}: frame {f:g} is not an integer in 1..{max_frame}")
        l, t, w, h = ltwh[i]
        if not (w > 0 and h > 0):
            raise DetectionsError(file, f"{where}: box width and height must be positive")
        if np.any(np.abs(ltwh[i]) > max_px):
            raise DetectionsError(file, f"{where}: box beyond {max_px:g} px")
    frame, ltwh, score, category = frame[keep], ltwh[keep], score[keep], category[keep]
    kept_where = [w for w, k in zip(rows.where, keep, strict=True) if k]
    table_ = np.column_stack([frame, ltwh, score, category])
    repeats = 0
    if len(table_) > 1:
        _, first = np.unique(table_, axis=0, return_index=True)
        if len(first) < len(table_):
            idx = np.sort(first)
            dup = np.setdiff1d(np.arange(len(table_)), idx)
            repeats = len(dup)
            file, w0 = kept_where[int(dup[0])]
            logger.warning(
                "%s: %d boxes repeat an earlier box exactly (first: %s %s); dropped",
                path,
                repeats,
                file.name,
                w0,
            )
            frame, ltwh, score, category = frame[idx], ltwh[idx], score[idx], category[idx]
    order = np.argsort(frame, kind="stable")
    boxes = Boxes.from_arrays(
        frame=frame[order], ltwh=ltwh[order], score=score[order], category=category[order]
    )
    return boxes, repeats
