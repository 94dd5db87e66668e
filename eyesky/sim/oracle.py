"""The oracle frontend: VO and ground-plane observations made from a simulated flight's truth.

It stands in for the VO and depth/ground frontends (a later issue) so the joint estimator can
be measured alone, with noise of known size:

- **VO**: the true relative camera pose between consecutive frames (``gt/camera.tum``) times
  ``Exp(ξ)``, ``ξ ~ N(0, diag(σ_rot², σ_trans²))``, reported with that covariance.
- **Ground**: the ground is cut into square cells (``cell_m``); each cell is a region with its
  own plane, the least-squares plane of the true terrain over the cell (``gt/scene.json``).
  Every ``ground_every`` frames, each cell holding a tracked object is observed from the true
  camera, with normal noise ``σ_normal`` [rad] and height noise ``σ_height`` [m].
- **Regions of tracks**: each tracked box is matched to its ground-truth box (IoU ≥ 0.5) and
  takes the cell of the true object; an unmatched box (a false positive) takes the cell of its
  flat-ground back-projection.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from eyesky.io.detections import read_ground_truth
from eyesky.io.flight import load_flight
from eyesky.io.outputs import attach_world, read_objects_3d, read_tum
from eyesky.records import Array, Boxes, FrameMeasurements, GroundObservation, RelativePose
from eyesky.regions import region_of
from eyesky.sim.terrain import Terrain
from eyesky.tracking.iou import iou_matrix


@dataclass(frozen=True)
class OracleNoise:
    """Noise of the oracle's observations (1-σ)."""

    vo_rot: float = 0.0005  # [rad] per frame
    vo_trans: float = 0.005  # [m] per frame, plus ...
    vo_trans_rel: float = 0.01  # ... this fraction of the frame's translation
    plane_normal: float = 0.01  # [rad]
    plane_height: float = 0.05  # [m]
    cell_m: float = 12.0
    ground_every: int = 10


def _exp(xi: Array) -> Array:
    """Pose3-style Exp of [ω; ν] (small), as a 4×4 (first-order translation)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix()
    T[:3, 3] = xi[3:]
    return T


def cell_plane(terrain: Terrain, ix: int, iy: int, cell_m: float) -> tuple[Array, Array]:
    """Least-squares plane of the terrain over a cell: (unit up-normal (3,), centre (3,))."""
    xs = (ix + (np.arange(9) + 0.5) / 9) * cell_m
    ys = (iy + (np.arange(9) + 0.5) / 9) * cell_m
    X, Y = np.meshgrid(xs, ys)
    Z = terrain.height(X, Y)
    A = np.c_[X.ravel(), Y.ravel(), np.ones(X.size)]
    (a, b, c), *_ = np.linalg.lstsq(A, Z.ravel(), rcond=None)
    n = np.array([-a, -b, 1.0])
    n /= np.linalg.norm(n)
    cx, cy = float(X.mean()), float(Y.mean())
    return n, np.array([cx, cy, a * cx + b * cy + c])


def match_to_truth(ltwh: Array, gt_frame: Boxes | None, iou_threshold: float = 0.5) -> int | None:
    """Index of the ground-truth box (of one frame) a tracked box ``ltwh`` (4,) is, or None."""
    if gt_frame is None or len(gt_frame) == 0:
        return None
    iou = iou_matrix(np.asarray(ltwh, float)[None], gt_frame.ltwh)[0]
    j = int(np.argmax(iou))
    return j if iou[j] >= iou_threshold else None


def cell_of(region: int) -> tuple[int, int]:
    """Inverse of :func:`region_of`."""
    ix, iy = divmod(region - 1, 10000)
    return ix - 5000, iy - 5000


def add_oracle_observations(
    flight_dir: str | Path,
    frames: list[FrameMeasurements],
    rng: np.random.Generator,
    noise: OracleNoise | None = None,
) -> list[FrameMeasurements]:
    """The same measurements with oracle VO, ground observations and track regions added."""
    noise = noise or OracleNoise()
    root = Path(flight_dir)
    scene = json.loads((root / "gt" / "scene.json").read_text())
    terrain = Terrain.from_dict(scene["terrain"])
    gt = attach_world(
        read_ground_truth(root / "gt" / "gt.txt"), read_objects_3d(root / "gt" / "objects_3d.csv")
    )
    gt_by_frame = gt.by_frame()
    cams = read_tum(root / "gt" / "camera.tum")
    camera = load_flight(root).camera
    T_true = np.tile(np.eye(4), (len(cams), 1, 1))
    T_true[:, :3, :3] = cams.world_R_cam
    T_true[:, :3, 3] = cams.world_p_cam
    planes: dict[tuple[int, int], tuple[Array, Array]] = {}
    out = []
    for i, m in enumerate(frames):
        T = T_true[m.frame - 1]
        vo = None
        if i > 0 and frames[i - 1].frame == m.frame - 1:
            rel = np.linalg.inv(T_true[m.frame - 2]) @ T
            st = noise.vo_trans + noise.vo_trans_rel * float(np.linalg.norm(rel[:3, 3]))
            sig = np.r_[np.full(3, noise.vo_rot), np.full(3, st)]
            vo = RelativePose(rel @ _exp(rng.normal(0.0, sig)), np.diag(sig**2))
        g = gt_by_frame.get(m.frame)
        tracks = []
        cells = set()
        for o in m.tracks:
            j = match_to_truth(o.ltwh, g)
            world = None if j is None else g.world[j]
            if world is None:  # a false positive: where a flat ground would put it
                d = T[:3, :3] @ camera.rays(o.uv[None])[0]
                s = -T[2, 3] / d[2] if d[2] < -1e-3 else 50.0
                world = T[:3, 3] + s * d
            cell = (math.floor(world[0] / noise.cell_m), math.floor(world[1] / noise.cell_m))
            cells.add(cell)
            tracks.append(dataclasses.replace(o, region=region_of(*cell)))
        ground = []
        if (m.frame - 1) % noise.ground_every == 0:
            for cell in sorted(cells):
                if cell not in planes:
                    planes[cell] = cell_plane(terrain, *cell, noise.cell_m)
                n_w, p0 = planes[cell]
                cam_n = T[:3, :3].T @ n_w
                height = float(n_w @ (T[:3, 3] - p0))
                b = np.linalg.svd(np.eye(3) - np.outer(cam_n, cam_n))[0][:, :2]
                cam_n = cam_n + b @ rng.normal(0.0, noise.plane_normal, 2)
                cam_n /= np.linalg.norm(cam_n)
                cov = np.diag([noise.plane_normal**2] * 2 + [noise.plane_height**2])
                ground.append(
                    GroundObservation(
                        region_of(*cell),
                        cam_n,
                        height + float(rng.normal(0.0, noise.plane_height)),
                        cov,
                    )
                )
        out.append(dataclasses.replace(m, vo=vo, tracks=tuple(tracks), ground=tuple(ground)))
    return out
