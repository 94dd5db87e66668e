"""The files of a run folder (FORMATS.md "A run"), written as the run goes and read back.

``tracks.txt``, ``objects.csv``, ``camera.tum`` and ``measurements.jsonl`` are appended frame by
frame and flushed, so a run that is killed keeps every frame already written; ``summary.json``
is rewritten atomically (temp file + rename) as the run progresses.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO, TypeVar, cast, get_args

import numpy as np

from eyesky.errors import EyeskyError
from eyesky.frames import enu_to_geodetic
from eyesky.io._cut import drop_cut_line, split_last_line
from eyesky.io.checks import InputWarnings
from eyesky.io.detections import format_track_row
from eyesky.records import (
    Boxes,
    Camera,
    Category,
    EstimatorSummary,
    FrameEstimate,
    FrameMeasurements,
    GeoPoint,
    GroundPlane,
    SensorFault,
    Trajectory,
)
from eyesky.regions import cell_extent

logger = logging.getLogger(__name__)
T = TypeVar("T")

OBJECTS_HEADER = (
    "frame,time,id,class,east,north,up,sigma_east,sigma_north,sigma_up,range_m,lat,lon,alt"
)
OBJECTS_3D_HEADER = "frame,id,class,east,north,up"


# --- TUM trajectories --------------------------------------------------------------------------


def format_tum_row(t: float, p: np.ndarray, q: np.ndarray) -> str:
    """``time tx ty tz qx qy qz qw``."""
    return f"{t:.6f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}\n"


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write a TUM trajectory (world_T_cam; time = video time)."""
    with open(path, "w", encoding="utf-8") as f:
        for i in range(len(traj)):
            f.write(format_tum_row(float(traj.t[i]), traj.world_p_cam[i], traj.world_q_cam[i]))


def _read_bytes(path: Path) -> bytes:
    """A run file's bytes (read whole: its last line may be cut, :mod:`eyesky.io._cut`), or
    one line naming it."""
    try:
        return path.read_bytes()
    except OSError as e:
        raise EyeskyError(path, f"cannot read the file ({e.strerror})") from None


