"""Class tables: other detectors' class ids and names -> eyesky's VisDrone categories.

A detection file from another tool numbers its classes its own way.  A *class table* maps
each of its ids to a :class:`~eyesky.records.Category`, by the class's name:

- ``coco``: the 80 classes of COCO, as YOLO / ultralytics models number them (0-based:
  0 person, 2 car, ...), or, for COCO json, COCO's own category ids (1 person, 3 car, ...);
- ``visdrone``: the 10 VisDrone-DET classes as ultralytics' ``VisDrone.yaml`` numbers them
  (0 pedestrian, 1 people, ..., 9 motor: the VisDrone category minus one);
- a names file: an ultralytics ``data.yaml`` (``names: [..]`` or ``names: {0: ..}``) or a
  Darknet ``*.names`` / ``classes.txt`` (one name a line, line 1 is class 0).

Names match the VisDrone labels (``car``, ``awning-tricycle``; case, ``_`` and spaces
ignored) and a few synonyms (``person`` -> pedestrian, ``motorcycle``/``motorbike`` ->
motor).  A class whose name is none of these maps to no category: its boxes are dropped
(a COCO ``cup`` is not an object on the ground), as are VisDrone's ``ignored regions`` and
``others``.  ``none`` keeps every box with category -1 (unknown), as MOT files have.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from eyesky.errors import DetectionsError
from eyesky.records import Category

__all__ = [
    "COCO80_NAMES",
    "COCO_CATEGORY_IDS",
    "VISDRONE_NAMES",
    "ClassTable",
    "category_of_name",
    "class_table",
]

#: COCO's 80 detection classes in the order YOLO models number them (index = class id).
COCO80_NAMES: tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat",
    "dog", "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack",
    "umbrella", "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball",
    "kite", "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket",
    "bottle", "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple",
    "sandwich", "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair",
    "couch", "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse",
    "remote", "keyboard", "cell phone", "microwave", "oven", "toaster", "sink",
    "refrigerator", "book", "clock", "vase", "scissors", "teddy bear", "hair drier",
    "toothbrush",
)  # fmt: skip
#: COCO's own category id of each of the 80 classes (the ids of COCO json files: 1..90).
COCO_CATEGORY_IDS: tuple[int, ...] = (
    1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 27,
    28, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 46, 47, 48, 49, 50, 51, 52, 53,
    54, 55, 56, 57, 58, 59, 60, 61, 62, 63, 64, 65, 67, 70, 72, 73, 74, 75, 76, 77, 78, 79, 80,
    81, 82, 84, 85, 86, 87, 88, 89, 90,
)  # fmt: skip
#: ultralytics' VisDrone.yaml: class id k is VisDrone category k + 1.
VISDRONE_NAMES: tuple[str, ...] = tuple(Category(k).label for k in range(1, 11))

_SYNONYMS: dict[str, Category] = {
    "person": Category.PEDESTRIAN,
    "motorcycle": Category.MOTOR,
    "motorbike": Category.MOTOR,
    "ignored-regions": Category.IGNORED,
    "ignored-region": Category.IGNORED,
}


@dataclass(frozen=True)
class ClassTable:
    """A detector's classes: ``names`` (class id -> its name) and ``categories`` (class id ->
    eyesky's category, or None: none of eyesky's, its boxes are dropped); ``keep_all``: the
    ``none`` table, every box kept with category -1 whatever its class.  ``what``: the table
    in words, for messages."""

    names: dict[int, str]
    what: str
    keep_all: bool = False

    @property
    def categories(self) -> dict[int, Category | None]:
        return {k: category_of_name(v) for k, v in self.names.items()}


def category_of_name(name: str) -> Category | None:
    """The category a class name stands for; None for a name that is none of eyesky's.

    VisDrone's ignored regions and "others" are None too: they are not objects to track.
    """
    key = "-".join(str(name).strip().lower().replace("_", " ").split())
    c = _SYNONYMS.get(key, Category.of(key))
    return None if c in (Category.UNKNOWN, Category.IGNORED, Category.OTHERS) else c


def class_table(spec: str | Path, coco_ids: bool = False) -> ClassTable:
    """The class table ``spec`` names (``coco``, ``visdrone``, ``none`` or a names file).

    ``coco_ids``: number ``coco`` by COCO's category ids (COCO json) instead of YOLO's
    0-based indices.  A names file that cannot be read is a :class:`DetectionsError`
    naming it.
    """
    s = str(spec)
    if s == "none":
        return ClassTable({}, "none", keep_all=True)
    if s == "coco":
        ids = COCO_CATEGORY_IDS if coco_ids else range(len(COCO80_NAMES))
        return ClassTable(dict(zip(ids, COCO80_NAMES, strict=True)), "the 80 COCO classes")
    if s == "visdrone":
        return ClassTable(dict(enumerate(VISDRONE_NAMES)), "the 10 VisDrone classes")
    return ClassTable(read_names(Path(spec)), f"the classes of {spec}")


def read_names(path: Path) -> dict[int, str]:
    """Class names from an ultralytics ``data.yaml`` (``names:`` list or id -> name map) or
    a Darknet names file (one a line, line 1 is class 0); id -> name."""
    if not path.is_file():
        raise DetectionsError(
            path, "class names file not found (classes: coco, visdrone, none or a names file)"
        )
    text = path.read_text(encoding="utf-8", errors="replace")
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise DetectionsError(path, f"not valid YAML ({str(e).splitlines()[0]})") from None
        names = data.get("names") if isinstance(data, dict) else None
        if isinstance(names, list):
            out = dict(enumerate(names))
        elif isinstance(names, dict):
            try:
                out = {int(k): v for k, v in names.items()}
            except (TypeError, ValueError):
                raise DetectionsError(path, "names: keys must be class ids (0, 1, ...)") from None
        else:
            raise DetectionsError(path, "no 'names:' list or map of class names")
    else:
        out = dict(enumerate(s.strip() for s in text.splitlines() if s.strip()))
    if not out or not all(isinstance(v, str) and v for v in out.values()):
        raise DetectionsError(path, "expected class names (strings), one per class id")
    return out
