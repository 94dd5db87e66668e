"""Typed records passed between stages (readers -> frontend -> backend -> writers).

Arrays carry their shapes and units in the field docs.  Records are frozen: a stage returns new
records and never mutates its input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


class Category(IntEnum):
    """VisDrone-MOT object categories (FORMATS.md): the ids of the detection and ground-truth
    files; 0 and 11 are ignored regions / others, ``UNKNOWN`` (-1) anything else (e.g. -1 in
    MOT files, a false positive of the fault model).

    An ``int`` (``Category.CAR == 4``), so the id arrays of :class:`Boxes` hold them as they
    are.  The VisDrone name (``label``, e.g. ``"awning-tricycle"``) is for the files that
    write names: ``tracks.txt``, ``objects.csv``, ``measurements.jsonl``.
    """

    UNKNOWN = -1
    IGNORED = 0
    PEDESTRIAN = 1
    PEOPLE = 2
    BICYCLE = 3
    CAR = 4
    VAN = 5
    TRUCK = 6
    TRICYCLE = 7
    AWNING_TRICYCLE = 8
    BUS = 9
    MOTOR = 10
    OTHERS = 11

    @property
    def label(self) -> str:
        """The VisDrone name: ``"car"``, ``"awning-tricycle"``, ``"unknown"``."""
        return self.name.lower().replace("_", "-")

    @classmethod
    def of(cls, category: int | str | Category) -> Category:
        """A category from its id or its VisDrone name; ``UNKNOWN`` for anything else."""
        if isinstance(category, str):
            return _CATEGORY_OF_LABEL.get(category, cls.UNKNOWN)
        k = int(category)
        return cls(k) if k in cls._value2member_map_ else cls.UNKNOWN


_CATEGORY_OF_LABEL: dict[str, Category] = {c.label: c for c in Category}


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics in 0-based OpenCV pixel coordinates, with OpenCV distortion."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float) -> Camera:
        """Square pixels, ``f = (w/2) / tan(hfov/2)``, principal point ((W-1)/2, (H-1)/2)."""
        f = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
        return cls(width, height, float(f), float(f), (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def K(self) -> Array:
        """3×3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(abs(d) > 0.0 for d in self.distortion)

    def undistort_points(self, uv: ArrayLike) -> Array:
        """Distorted pixels (N, 2) -> ideal pinhole pixels (N, 2)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if not self.has_distortion or len(uv) == 0:
            return uv.copy()
        import cv2

        out = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, np.array(self.distortion), P=self.K)
        return out.reshape(-1, 2)

    def rays(self, uv: ArrayLike) -> Array:
        """Pixels (N, 2) -> unit viewing rays in the camera optical frame (N, 3)."""
        uv = self.undistort_points(uv)
        d = np.stack(
            [(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy, np.ones(len(uv))],
            axis=1,
        )
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def project(self, cam_p: ArrayLike) -> Array:
        """Points in the optical frame (N, 3) [m] -> pixels (N, 2) (no distortion; z>0 assumed)."""
        p = np.atleast_2d(np.asarray(cam_p, dtype=float))
        return np.stack(
            [self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1
        )


@dataclass(frozen=True)
class TimeSeries:
    """Samples of a vector signal on one clock.

    ``t``: (N,) seconds, strictly increasing.  ``values``: (N, D).  ``columns``: D names.
    ``angular``: indices of columns that are angles [rad]; they are interpolated on the unit
    circle and returned wrapped to (-pi, pi].
    """

    t: Array
    values: Array
    columns: tuple[str, ...]
    angular: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.values.ndim != 2 or self.values.shape != (len(self.t), len(self.columns)):
            raise ValueError(
                f"TimeSeries values must be (N={len(self.t)}, D={len(self.columns)}), "
                f"got {self.values.shape}"
            )
        if len(self.t) > 1 and not np.all(np.diff(self.t) > 0):
            raise ValueError("TimeSeries times must be strictly increasing")

    def __len__(self) -> int:
        return len(self.t)

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def column(self, name: str) -> Array:
        """The (N,) samples of one column."""
        return self.values[:, self.columns.index(name)]

    def at(self, times: ArrayLike) -> Array:
        """Linear interpolation at ``times`` (M,) -> (M, D); NaN outside [start, end]."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        out = np.empty((len(times), len(self.columns)))
        if len(self.t) == 0:
            out[:] = np.nan
            return out
        for j in range(len(self.columns)):
            v = self.values[:, j]
            if j in self.angular:
                u = np.unwrap(v)
                r = np.interp(times, self.t, u)
                out[:, j] = np.angle(np.exp(1j * r))
            else:
                out[:, j] = np.interp(times, self.t, v)
        outside = (times < self.t[0] - 1e-9) | (times > self.t[-1] + 1e-9)
        out[outside] = np.nan
        return out

    def between(self, t0: float, t1: float) -> TimeSeries:
        """The samples with ``t0 <= t <= t1``."""
        m = (self.t >= t0) & (self.t <= t1)
        return replace(self, t=self.t[m], values=self.values[m])