def _tum_row_whole(line: bytes) -> bool:
    """Whether a TUM file's last line, without its newline, is whole: blank, a comment, or 8
    finite numbers with a unit quaternion (within 1e-3: a ``qw`` cut to its first digits,
    ``0.9`` of ``0.92387953``, still reads as a number, and would turn the camera)."""
    try:
        s = line.decode("utf-8").split("#")[0]
        a = np.array([float(x) for x in s.split()])
    except ValueError:
        return False
    if a.size == 0:
        return True
    return (
        a.size == 8 and bool(np.all(np.isfinite(a))) and bool(abs(np.linalg.norm(a[4:]) - 1) < 1e-3)
    )


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file (``#`` comments allowed).

    A last line cut short by a killed run (no newline, not a pose with a unit quaternion) is
    dropped with a warning (:mod:`eyesky.io._cut`); a bad line elsewhere is an error."""
    path = Path(path)
    if not path.is_file():
        raise EyeskyError(path, "trajectory file not found")
    data = _read_bytes(path)
    head, last, k = split_last_line(data)
    if last and not _tum_row_whole(last):
        drop_cut_line(path, k)
        data = head
    if not data.strip():  # a run killed before its first pose (loadtxt would warn)
        return Trajectory(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4)))
    try:
        a = np.loadtxt(io.BytesIO(data), comments="#", ndmin=2)
    except ValueError as e:
        raise EyeskyError(path, f"not a TUM trajectory ({e})") from None
    if a.size == 0:
        return Trajectory(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4)))
    if a.shape[1] != 8:
        raise EyeskyError(path, f"TUM rows have 8 columns (t x y z qx qy qz qw), got {a.shape[1]}")
    if not np.all(np.isfinite(a)):
        raise EyeskyError(path, "trajectory holds NaN or infinite values")
    norm = np.linalg.norm(a[:, 4:8], axis=1, keepdims=True)
    bad = ~(norm[:, 0] > 1e-6)
    if bad.any():  # normalised, it would be NaN
        raise EyeskyError(
            path, f"pose {int(np.flatnonzero(bad)[0]) + 1}: quaternion qx qy qz qw of zero length"
        )
    q = a[:, 4:8] / norm
    return Trajectory(a[:, 0].copy(), a[:, 1:4].copy(), q)


# --- ground-truth 3D object positions ----------------------------------------------------------


def write_objects_3d(path: str | Path, boxes: Boxes) -> None:
    """``gt/objects_3d.csv``: frame,id,class,east,north,up (class as a VisDrone name)."""
    order = np.lexsort((boxes.id, boxes.frame))
    with open(path, "w", encoding="utf-8") as f:
        f.write(OBJECTS_3D_HEADER + "\n")
        for i in order:
            e, n, u = boxes.world[i]
            f.write(
                f"{boxes.frame[i]},{boxes.id[i]},{Category.of(boxes.category[i]).label},"
                f"{e:.4f},{n:.4f},{u:.4f}\n"
            )


def read_objects_3d(path: str | Path) -> dict[tuple[int, int], tuple[str, np.ndarray]]:
    """``gt/objects_3d.csv`` -> {(frame, id): (class, (3,) east,north,up)}."""
    path = Path(path)
    if not path.is_file():
        raise EyeskyError(path, "objects_3d.csv not found")
    out: dict[tuple[int, int], tuple[str, np.ndarray]] = {}
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise EyeskyError(path, f"not UTF-8 text (byte {e.start})") from None
    with io.StringIO(text, newline="") as f:
        reader = csv.DictReader(f)
        need = set(OBJECTS_3D_HEADER.split(","))
        if reader.fieldnames is None or not need <= set(reader.fieldnames):
            raise EyeskyError(path, f"header must hold {OBJECTS_3D_HEADER}")
        for k, row in enumerate(reader, start=2):
            try:
                key = (int(row["frame"]), int(row["id"]))
                xyz = np.array([float(row["east"]), float(row["north"]), float(row["up"])])
            except (TypeError, ValueError):
                raise EyeskyError(path, f"line {k}: bad number") from None
            out[key] = (row["class"], xyz)
    return out


def attach_world(boxes: Boxes, objects: dict[tuple[int, int], tuple[str, np.ndarray]]) -> Boxes:
    """Ground-truth boxes with their ``world`` column filled from objects_3d (NaN if absent)."""
    world = np.full((len(boxes), 3), np.nan)
    for i in range(len(boxes)):
        hit = objects.get((int(boxes.frame[i]), int(boxes.id[i])))
        if hit is not None:
            world[i] = hit[1]
    return boxes.with_world(world)


# --- objects.csv -------------------------------------------------------------------------------


@dataclass(frozen=True)
class ObjectEstimate:
    """One row of ``objects.csv``: an object's estimated ground point at one frame.

    ``world_p_obj``: (3,) east, north, up [m]; ``sigma``: (3,) 1-σ [m] (NaN unknown);
    ``range_m``: camera centre -> object [m]; ``geodetic``: (lat, lon, alt) or None.
    """

    frame: int
    time: float
    id: int
    category: str
    world_p_obj: np.ndarray
    sigma: np.ndarray
    range_m: float
    geodetic: tuple[float, float, float] | None = None


def _f(x: float, digits: int = 3) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def format_object_row(o: ObjectEstimate) -> str:
    lat, lon, alt = o.geodetic if o.geodetic is not None else (math.nan, math.nan, math.nan)
    e, n, u = o.world_p_obj
    se, sn, su = o.sigma
    return (
        f"{o.frame},{o.time:.4f},{o.id},{o.category},{_f(e)},{_f(n)},{_f(u)},"
        f"{_f(se)},{_f(sn)},{_f(su)},{_f(o.range_m)},{_f(lat, 8)},{_f(lon, 8)},{_f(alt)}\n"
    )


def _num(s: str | None) -> float:
    return float(s) if s not in ("", None) else math.nan


def _object_row(r: dict[str, Any]) -> ObjectEstimate:
    """One ``objects.csv`` row (a dict by header name) -> :class:`ObjectEstimate`; a bad value
    raises ``ValueError`` or ``TypeError``."""
    geo = None
    if r["lat"] not in ("", None):
        geo = (_num(r["lat"]), _num(r["lon"]), _num(r["alt"]))
    return ObjectEstimate(
        frame=int(r["frame"]),
        time=float(r["time"]),
        id=int(r["id"]),
        category=r["class"],
        world_p_obj=np.array([_num(r["east"]), _num(r["north"]), _num(r["up"])]),
        sigma=np.array([_num(r["sigma_east"]), _num(r["sigma_north"]), _num(r["sigma_up"])]),
        range_m=_num(r["range_m"]),
        geodetic=geo,
    )


def read_objects(path: str | Path) -> list[ObjectEstimate]:
    """Read ``objects.csv`` back (empty fields -> NaN / None).

    A last line cut short by a killed run (no newline, not a full row) is dropped with a
    warning (:mod:`eyesky.io._cut`); a bad line elsewhere is an error."""
    path = Path(path)
    if not path.is_file():
        raise EyeskyError(path, "objects.csv not found")
    data = _read_bytes(path)
    head, last, k_last = split_last_line(data)
    if not head:  # the header alone (or nothing): read as it is
        head, last = data, b""
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as e:
        raise EyeskyError(path, f"not UTF-8 text (byte {e.start})") from None
    out = []
    with io.StringIO(text, newline="") as f:
        reader = csv.DictReader(f)
        names = reader.fieldnames
        if names is None or ",".join(names) != OBJECTS_HEADER:
            raise EyeskyError(path, f"header must be {OBJECTS_HEADER}")
        for k, r in enumerate(reader, start=2):
            try:
                out.append(_object_row(r))
            except (TypeError, ValueError):
                raise EyeskyError(path, f"line {k}: bad value") from None
    if last:
        try:  # a cut row: short of fields, or a value cut to nothing a number reads
            fields = next(csv.reader([last.decode("utf-8").rstrip("\r")]), [])
            if len(fields) != len(names):
                raise ValueError("a short row")
            out.append(_object_row(dict(zip(names, fields, strict=True))))
        except (TypeError, ValueError, csv.Error):  # UnicodeDecodeError is a ValueError
            drop_cut_line(path, k_last)
    return out


# --- ground.json: the ground map -----------------------------------------------------------------

GroundModel = Literal["flat", "local_planes"]
#: The axes of a plane's ``covariance``, in order (FORMATS.md "ground.json").
GROUND_COVARIANCE_AXES = ("tilt_east_rad", "tilt_north_rad", "height_m")


def _is_number(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _json_number(d: dict[str, Any], key: str) -> float:
    """``d[key]`` as a finite float, else ``ValueError`` naming the key."""
    if key not in d:
        raise ValueError(f"{key} is missing")
    x = d[key]
    if not _is_number(x) or not math.isfinite(x):
        raise ValueError(f"{key} must be a finite number, got {x!r}")
    return float(x)


def _json_numbers(x: object, n: int, key: str) -> list[float]:
    """``x`` as a list of ``n`` finite numbers, else ``ValueError`` naming the key."""
    if (
        not isinstance(x, list)
        or len(x) != n
        or not all(_is_number(v) and math.isfinite(v) for v in x)
    ):
        raise ValueError(f"{key} must be a list of {n} finite numbers, got {x!r}")
    return [float(v) for v in x]


def _finite(x: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``x`` as a read-only float copy of ``shape`` with finite values, else ``ValueError``."""
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be finite numbers of shape {shape}") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite numbers of shape {shape}, got {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class GroundPlaneRecord:
    """One plane of ``ground.json``: a ground region's plane over a span of video time.

    - ``region``: 0 the take-off ground, else a 12 m world cell
      (:func:`eyesky.frontend.ground.region_of`; its cell: :func:`~eyesky.frontend.ground.
      cell_extent`);
    - ``t_start``, ``t_end``: the video time span the plane holds for [s];
    - ``normal``: (3,) float64 unit up-normal, world ENU (normalised and turned up, n_up >= 0,
      on construction: a plane's normal and its negation are the same plane);
    - ``point``: (3,) float64 a world point on the plane, ENU [m];
    - ``covariance``: (3, 3) float64 over ``GROUND_COVARIANCE_AXES`` — tilt about east, tilt
      about north [rad] (about the plane's own axes: x the east direction projected on the
      plane, y = normal × x), height along the normal [m] — or None (unknown);
    - ``extent``: ``(east_min, north_min, east_max, north_max)`` [m] of the area the plane
      covers, or None: everywhere.

    The plane is ``normal · (x - point) = 0``: ``up(e, n) = point_up - (n_e (e - point_e)
    + n_n (n - point_n)) / n_up``.  Bad values raise ``ValueError``.
    """

    region: int
    t_start: float
    t_end: float
    normal: np.ndarray
    point: np.ndarray
    covariance: np.ndarray | None = None
    extent: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.region, bool) or not isinstance(self.region, int | np.integer):
            raise ValueError(f"region must be an integer, got {self.region!r}")
        if self.region < 0:
            raise ValueError(f"region must be >= 0, got {self.region}")
        object.__setattr__(self, "region", int(self.region))
        t0, t1 = float(self.t_start), float(self.t_end)
        if not (math.isfinite(t0) and math.isfinite(t1)) or t1 < t0:
            raise ValueError(f"t_start {t0} .. t_end {t1} is not a finite, ordered time span")
        object.__setattr__(self, "t_start", t0)
        object.__setattr__(self, "t_end", t1)
        n = _finite(self.normal, (3,), "normal")
        norm = float(np.linalg.norm(n))
        if norm == 0.0:
            raise ValueError("normal must not be zero")
        n = n / norm if n[2] >= 0.0 else -n / norm
        n.setflags(write=False)
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "point", _finite(self.point, (3,), "point"))
        if self.covariance is not None:
            object.__setattr__(self, "covariance", _finite(self.covariance, (3, 3), "covariance"))
        if self.extent is not None:
            e = tuple(float(v) for v in _finite(self.extent, (4,), "extent"))
            if e[2] < e[0] or e[3] < e[1]:
                raise ValueError(
                    f"extent {list(e)} must be (east_min, north_min, east_max, north_max)"
                )
            object.__setattr__(self, "extent", e)

    @property
    def height(self) -> float:
        """The up of :attr:`point` [m] (``ground.json``'s ``height``)."""
        return float(self.point[2])

    def up_at(self, east: np.ndarray, north: np.ndarray) -> np.ndarray:
        """The plane's up [m] above world (east, north) [m] (broadcast); inf where vertical."""
        n, p = self.normal, self.point
        with np.errstate(divide="ignore", invalid="ignore"):
            return (
                p[2] - (n[0] * (np.asarray(east) - p[0]) + n[1] * (np.asarray(north) - p[1])) / n[2]
            )

    def to_json(self) -> dict[str, Any]:
        """The plane as ``ground.json`` writes it (FORMATS.md)."""
        return {
            "region": self.region,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "normal": self.normal.tolist(),
            "point": self.point.tolist(),
            "height": self.height,
            "covariance": None if self.covariance is None else self.covariance.tolist(),
            "covariance_axes": list(GROUND_COVARIANCE_AXES),
            "extent": None if self.extent is None else list(self.extent),
        }

    @classmethod
    def from_json(cls, d: Any) -> GroundPlaneRecord:
        """A plane from its ``ground.json`` object; ``ValueError`` naming the bad key.

        ``covariance`` and ``extent`` may be absent (None); ``height``, when present, must be
        ``point``'s up; keys this version does not know are ignored.
        """
        if not isinstance(d, dict):
            raise ValueError(f"a plane must be a JSON object, got {type(d).__name__}")
        region = d.get("region")
        if not isinstance(region, int) or isinstance(region, bool):
            raise ValueError(f"region must be an integer, got {region!r}")
        point = _json_numbers(d.get("point"), 3, "point")
        if "height" in d:
            h = _json_number(d, "height")
            if abs(h - point[2]) > 1e-6:
                raise ValueError(f"height {h} is not the up of point {point}")
        axes = d.get("covariance_axes", list(GROUND_COVARIANCE_AXES))
        if axes != list(GROUND_COVARIANCE_AXES):
            raise ValueError(
                f"covariance_axes must be {list(GROUND_COVARIANCE_AXES)}, got {axes!r}"
            )
        cov = d.get("covariance")
        if cov is not None:
            if not isinstance(cov, list) or len(cov) != 3:
                raise ValueError(f"covariance must be null or 3 rows of 3 numbers, got {cov!r}")
            cov = [_json_numbers(row, 3, "covariance row") for row in cov]
        extent = d.get("extent")
        if extent is not None:
            extent = tuple(_json_numbers(extent, 4, "extent"))
        return cls(
            region=region,
            t_start=_json_number(d, "t_start"),
            t_end=_json_number(d, "t_end"),
            normal=np.array(_json_numbers(d.get("normal"), 3, "normal")),
            point=np.array(point),
            covariance=None if cov is None else np.array(cov),
            extent=extent,
        )


