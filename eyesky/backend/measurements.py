"""What the frontends hand the joint estimator, one record per frame.

These records are also what ``measurements.jsonl`` stores (one JSON line per frame), so a run
can be re-optimised without its video (``eyesky reoptimize``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from eyesky.records import Array


def _arr(x: Any, shape: tuple[int, ...]) -> Array | None:
    if x is None:
        return None
    a = np.asarray(x, dtype=float).reshape(shape)
    return a if np.all(np.isfinite(a)) else None


def _num(x: Any) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


@dataclass(frozen=True)
class TrackObservation:
    """One tracked box in one frame.

    ``uv``: (2,) the box's bottom-centre pixel, undistorted (the footpoint, paper Sec. 3.4).
    ``ltwh``: (4,) the box [px].  ``region``: the ground region under it (0 = take-off ground).
    """

    id: int
    category: str
    uv: Array
    ltwh: Array
    score: float
    region: int = 0

    def to_json(self) -> list[Any]:
        return [
            self.id,
            self.category,
            *self.uv.tolist(),
            *self.ltwh.tolist(),
            self.score,
            self.region,
        ]

    @classmethod
    def from_json(cls, a: list[Any]) -> TrackObservation:
        return cls(
            int(a[0]),
            str(a[1]),
            np.array(a[2:4], float),
            np.array(a[4:8], float),
            float(a[8]),
            int(a[9]),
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
    def from_json(cls, d: dict[str, Any]) -> GroundObservation:
        cov = d.get("covariance")
        return cls(
            int(d["region"]),
            np.array(d["cam_n"], float),
            float(d["height"]),
            None if cov is None else np.array(cov, float),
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
    def from_json(cls, d: dict[str, Any]) -> RelativePose:
        return cls(np.array(d["prev_T_cur"], float), np.array(d["covariance"], float))


@dataclass(frozen=True)
class FrameMeasurements:
    """Everything measured at one frame (video time ``time`` [s]).

    ``world_R_cam``: (3, 3) camera orientation from the logged attitude and the mount, or None.
    ``baro_alt``: barometric height above its zero [m] or None.  ``gps_enu``: (3,) [m] or None.
    """

    frame: int
    time: float
    world_R_cam: Array | None
    baro_alt: float | None
    gps_enu: Array | None
    tracks: tuple[TrackObservation, ...] = ()
    vo: RelativePose | None = None
    ground: tuple[GroundObservation, ...] = field(default_factory=tuple)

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
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FrameMeasurements:
        return cls(
            frame=int(d["frame"]),
            time=float(d["time"]),
            world_R_cam=_arr(d.get("world_R_cam"), (3, 3)),
            baro_alt=_num(d.get("baro_alt")),
            gps_enu=_arr(d.get("gps_enu"), (3,)),
            tracks=tuple(TrackObservation.from_json(t) for t in d.get("tracks", [])),
            vo=None if d.get("vo") is None else RelativePose.from_json(d["vo"]),
            ground=tuple(GroundObservation.from_json(g) for g in d.get("ground", [])),
        )