@dataclass(frozen=True)
class GeoPoint:
    """A geodetic point: latitude, longitude [deg, WGS84], altitude [m above MSL]."""

    lat: float
    lon: float
    alt: float

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.lat, self.lon, self.alt)


@dataclass(frozen=True)
class Telemetry:
    """What a flight log holds, on the log's own clock (FORMATS.md: .tlog unix s, .bin TimeUS/1e6).

    - ``baro``: columns ("alt", "pressure"): altitude above the reference [m], pressure [hPa].
    - ``attitude``: columns ("roll", "pitch", "yaw") [rad], body FRD w.r.t. NED (angular).
    - ``gps``: 3D fixes only; columns ("east", "north", "up", "lat", "lon", "alt",
      "satellites", "hdop"): ENU [m] about ``home``, lat/lon [deg], alt [m MSL].
    - ``gps_velocity``: the GPS's velocity over ground, columns ("east", "north", "up") [m/s]
      in the local ENU world; "up" is NaN where the log has no vertical speed.
    - ``home``: the world origin (HOME_POSITION, else the first 3D fix); None without GPS.
    - ``camera_triggers``: (K,) times of CAMERA_TRIGGER messages [s].
    - ``gimbal``: the camera gimbal's angles where the log has them (``MOUNT_STATUS``,
      ``GIMBAL_DEVICE_ATTITUDE_STATUS``, dataflash ``MNT``/``GIMB``), columns ("roll",
      "pitch", "yaw") [rad]: roll and pitch about the horizon, yaw relative to the vehicle's
      heading: the mount angles of mount mode ``gimbal`` (angular).
    """

    source: Path
    baro: TimeSeries | None
    attitude: TimeSeries | None
    gps: TimeSeries | None
    home: GeoPoint | None
    camera_triggers: Array = field(default_factory=lambda: np.zeros(0))
    gps_velocity: TimeSeries | None = None
    gimbal: TimeSeries | None = None

    @property
    def start(self) -> float:
        """Earliest sample time of any kind [s]."""
        s = [x.start for x in (self.baro, self.attitude, self.gps) if x is not None and len(x)]
        return min(s) if s else float("nan")

    @property
    def end(self) -> float:
        """Latest sample time of any kind [s]."""
        e = [x.end for x in (self.baro, self.attitude, self.gps) if x is not None and len(x)]
        return max(e) if e else float("nan")

    @property
    def duration(self) -> float:
        return self.end - self.start