@dataclass(frozen=True)
class GroundMap:
    """``ground.json``: the ground model of a run and its planes.

    ``model``: ``"flat"`` (one level plane, region 0, everywhere) or ``"local_planes"`` (a
    plane per region the estimator holds, each over its cell).
    """

    model: GroundModel
    planes: tuple[GroundPlaneRecord, ...] = ()

    def __post_init__(self) -> None:
        if self.model not in get_args(GroundModel):
            raise ValueError(
                f"model must be one of {list(get_args(GroundModel))}, got {self.model!r}"
            )
        planes = tuple(self.planes)
        for k, p in enumerate(planes):
            if not isinstance(p, GroundPlaneRecord):
                raise ValueError(f"plane {k} is a {type(p).__name__}, not a GroundPlaneRecord")
        object.__setattr__(self, "planes", planes)

    @classmethod
    def flat(cls, up: float, t_start: float, t_end: float) -> GroundMap:
        """The flat model: the level plane ``up`` [m] (region 0) everywhere over the span [s]."""
        plane = GroundPlaneRecord(
            0, t_start, t_end, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, up])
        )
        return cls("flat", (plane,))

    def to_json(self) -> dict[str, Any]:
        return {"model": self.model, "planes": [p.to_json() for p in self.planes]}

    @classmethod
    def from_json(cls, d: Any) -> GroundMap:
        """The map from ``ground.json``'s object; ``ValueError`` naming the plane and key."""
        if not isinstance(d, dict):
            raise ValueError(f"must be a JSON object, got {type(d).__name__}")
        model = d.get("model")
        if model not in get_args(GroundModel):
            raise ValueError(f"model must be one of {list(get_args(GroundModel))}, got {model!r}")
        planes = d.get("planes")
        if not isinstance(planes, list):
            raise ValueError(f"planes must be a list, got {planes!r}")
        out = []
        for k, p in enumerate(planes):
            try:
                out.append(GroundPlaneRecord.from_json(p))
            except ValueError as e:
                raise ValueError(f"plane {k}: {e}") from None
        return cls(cast(GroundModel, model), tuple(out))


