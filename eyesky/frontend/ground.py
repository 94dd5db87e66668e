"""Local ground planes under the tracked objects, from multi-view depth (paper Sec. 3.3).

Per frame (every ``every`` frames):

1. **Regions.** Each box's footpoint is back-projected onto the flat ground ``z = 0`` from the
   given camera pose; the 12 m world cell it falls in is its region (the same cells and ids as
   :mod:`eyesky.sim.oracle`, :func:`~eyesky.sim.oracle.region_of`), so the estimator sees one
   plane per cell.
2. **Depth** of the paper's ground patch beneath each box — width ``a`` (the box's width),
   height ``b/3`` (a third of its height), directly under the box — on a grid of pixels, by
   ZNCC epipolar search against earlier frames of a sliding window of ``window`` (N = 30)
   frames, depth-filtered and propagated (:mod:`eyesky.frontend.depth`).
3. **Planes.** The 3D points of a region gathered over the window (objects move, so their
   patches sweep the ground) are fitted robustly: RANSAC on three points, then least squares
   (total least squares through the inliers' centroid; the paper's Cramer's-rule solution is
   the same least squares).  The covariance comes from the inliers' scatter.  The plane is
   reported in the current camera's optical frame as a :class:`GroundObservation`: the
   up-normal ``cam_n`` (towards the camera) and the camera's height above the plane.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from eyesky.frontend._geometry import inv_T, transform
from eyesky.frontend._plane import fit_plane
from eyesky.frontend.config import GroundConfig
from eyesky.frontend.depth import patch_depths
from eyesky.frontend.vo import to_gray
from eyesky.records import Array, Boxes, Camera, GroundObservation
from eyesky.regions import cell_extent, region_cell, region_of

__all__ = [
    "GroundConfig",
    "GroundEstimator",
    "cell_extent",
    "fit_plane",
    "ground_patch_pixels",
    "region_cell",
    "region_of",
]


def ground_patch_pixels(ltwh: Array, grid: tuple[int, int], width: int, height: int) -> Array:
    """Pixels (rows·cols, 2), row-major, of the ground patch under one box (paper Sec. 3.3):
    ``x ∈ [l, l + w]``, ``y ∈ [t + h, t + h + h/3]``, clipped to the image (may be empty)."""
    l, t, w, h = (float(v) for v in ltwh)
    rows, cols = grid
    y0, y1 = t + h + 0.5, t + h + h / 3.0
    x0, x1 = l, l + w
    x0, x1 = max(x0, 8.0), min(x1, width - 9.0)
    y0, y1 = max(y0, 8.0), min(y1, height - 9.0)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((0, 2))
    xs = np.linspace(x0, x1, cols)
    ys = np.linspace(y0, y1, rows)
    X, Y = np.meshgrid(xs, ys)
    return np.c_[X.ravel(), Y.ravel()]


@dataclass
class _Frame:
    gray: np.ndarray
    world_T_cam: Array
    index: int


class GroundEstimator:
    """``observe(image, world_T_cam, boxes) -> (ground observations, region of each box)``.

    Usage::

        ground = GroundEstimator(camera)
        for k, frame in enumerate(frames):
            obs, regions = ground.observe(frame.image, world_T_cam[k], boxes_of[k])

    ``world_T_cam``: the camera pose (VO or the estimator's), metric, in an ENU world whose
    ``z = 0`` is the take-off ground (flat back-projection of footpoints to pick regions).
    """

    def __init__(self, camera: Camera, config: GroundConfig | None = None) -> None:
        self.camera = camera
        self.config = config or GroundConfig()
        self._frames: deque[_Frame] = deque(maxlen=max(self.config.offsets) + 1)
        self._points: dict[int, deque[tuple[int, Array]]] = {}
        self._k = -1
        self._rng = np.random.default_rng(self.config.seed)
        self.timing_s = 0.0  # cumulative seconds spent in depth and plane fitting

    def regions(self, world_T_cam: Array, boxes: Boxes) -> np.ndarray:
        """Region id (N,) of each box: its footpoint's flat-ground cell (0 where the ray
        misses the ground ahead or the pose is unknown)."""
        out = np.zeros(len(boxes), np.int64)
        if len(boxes) == 0 or world_T_cam is None or not np.all(np.isfinite(world_T_cam)):
            return out
        d = self.camera.rays(boxes.bottom_centre) @ world_T_cam[:3, :3].T
        c = world_T_cam[:3, 3]
        hit = d[:, 2] < -1e-3
        s = np.where(hit, -c[2] / np.where(hit, d[:, 2], -1.0), np.nan)
        hit &= (s > 0) & (s < self.config.max_range)
        for i in np.flatnonzero(hit):
            w = c + s[i] * d[i]
            cm = self.config.cell_m
            out[i] = region_of(math.floor(w[0] / cm), math.floor(w[1] / cm))
        return out

    def observe(
        self, image: np.ndarray, world_T_cam: Array | None, boxes: Boxes
    ) -> tuple[tuple[GroundObservation, ...], np.ndarray]:
        """Add a frame; every ``every`` frames, planes of the regions under ``boxes``.

        ``image``: uint8 grey or BGR; ``world_T_cam``: (4, 4) or None (frame skipped);
        ``boxes``: this frame's boxes.  Returns the observations and each box's region (N,).
        """
        import time

        self._k += 1
        gray = to_gray(image)
        if gray.shape != (self.camera.height, self.camera.width):
            raise ValueError(
                f"image is {gray.shape[1]}×{gray.shape[0]}, camera is "
                f"{self.camera.width}×{self.camera.height}"
            )
        if world_T_cam is None or not np.all(np.isfinite(world_T_cam)):
            self._frames.clear()  # the window needs consistent poses
            return (), np.zeros(len(boxes), np.int64)
        T = np.asarray(world_T_cam, float)
        regions = self.regions(T, boxes)
        self._frames.append(_Frame(gray, T.copy(), self._k))
        c = self.config
        if self._k % c.every or len(boxes) == 0:
            return (), regions
        tic = time.perf_counter()
        by_index = {f.index: f for f in self._frames}
        others = []
        for o in c.offsets:
            f = by_index.get(self._k - o)
            if f is not None:
                others.append((f.gray, inv_T(f.world_T_cam) @ T))
        if not others:
            return (), regions
        for i in range(len(boxes)):
            if regions[i] == 0 or boxes.ltwh[i, 3] / 3.0 < c.min_patch_px:
                continue
            uv = ground_patch_pixels(boxes.ltwh[i], c.grid, gray.shape[1], gray.shape[0])
            if len(uv) != c.grid[0] * c.grid[1]:
                continue
            res = patch_depths(gray, others, self.camera, uv, c.grid, c.depth)
            # Pixels inside another object's box are that object, not the ground.
            b = boxes.ltwh
            inside = (uv[:, None, 0] >= b[None, :, 0]) & (
                uv[:, None, 0] <= b[None, :, 0] + b[None, :, 2]
            )
            inside &= (uv[:, None, 1] >= b[None, :, 1]) & (
                uv[:, None, 1] <= b[None, :, 1] + b[None, :, 3]
            )
            # Keep depths known to max_rel_sigma: far points on a short baseline are noise.
            dist = res.depth / np.maximum(self.camera.rays(uv)[:, 2], 1e-9)
            ok = np.isfinite(res.depth) & (res.sigma_rho * dist < c.max_rel_sigma)
            ok &= ~inside.any(axis=1)
            if not ok.any():
                continue
            rays = self.camera.rays(uv[ok])
            cam_p = rays / rays[:, 2:] * res.depth[ok, None]
            store = self._points.setdefault(int(regions[i]), deque())
            store.append((self._k, transform(T, cam_p)))
        for store in self._points.values():
            while store and store[0][0] <= self._k - c.window:
                store.popleft()
        obs = []
        for r in sorted(set(int(x) for x in regions if x != 0)):
            g = self._plane(r, T)
            if g is not None:
                obs.append(g)
        self.timing_s += time.perf_counter() - tic
        return tuple(obs), regions

    def _plane(self, region: int, world_T_cam: Array) -> GroundObservation | None:
        c = self.config
        store = self._points.get(region)
        if not store:
            return None
        world_p = np.vstack([p for _, p in store])
        if len(world_p) < c.min_points:
            return None
        cam_p = transform(inv_T(world_T_cam), world_p)
        thr = max(c.ransac_threshold, c.ransac_rel_threshold * float(np.median(cam_p[:, 2])))
        fit = fit_plane(cam_p, thr, c.ransac_iters, self._rng)
        if fit is None:
            return None
        n, d, inl, cov = fit
        if inl.sum() < c.min_points:
            return None
        # Orient the normal up, towards the camera: n·0 + d = d > 0 is the height.
        if d < 0:
            n, d = -n, -d
            cov = cov.copy()
            cov[:2, 2] *= -1
            cov[2, :2] *= -1
        up = world_T_cam[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        if float(n @ up) < math.cos(math.radians(c.max_tilt_deg)):
            return None
        # A gross gate with the pose's height above the take-off ground (z = 0): roofs and
        # mismatched depths give planes metres off; real terrain steps are smaller.
        z = float(world_T_cam[2, 3])
        if z > 0 and abs(d - z) > c.max_height_dev_rel * z + c.max_height_dev_m:
            return None
        # The inliers must span the plane, or the normal is unconstrained in some direction.
        q = cam_p[inl]
        B = np.linalg.svd(q - q.mean(axis=0))[2][:2]
        extent = np.ptp((q - q.mean(axis=0)) @ B.T, axis=0)
        if np.min(extent) < c.min_extent_m:
            return None
        cov = cov + np.diag([c.sigma_normal_floor**2] * 2 + [c.sigma_height_floor**2])
        return GroundObservation(region, n.copy(), float(d), cov)