#: The sensors a fault can be of: the log's kinds, the log as a whole (its clock, its end),
#: the camera (the images, as the VO sees them) and the detector.
FaultSensor = Literal["baro", "attitude", "gps", "telemetry", "camera", "detections"]
#: ``missing``: no samples (none in the log, or the log starts late / ends early);
#: ``dropout``: a gap between samples; ``step``: the readings jump and stay off (baro, yaw);
#: ``jump``: positions jump off the track and back (GPS); ``clock_offset``: the camera
#: triggers disagree with ``first_frame_time``; ``vo_lost``: frames the VO could not track;
#: ``frozen``: a frame repeating the one before; ``overexposed``: mostly saturated;
#: ``low_detail``: far less sharp than the frames before (blur, ground without texture);
#: ``burst``: far more detections than usual; ``no_baseline``: the camera turning without
#: moving (a hover while yawing): the VO can triangulate nothing new.
FaultKind = Literal[
    "missing",
    "dropout",
    "step",
    "jump",
    "clock_offset",
    "vo_lost",
    "frozen",
    "overexposed",
    "low_detail",
    "burst",
    "no_baseline",
]


@dataclass(frozen=True)
class SensorFault:
    """A stretch of the flight where a sensor was missing or wrong (``summary.json``'s
    ``faults``): ``start_s``, ``end_s`` [s] video time (frame k at (k - 1)/fps), clipped to
    the video; ``detail``: one line for a person."""

    sensor: FaultSensor
    kind: FaultKind
    start_s: float
    end_s: float
    detail: str = ""


def bottom_centre(ltwh: ArrayLike) -> Array:
    """(N, 2) pixel of each (N, 4) ltwh box's bottom-centre (the footpoint, paper Sec. 3.4)."""
    b = np.asarray(ltwh, dtype=float).reshape(-1, 4)
    return np.stack([b[:, 0] + b[:, 2] / 2.0, b[:, 1] + b[:, 3]], axis=1)


@dataclass(frozen=True)
class Boxes:
    """A table of image boxes over frames: detections, ground truth or tracker output.

    ``frame``: (N,) 1-based frame numbers.  ``id``: (N,) track id (-1 for detections).
    ``ltwh``: (N, 4) bb_left, bb_top, bb_width, bb_height [px].  ``score``: (N,) confidence.
    ``category``: (N,) VisDrone category number (-1 unknown).  ``visibility``: (N,) in [0, 1]
    (NaN unknown).  ``world``: (N, 3) east, north, up [m] (NaN where no 3D estimate).
    ``interpolated``: (N,) bool, a tracker's box with no detection behind it (a gap filled).
    """

    frame: IntArray
    id: IntArray
    ltwh: Array
    score: Array
    category: IntArray
    visibility: Array
    world: Array
    interpolated: NDArray[np.bool_]

    @classmethod
    def empty(cls) -> Boxes:
        return cls.from_arrays(frame=np.zeros(0, np.int64), ltwh=np.zeros((0, 4)))

    @classmethod
    def from_arrays(
        cls,
        frame: ArrayLike,
        ltwh: ArrayLike,
        id: ArrayLike | None = None,
        score: ArrayLike | None = None,
        category: ArrayLike | None = None,
        visibility: ArrayLike | None = None,
        world: ArrayLike | None = None,
        interpolated: ArrayLike | None = None,
    ) -> Boxes:
        """Build from whatever columns exist; missing ones get their neutral defaults."""
        frame = np.asarray(frame, dtype=np.int64).reshape(-1)
        n = len(frame)
        ltwh = np.asarray(ltwh, dtype=float).reshape(n, 4)

        def col(x: ArrayLike | None, fill: float, dtype: type) -> np.ndarray:
            if x is None:
                return np.full(n, fill, dtype=dtype)
            return np.asarray(x, dtype=dtype).reshape(n)

        w = np.full((n, 3), np.nan) if world is None else np.asarray(world, float).reshape(n, 3)
        return cls(
            frame=frame,
            id=col(id, -1, np.int64),
            ltwh=ltwh,
            score=col(score, 1.0, np.float64),
            category=col(category, -1, np.int64),
            visibility=col(visibility, np.nan, np.float64),
            world=w,
            interpolated=col(interpolated, False, np.bool_),
        )

    @classmethod
    def concat(cls, parts: list[Boxes]) -> Boxes:
        """Stack box tables in order."""
        if not parts:
            return cls.empty()
        return cls(
            frame=np.concatenate([p.frame for p in parts]),
            id=np.concatenate([p.id for p in parts]),
            ltwh=np.concatenate([p.ltwh for p in parts]).reshape(-1, 4),
            score=np.concatenate([p.score for p in parts]),
            category=np.concatenate([p.category for p in parts]),
            visibility=np.concatenate([p.visibility for p in parts]),
            world=np.concatenate([p.world for p in parts]).reshape(-1, 3),
            interpolated=np.concatenate([p.interpolated for p in parts]),
        )

    def __len__(self) -> int:
        return len(self.frame)

    def select(self, mask: ArrayLike) -> Boxes:
        """Rows where ``mask`` (bool (N,) or indices) holds."""
        m = np.asarray(mask)
        return Boxes(
            frame=self.frame[m],
            id=self.id[m],
            ltwh=self.ltwh[m],
            score=self.score[m],
            category=self.category[m],
            visibility=self.visibility[m],
            world=self.world[m],
            interpolated=self.interpolated[m],
        )

    def in_frame(self, k: int) -> Boxes:
        """The rows of frame ``k``."""
        return self.select(self.frame == k)

    def by_frame(self) -> dict[int, Boxes]:
        """Frame number -> its rows, in one pass (for loops over a whole flight)."""
        if len(self) == 0:
            return {}
        order = np.argsort(self.frame, kind="stable")
        fr = self.frame[order]
        starts = np.flatnonzero(np.r_[True, fr[1:] != fr[:-1]])
        ends = np.r_[starts[1:], len(fr)]
        return {int(fr[s]): self.select(order[s:e]) for s, e in zip(starts, ends, strict=True)}

    @property
    def frames(self) -> IntArray:
        """Sorted unique frame numbers."""
        return np.unique(self.frame)

    @property
    def bottom_centre(self) -> Array:
        """(N, 2) pixel of each box's bottom-centre (the footpoint, paper Sec. 3.4)."""
        return bottom_centre(self.ltwh)

    def with_world(self, world: ArrayLike) -> Boxes:
        return replace(self, world=np.asarray(world, dtype=float).reshape(len(self), 3))

    def with_ids(self, ids: ArrayLike) -> Boxes:
        return replace(self, id=np.asarray(ids, dtype=np.int64).reshape(len(self)))