def ground_map(
    planes: tuple[GroundPlane, ...],
    times: np.ndarray,
    cell_m: float,
    ground_height: float = 0.0,
    flat: bool = False,
) -> GroundMap:
    """``ground.json`` over the video times ``times`` [s]: the estimator's latest planes, each
    over its region's cell of side ``cell_m`` [m] (the take-off ground, region 0, everywhere);
    the flat ground at up ``ground_height`` [m] when ``flat`` or there are no planes.  A plane
    with a non-finite value is left out (logged), a non-finite covariance written as unknown."""
    t0, t1 = (float(times[0]), float(times[-1])) if len(times) else (0.0, 0.0)
    records = []
    for p in () if flat else planes:
        if not (np.all(np.isfinite(p.world_n)) and np.all(np.isfinite(p.world_point))):
            logger.warning("ground region %d: non-finite plane, not written", p.region)
            continue
        cov = p.covariance
        records.append(
            GroundPlaneRecord(
                p.region,
                t0,
                t1,
                p.world_n,
                p.world_point,
                cov if cov is not None and np.all(np.isfinite(cov)) else None,
                None if p.region == 0 else cell_extent(p.region, cell_m),
            )
        )
    if not records:
        return GroundMap.flat(ground_height, t0, t1)
    return GroundMap("local_planes", tuple(records))