@dataclass(frozen=True)
class Trajectory:
    """Camera poses over time: ``world_T_cam``.

    ``t``: (N,) [s] (video time in outputs).  ``world_p_cam``: (N, 3) [m].
    ``world_q_cam``: (N, 4) unit quaternions, x y z w (TUM order).
    """

    t: Array
    world_p_cam: Array
    world_q_cam: Array

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def from_matrices(
        cls, t: ArrayLike, world_R_cam: ArrayLike, world_p_cam: ArrayLike
    ) -> Trajectory:
        from scipy.spatial.transform import Rotation

        R = np.asarray(world_R_cam, dtype=float).reshape(-1, 3, 3)
        q = Rotation.from_matrix(R).as_quat()  # x y z w
        return cls(
            np.asarray(t, float).reshape(-1), np.asarray(world_p_cam, float).reshape(-1, 3), q
        )

    @property
    def world_R_cam(self) -> Array:
        """(N, 3, 3) rotation matrices."""
        from scipy.spatial.transform import Rotation

        if len(self) == 0:
            return np.zeros((0, 3, 3))
        return Rotation.from_quat(self.world_q_cam).as_matrix()


# --- the frontend's and the tracker's outputs: what the estimator is given per frame ---
# (also what ``measurements.jsonl`` stores, one JSON line per frame, so a run can be
# re-optimised without its video: ``eyesky reoptimize``)


# The readers below raise ValueError naming the key for a record of the wrong shape or type
# (eyesky.io.outputs.read_measurements adds the file and line).  JSON has no NaN: the writer
# stores a non-finite number as null, so null reads back as NaN inside an array.


def _json_float(x: Any, what: str) -> float:
    """A JSON number (or null: NaN) as float; ValueError naming ``what`` otherwise."""
    if x is None:
        return math.nan
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise ValueError(f"{what}: expected a number, got {_short(x)}")
    try:
        return float(x)
    except OverflowError:
        raise ValueError(f"{what}: number out of range") from None


def _json_int(x: Any, what: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise ValueError(f"{what}: expected an integer, got {_short(x)}")
    return x


def _json_floats(x: Any, shape: tuple[int, ...], what: str) -> Array:
    """A nested JSON list of exactly ``shape`` numbers (null: NaN) as an array."""

    def walk(v: Any, dims: tuple[int, ...]) -> list[Any] | float:
        if not dims:
            return _json_float(v, what)
        if not isinstance(v, list) or len(v) != dims[0]:
            size = "x".join(map(str, shape))
            raise ValueError(f"{what}: expected {size} numbers, got {_short(x)}")
        return [walk(e, dims[1:]) for e in v]

    return np.array(walk(x, shape), dtype=float).reshape(shape)


def _json_list(d: dict[str, Any], key: str) -> list[Any]:
    v = d.get(key)
    if v is None:
        return []
    if not isinstance(v, list):
        raise ValueError(f"{key}: expected a list, got {_short(v)}")
    return v


def _json_key(d: Any, key: str, what: str = "") -> Any:
    if not isinstance(d, dict):
        raise ValueError(f"{what or 'record'}: expected a JSON object, got {_short(d)}")
    if key not in d:
        raise ValueError(f"missing key '{what + '.' if what else ''}{key}'")
    return d[key]


def _short(x: Any) -> str:
    from eyesky._validate import short_repr

    return short_repr(x, 60)


def _arr(x: Any, shape: tuple[int, ...], what: str = "value") -> Array | None:
    if x is None:
        return None
    a = _json_floats(x, shape, what)
    return a if np.all(np.isfinite(a)) else None


def _num(x: Any, what: str = "value") -> float | None:
    v = _json_float(x, what)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class TrackObservation:
    """One tracked box in one frame.

    ``category``: a :class:`Category` (an id or a VisDrone name is converted to one).
    ``uv``: (2,) the box's bottom-centre pixel, undistorted (the footpoint, paper Sec. 3.4).
    ``ltwh``: (4,) the box [px].  ``region``: the ground region under it (0 = take-off ground).
    ``interpolated``: the box measures nothing in this frame's image: the tracker filled it
    into a gap (no detection behind it), or the image repeats the one before (a stalled
    camera); the estimator steps the object's motion through it without a footpoint.
    """

    id: int
    category: Category
    uv: Array
    ltwh: Array
    score: float
    region: int = 0
    interpolated: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "category", Category.of(self.category))

    def to_json(self) -> list[Any]:
        return [
            self.id,
            self.category.label,
            *self.uv.tolist(),
            *self.ltwh.tolist(),
            self.score,
            self.region,
            int(self.interpolated),
        ]

    @classmethod
    def from_json(cls, a: Any, what: str = "track") -> TrackObservation:
        """From ``[id, category, u, v, l, t, w, h, score, region, interpolated]`` (the last
        0 or 1; files without it, written before it existed, read as measured boxes);
        ValueError if malformed."""
        if not isinstance(a, list) or len(a) not in (10, 11):
            raise ValueError(
                f"{what}: expected [id, category, u, v, l, t, w, h, score, region, "
                f"interpolated], got {_short(a)}"
            )
        if len(a) == 11 and (isinstance(a[10], bool) or a[10] not in (0, 1)):
            raise ValueError(f"{what}: interpolated must be 0 or 1, got {_short(a[10])}")
        if not isinstance(a[1], str | int) or isinstance(a[1], bool):
            raise ValueError(f"{what}: category must be a name or an id, got {_short(a[1])}")
        return cls(
            _json_int(a[0], f"{what} id"),
            Category.of(a[1]),
            _json_floats(a[2:4], (2,), f"{what} uv"),
            _json_floats(a[4:8], (4,), f"{what} ltwh"),
            _json_float(a[8], f"{what} score"),
            _json_int(a[9], f"{what} region"),
            len(a) == 11 and a[10] == 1,
        )