def write_ground(path: str | Path, ground: GroundMap) -> None:
    """Write ``ground.json`` atomically (temp file + rename)."""
    write_json_atomic(path, ground.to_json())


def read_ground(path: str | Path) -> GroundMap:
    """Read ``ground.json``; :class:`EyeskyError` naming the file and the problem if bad."""
    return _read_record(path, GroundMap.from_json, "a ground map")


def _read_record(path: str | Path, from_json: Callable[[Any], T], what: str) -> T:
    """A JSON file through a record's ``from_json``; its ``ValueError`` as one clear line."""
    data = read_json(path)
    try:
        return from_json(data)
    except ValueError as e:
        raise EyeskyError(path, f"not {what}: {e}") from None


# --- ground.json, summary.json, measurements.jsonl ---------------------------------------------


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write JSON through a temp file + rename, so a reader never sees half a file."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, default=_json_default, allow_nan=False)
        f.write("\n")
    os.replace(tmp, path)


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def clean_json(x: Any) -> Any:
    """NaN/inf -> None recursively (JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: clean_json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean_json(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean_json(x.tolist())
    if isinstance(x, float | np.floating) and not math.isfinite(float(x)):
        return None
    return x


def read_json(path: str | Path) -> Any:
    path = Path(path)
    if not path.is_file():
        raise EyeskyError(path, "file not found")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise EyeskyError(path, f"not valid JSON (line {e.lineno}: {e.msg})") from None


def read_measurements(path: str | Path) -> Iterator[dict[str, Any]]:
    """Yield the per-frame measurement records of ``measurements.jsonl`` as JSON objects, each
    checked (:func:`read_frame_measurements` gives them parsed)."""
    for d, _ in _measurement_records(path):
        yield d


def read_frame_measurements(path: str | Path) -> list[FrameMeasurements]:
    """The per-frame :class:`FrameMeasurements` of ``measurements.jsonl``, each parsed once."""
    return [m for _, m in _measurement_records(path)]


def _measurement_records(path: str | Path) -> Iterator[tuple[dict[str, Any], FrameMeasurements]]:
    """The records of ``measurements.jsonl``, raw and parsed, each checked.

    A last line cut short by a killed run (no newline, not JSON) is dropped with a warning
    (:mod:`eyesky.io._cut`); a bad line elsewhere is an error naming the line and the key
    (:meth:`FrameMeasurements.from_json`).  Records must come in frame order with increasing
    times (the writer's order): a record repeating an earlier frame is dropped with a warning
    (a run appended twice), one going back in frame or time is an error (the file was edited
    or concatenated out of order; sorting it would hide that).
    """
    path = Path(path)
    if not path.is_file():
        raise EyeskyError(path, "measurements file not found")
    lines = _read_bytes(path).split(b"\n")
    cut_last = bool(lines) and lines[-1] != b""  # no newline after the last line
    last: tuple[int, float] | None = None  # frame, time of the last record yielded
    seen: set[int] = set()
    repeated: list[int] = []
    for k, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            d = json.loads(raw.decode("utf-8"))
        except (ValueError, RecursionError) as e:  # not UTF-8, JSONDecodeError, 5000 digits
            if k == len(lines) and cut_last:
                drop_cut_line(path, k)
                break
            if isinstance(e, UnicodeDecodeError):
                raise EyeskyError(path, f"line {k}: not UTF-8 text") from None
            raise EyeskyError(path, f"line {k}: not valid JSON") from None
        try:
            m = FrameMeasurements.from_json(d)
        except ValueError as e:
            raise EyeskyError(path, f"line {k}: not a measurement record: {e}") from None
        if m.frame in seen:
            repeated.append(m.frame)
            continue
        if last is not None and m.frame < last[0]:
            raise EyeskyError(
                path,
                f"line {k}: frame {m.frame} after frame {last[0]} (records must be in frame order)",
            )
        if last is not None and not m.time > last[1]:
            raise EyeskyError(
                path, f"line {k}: time {m.time} s of frame {m.frame} is not after {last[1]} s"
            )
        last = (m.frame, m.time)
        seen.add(m.frame)
        yield d, m
    if repeated:
        logger.warning(
            "%s: %d records repeat an earlier frame (first: frame %d); dropped, the first kept",
            path,
            len(repeated),
            repeated[0],
        )


class RunWriter:
    """Streams a run's per-frame outputs to ``out_dir`` (FORMATS.md "A run").

    Use as a context manager; :meth:`frame` appends one frame's tracks, objects, camera pose
    and measurements and flushes; :meth:`summary` rewrites ``summary.json`` atomically.
    """

    def __init__(self, out_dir: str | Path) -> None:
        self.out = Path(out_dir)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise EyeskyError(self.out, f"cannot create output folder ({e.strerror})") from None
        self._files: dict[str, TextIO] = {}
        for name in ("tracks.txt", "objects.csv", "camera.tum", "measurements.jsonl"):
            self._files[name] = open(self.out / name, "w", encoding="utf-8")
        self._files["objects.csv"].write(OBJECTS_HEADER + "\n")
        self._files["objects.csv"].flush()  # a killed run still leaves a parseable file
        self.frames_written = 0
        #: the frame number of the last estimate written (0: none yet)
        self.last_frame = 0
        #: the ground planes of the last estimate that carried any
        self.ground_planes: tuple[GroundPlane, ...] = ()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def frame(
        self,
        tracks: Boxes,
        objects: list[ObjectEstimate],
        camera: tuple[float, np.ndarray, np.ndarray] | None,
        measurements: dict[str, Any] | None,
    ) -> None:
        """Append one frame.  ``camera``: (time, world_p_cam (3,), world_q_cam (4,) xyzw)."""
        ft = self._files["tracks.txt"]
        for i in range(len(tracks)):
            ft.write(
                format_track_row(
                    int(tracks.frame[i]),
                    int(tracks.id[i]),
                    tracks.ltwh[i],
                    float(tracks.score[i]),
                    tracks.world[i],
                )
            )
        fo = self._files["objects.csv"]
        for o in objects:
            fo.write(format_object_row(o))
        if camera is not None and np.all(np.isfinite(camera[1])) and np.all(np.isfinite(camera[2])):
            self._files["camera.tum"].write(format_tum_row(camera[0], camera[1], camera[2]))
        if measurements is not None:
            self._files["measurements.jsonl"].write(
                json.dumps(clean_json(measurements), default=_json_default) + "\n"
            )
        for f in self._files.values():
            f.flush()
        self.frames_written += 1

    def estimate(self, fe: FrameEstimate, home: GeoPoint | None) -> None:
        """Append one final frame estimate: its tracks (``tracks.txt``), objects with 3D
        (``objects.csv``; lat/lon/alt when ``home`` is known) and camera (``camera.tum``)."""
        objs = fe.objects
        world = np.array([o.world_p for o in objs]).reshape(-1, 3)
        boxes = Boxes.from_arrays(
            frame=np.full(len(objs), fe.frame),
            ltwh=np.array([o.ltwh for o in objs]).reshape(-1, 4),
            id=[o.id for o in objs],
            score=[o.score for o in objs],
            category=[int(o.category) for o in objs],
            world=world,
        )
        geo = enu_to_geodetic(world, home.as_tuple()) if home is not None and len(world) else None
        rows = [
            ObjectEstimate(
                frame=fe.frame,
                time=fe.time,
                id=o.id,
                category=o.category.label,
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
        self.frame(boxes, rows, cam, None)
        self.last_frame = fe.frame
        if fe.ground:
            self.ground_planes = tuple(fe.ground)

    def measurement(self, m: FrameMeasurements) -> None:
        """Append one frame's measurements to ``measurements.jsonl`` and flush."""
        self.measurements(m.to_json())

    def measurements(self, record: dict[str, Any]) -> None:
        """Append one frame's measurement record to ``measurements.jsonl`` and flush."""
        f = self._files["measurements.jsonl"]
        f.write(json.dumps(clean_json(record), default=_json_default) + "\n")
        f.flush()

    def ground(self, ground: GroundMap) -> None:
        write_ground(self.out / "ground.json", ground)

    def summary(self, summary: RunSummary) -> None:
        write_summary(self.out / "summary.json", summary)

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files = {}


# --- summary.json: what a run did -----------------------------------------------------------

RunStatus = Literal["running", "complete", "failed", "interrupted"]


@dataclass(frozen=True)
class TelemetrySummary:
    """What the flight log held: its path, samples per kind, home (lat, lon, alt) or None;
    ``clock_correction_s``: what frame 1's log time was moved by from ``first_frame_time``
    (the camera triggers', :attr:`eyesky.io.flight.Flight.clock_correction_s`) [s]."""

    source: str
    baro: int
    attitude: int
    gps: int
    home: tuple[float, float, float] | None
    frames_without_telemetry: int
    clock_correction_s: float = 0.0


@dataclass(frozen=True)
class ComponentsSummary:
    """Which components ran (None: off).  ``detector``: the detector that made the run's
    ``detections.txt`` (None: the flight's detection file was used)."""

    vo: str | None
    ground: str | None
    vo_frames_lost: int
    tracker: str
    localizer: str
    camera: str
    detector: str | None = None


@dataclass(frozen=True)
class RunSummary:
    """``summary.json`` (FORMATS.md "A run"): how far a run got, what ran, how fast.

    ``timings_s``: seconds per stage plus ``total``; ``summary.json`` adds ``fps`` (frames per
    second end to end and per stage), ``ms_per_frame`` (per stage and in total) and
    ``last_frame`` (= ``frames_written``, the last frame written).  ``eyesky run`` and ``eyesky
    reoptimize`` write it; ``source_run`` and ``seconds_per_minute_of_flight`` are reoptimize's.
    """

    flight: str
    status: RunStatus
    mode: str
    frames_done: int
    frames_total: int
    frames_written: int
    tracks: int
    camera: Camera
    config: dict[str, Any]
    timings_s: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    detections: int | None = None
    telemetry: TelemetrySummary | None = None
    components: ComponentsSummary | None = None
    estimator: EstimatorSummary | None = None
    source_run: str | None = None
    seconds_per_minute_of_flight: float | None = None
    eyesky_version: str = ""
    warnings: InputWarnings | None = None
    faults: tuple[SensorFault, ...] = ()

    def to_json(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["faults"] = [dataclasses.asdict(f) for f in self.faults]
        for name in ("camera", "telemetry", "components", "estimator", "warnings"):
            v = d[name]
            d[name] = None if v is None else dataclasses.asdict(v)
        if d["telemetry"] is not None and d["telemetry"]["home"] is not None:
            d["telemetry"]["home"] = list(d["telemetry"]["home"])
        d["camera"]["distortion"] = list(self.camera.distortion)
        d["last_frame"] = self.frames_written
        total = self.timings_s.get("total", 0.0)
        done = self.frames_done
        stages = {k: v for k, v in self.timings_s.items() if k not in ("load", "total")}
        d["fps"] = {
            "end_to_end": done / total if total > 0 else None,
            **{k: (done / v if v > 0 else None) for k, v in stages.items()},
        }
        # where the time goes, as the benchmarks print it (a stage in a worker process: its
        # busy time there, so the stages may add up to more than the whole)
        d["ms_per_frame"] = {
            k: (1e3 * v / done if done > 0 else None) for k, v in {**stages, "total": total}.items()
        }
        for name in ("source_run", "seconds_per_minute_of_flight"):
            if d[name] is None:
                del d[name]
        return d

    @classmethod
    def from_json(cls, d: Any) -> RunSummary:
        """The summary from ``summary.json``'s object; ``ValueError`` naming the bad key."""
        if not isinstance(d, dict):
            raise ValueError(f"must be a JSON object, got {type(d).__name__}")
        if "camera" not in d:
            raise ValueError("no camera intrinsics (run made by an older eyesky?)")
        try:
            cam = d["camera"]
            camera = Camera(**{**cam, "distortion": tuple(cam.get("distortion", ()))})
        except (TypeError, KeyError) as e:
            raise ValueError(f"bad camera entry ({e})") from None

        def sub(name: str, kind: type) -> Any:
            v = d.get(name)
            if v is None:
                return None
            try:
                if kind is TelemetrySummary and v.get("home") is not None:
                    v = {**v, "home": tuple(float(x) for x in v["home"])}
                return kind(**v)
            except (TypeError, AttributeError) as e:
                raise ValueError(f"bad {name} entry ({e})") from None

        names = {f.name for f in dataclasses.fields(cls)} - {
            "camera",
            "telemetry",
            "components",
            "estimator",
            "warnings",
            "faults",
        }
        try:
            faults = tuple(SensorFault(**f) for f in d.get("faults") or ())
        except (TypeError, AttributeError) as e:
            raise ValueError(f"bad faults entry ({e})") from None
        try:
            return cls(
                **{k: d[k] for k in names if k in d},
                camera=camera,
                telemetry=sub("telemetry", TelemetrySummary),
                components=sub("components", ComponentsSummary),
                estimator=sub("estimator", EstimatorSummary),
                warnings=sub("warnings", InputWarnings),
                faults=faults,
            )
        except TypeError as e:
            raise ValueError(f"missing key ({e})") from None


def write_summary(path: str | Path, summary: RunSummary) -> None:
    """Write ``summary.json`` atomically (temp file + rename)."""
    write_json_atomic(path, clean_json(summary.to_json()))


def read_summary(path: str | Path) -> RunSummary:
    """Read ``summary.json``; :class:`EyeskyError` naming the file and the problem if bad."""
    return _read_record(path, RunSummary.from_json, "a run summary")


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


__all__ = [
    "GROUND_COVARIANCE_AXES",
    "GroundMap",
    "GroundModel",
    "GroundPlaneRecord",
    "ComponentsSummary",
    "ObjectEstimate",
    "RunResult",
    "RunStatus",
    "RunSummary",
    "RunWriter",
    "TelemetrySummary",
    "attach_world",
    "ground_map",
    "read_ground",
    "read_json",
    "read_frame_measurements",
    "read_measurements",
    "read_objects",
    "read_objects_3d",
    "read_summary",
    "read_tum",
    "write_ground",
    "write_json_atomic",
    "write_objects_3d",
    "write_summary",
    "write_tum",
]