@dataclass(frozen=True)
class GroundObservation:
    """A local ground plane seen from the camera: up-normal ``cam_n`` (3,) in the optical frame
    and the camera's height above the plane ``height`` [m]; ``covariance`` (3, 3) of
    (normal tangent ×2 [rad], height [m]) or None for the configured default."""

    region: int
    cam_n: Array
    height: float
    covariance: Array | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "region": self.region,
            "cam_n": self.cam_n.tolist(),
            "height": self.height,
            "covariance": None if self.covariance is None else self.covariance.tolist(),
        }

    @classmethod
    def from_json(cls, d: Any, what: str = "ground") -> GroundObservation:
        """From ``{region, cam_n, height, covariance}``; ValueError naming a bad key."""
        region = _json_int(_json_key(d, "region", what), f"{what}.region")
        cov = d.get("covariance")
        return cls(
            region,
            _json_floats(_json_key(d, "cam_n", what), (3,), f"{what}.cam_n"),
            _json_float(_json_key(d, "height", what), f"{what}.height"),
            None if cov is None else _json_floats(cov, (3, 3), f"{what}.covariance"),
        )


@dataclass(frozen=True)
class RelativePose:
    """Visual odometry between the previous frame and this one: ``prev_T_cur`` (4, 4) of the
    camera, ``covariance`` (6, 6) in gtsam's Pose3 tangent order [rot (rad); trans (m)]."""

    prev_T_cur: Array
    covariance: Array

    def to_json(self) -> dict[str, Any]:
        return {"prev_T_cur": self.prev_T_cur.tolist(), "covariance": self.covariance.tolist()}

    @classmethod
    def from_json(cls, d: Any, what: str = "vo") -> RelativePose:
        """From ``{prev_T_cur, covariance}``; ValueError naming a bad key."""
        return cls(
            _json_floats(_json_key(d, "prev_T_cur", what), (4, 4), f"{what}.prev_T_cur"),
            _json_floats(_json_key(d, "covariance", what), (6, 6), f"{what}.covariance"),
        )


@dataclass(frozen=True)
class VelocityFix:
    """One GPS velocity fix: its video time ``time`` [s] and ``world_v`` (3,) [m/s] in the ENU
    world; ``world_v[2]`` (up) is NaN where the log has no vertical speed."""

    time: float
    world_v: Array

    def to_json(self) -> list[Any]:
        return [self.time, *(None if not math.isfinite(x) else float(x) for x in self.world_v)]

    @classmethod
    def from_json(cls, a: Any, what: str = "gps_velocity") -> VelocityFix:
        """From ``[time, east, north, up]`` (null: NaN); ValueError naming a bad entry."""
        v = _json_floats(a, (4,), what)
        if not math.isfinite(v[0]):
            raise ValueError(f"{what}: expected a finite time, got null")
        return cls(float(v[0]), v[1:4])


@dataclass(frozen=True)
class FrameMeasurements:
    """Everything measured at one frame (video time ``time`` [s]).

    ``world_R_cam``: (3, 3) camera orientation from the logged attitude and the mount, or None.
    ``baro_alt``: barometric height above its zero [m] or None.  ``gps_enu``: (3,) [m] or None.
    ``gps_velocity``: the GPS velocity fixes since the previous frame (each fix is in one
    frame only: :func:`eyesky.io.flight.velocity_fixes_at_frames`).
    """

    frame: int
    time: float
    world_R_cam: Array | None
    baro_alt: float | None
    gps_enu: Array | None
    tracks: tuple[TrackObservation, ...] = ()
    vo: RelativePose | None = None
    ground: tuple[GroundObservation, ...] = field(default_factory=tuple)
    gps_velocity: tuple[VelocityFix, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "frame": self.frame,
            "time": self.time,
            "world_R_cam": None if self.world_R_cam is None else self.world_R_cam.tolist(),
            "baro_alt": self.baro_alt,
            "gps_enu": None if self.gps_enu is None else self.gps_enu.tolist(),
            "tracks": [t.to_json() for t in self.tracks],
            "vo": None if self.vo is None else self.vo.to_json(),
            "ground": [g.to_json() for g in self.ground],
            "gps_velocity": [v.to_json() for v in self.gps_velocity],
        }

    @classmethod
    def from_json(cls, d: Any) -> FrameMeasurements:
        """From one ``measurements.jsonl`` record; ValueError naming the bad key (``frame``
        and ``time`` are required, the rest may be null or absent)."""
        frame = _json_int(_json_key(d, "frame"), "frame")
        if frame < 1:
            raise ValueError(f"frame: expected a frame number >= 1, got {frame}")
        time = _json_float(_json_key(d, "time"), "time")
        if not math.isfinite(time):
            raise ValueError("time: expected a finite number, got null")
        vo = d.get("vo")
        return cls(
            frame=frame,
            time=time,
            world_R_cam=_arr(d.get("world_R_cam"), (3, 3), "world_R_cam"),
            baro_alt=_num(d.get("baro_alt"), "baro_alt"),
            gps_enu=_arr(d.get("gps_enu"), (3,), "gps_enu"),
            tracks=tuple(
                TrackObservation.from_json(t, f"tracks[{i}]")
                for i, t in enumerate(_json_list(d, "tracks"))
            ),
            vo=None if vo is None else RelativePose.from_json(vo),
            ground=tuple(
                GroundObservation.from_json(g, f"ground[{i}]")
                for i, g in enumerate(_json_list(d, "ground"))
            ),
            gps_velocity=tuple(
                VelocityFix.from_json(v, f"gps_velocity[{i}]")
                for i, v in enumerate(_json_list(d, "gps_velocity"))
            ),
        )


# --- the camera pose from telemetry (the mount applied; see eyesky.frames.camera_state) ---


@dataclass(frozen=True)
class Mount:
    """Camera mount angles [rad] and mode (``gimbal`` or ``fixed``), see :mod:`eyesky.frames`."""

    mode: str
    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True)
class CameraState:
    """The camera pose at one instant, from telemetry.

    ``world_R_cam``: (3, 3); ``world_p_cam``: (3,) [m].

    ``valid``: False when a needed telemetry kind had no sample at this time.
    """

    world_R_cam: Array
    world_p_cam: Array
    valid: bool


# --- the estimator's outputs (what the run folder's writers write) ---


@dataclass(frozen=True)
class ObjectState:
    """One object at one frame, as estimated.

    ``category``: a :class:`Category` (an id or a VisDrone name is converted to one);
    ``world_p``: (3,) ground point [m]; ``covariance``: (3, 3) [m²] or None; ``velocity``: (3,)
    [m/s]; ``range_m``: camera centre -> object [m]; ``ltwh``/``score``: the tracked box.
    """

    id: int
    category: Category
    world_p: Array
    covariance: Array | None
    velocity: Array
    range_m: float
    ltwh: Array
    score: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "category", Category.of(self.category))


@dataclass(frozen=True)
class GroundPlane:
    """A ground region's plane: up-normal ``world_n`` (3,), a point on it ``world_point`` (3,),
    ``covariance`` (3, 3) of (tilt about east, tilt about north [rad], height [m]) or None."""

    region: int
    world_n: Array
    world_point: Array
    covariance: Array | None


@dataclass(frozen=True)
class FrameEstimate:
    """The estimate of one frame when it became final."""

    frame: int
    time: float
    world_T_cam: Array | None  # (4, 4)
    objects: tuple[ObjectState, ...]
    ground: tuple[GroundPlane, ...] = ()
    yaw_bias: float | None = None  # the compass's yaw bias [rad] as estimated then, or None


@dataclass(frozen=True)
class EstimatorSummary:
    """The joint estimator's counters for ``summary.json`` (update times [ms] per keyframe)."""

    recoveries: int
    vo_rejected: int
    update_ms_median: float | None
    update_ms_p99: float | None
    yaw_bias_deg: float | None = None  # the compass's yaw bias as estimated (logged − true)
