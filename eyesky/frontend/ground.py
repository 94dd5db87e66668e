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

**Semi-dense depth** (``semidense.enabled``; every ``semidense.every`` frames): the same
ZNCC epipolar search on a sparse grid over the whole image (shifted by half a step between
searches, so a cell's points interleave), object boxes masked out, each pixel searched only
where its ray is within ``±height_band_m`` of the take-off ground.  Its points are binned
into the cells and kept ``keep_frames`` frames (the ground does not move), so cells 40-100 m
out, where no box patch is more than a few pixels tall, get planes; the planes of every cell
then steer the ray casting, and (``observe_all``) may all be observed.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from eyesky.frontend._geometry import inv_T, transform
from eyesky.frontend._plane import fit_plane
from eyesky.frontend.config import GroundConfig, SemiDenseConfig
from eyesky.frontend.depth import patch_depths
from eyesky.frontend.vo import to_gray
from eyesky.records import Array, Boxes, Camera, GroundObservation
from eyesky.regions import cell_extent, region_cell, region_of, regions_around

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
        sd = self.config.semidense
        span = max(self.config.offsets) + 1
        if sd.enabled:
            span = max(span, max(sd.offsets) + 1)
        self._frames: deque[_Frame] = deque(maxlen=span)
        self._points: dict[int, deque[tuple[int, Array]]] = {}
        self._sd_points: dict[int, deque[tuple[int, Array]]] = {}  # region -> semi-dense
        self._sd_calls = 0
        self.semidense_timing_s = 0.0  # of timing_s: the semi-dense search and its fits
        self._k = -1
        self._rng = np.random.default_rng(self.config.seed)
        self._map_cells: dict[int, Array] = {}  # region -> the VO map points in it (world)
        self._world_planes: dict[int, tuple[Array, Array]] = {}  # region -> (up-normal, point)
        self.timing_s = 0.0  # cumulative seconds spent in depth and plane fitting

    @property
    def world_planes(self) -> Mapping[int, tuple[Array, Array]]:
        """The latest plane fitted in each region, world ENU (up-normal, point) [m]: what
        :meth:`regions` casts onto (read-only; each fit replaces the region's tuple)."""
        return MappingProxyType(self._world_planes)

    def set_world_planes(self, planes: Mapping[int, tuple[Array, Array]]) -> None:
        """Take regions' planes fitted elsewhere (another process's estimator, whose frames
        this one does not see): :meth:`regions` then casts as that one does."""
        self._world_planes.update(planes)

    def regions(self, world_T_cam: Array, boxes: Boxes) -> np.ndarray:
        """Region id (N,) of each box: the cell its footpoint's ray meets the ground in (0
        where the ray misses the ground ahead or the pose is unknown).

        The ray is cast onto the flat ground ``z = 0`` first, then (``ray_cast``) onto the
        plane fitted in the cell it landed in, up to three times while the cell changes: on a
        7° ramp 60 m out, the flat guess lands ~20 m short, in the wrong cell."""
        out = np.zeros(len(boxes), np.int64)
        if len(boxes) == 0 or world_T_cam is None or not np.all(np.isfinite(world_T_cam)):
            return out
        d = self.camera.rays(boxes.bottom_centre) @ world_T_cam[:3, :3].T
        c = world_T_cam[:3, 3]
        hit = d[:, 2] < -1e-3
        s = np.where(hit, -c[2] / np.where(hit, d[:, 2], -1.0), np.nan)
        hit &= (s > 0) & (s < self.config.max_range)
        cm = self.config.cell_m
        for i in np.flatnonzero(hit):
            w = c + s[i] * d[i]
            r = region_of(math.floor(w[0] / cm), math.floor(w[1] / cm))
            for _ in range(3 if self.config.ray_cast else 0):
                plane = self._world_planes.get(r)
                if plane is None:
                    break
                n, o = plane
                den = float(n @ d[i])
                if den > -1e-3:
                    break
                t = float(n @ (o - c)) / den
                if not 0.0 < t < self.config.max_range:
                    break
                w = c + t * d[i]
                r2 = region_of(math.floor(w[0] / cm), math.floor(w[1] / cm))
                if r2 == r:
                    break
                r = r2
            out[i] = r
        return out

    def _add_map_points(self, T: Array, points: Array, boxes: Boxes) -> None:
        """The VO's converged map points (world, (M, 3)) seen from ``T``, less those on the
        objects' boxes (grown by a quarter), binned into cells: each cell keeps the latest
        snapshot (map points persist and keep being refined, so one copy of each)."""
        c = self.config
        cam = transform(inv_T(T), np.asarray(points, float))
        ok = np.isfinite(cam).all(axis=1) & (cam[:, 2] > 0.5)
        cam, world = cam[ok], np.asarray(points, float)[ok]
        fx, fy, cx, cy = self.camera.fx, self.camera.fy, self.camera.cx, self.camera.cy
        u = fx * cam[:, 0] / cam[:, 2] + cx
        v = fy * cam[:, 1] / cam[:, 2] + cy
        keep = (u >= 0) & (u < self.camera.width) & (v >= 0) & (v < self.camera.height)
        keep &= np.linalg.norm(cam, axis=1) < c.max_range
        if len(boxes):
            b = boxes.ltwh
            gx, gy = 0.125 * b[:, 2], 0.125 * b[:, 3]
            inside = (u[:, None] >= b[None, :, 0] - gx) & (
                u[:, None] <= b[None, :, 0] + b[None, :, 2] + gx
            )
            inside &= (v[:, None] >= b[None, :, 1] - gy) & (
                v[:, None] <= b[None, :, 1] + b[None, :, 3] + gy
            )
            keep &= ~inside.any(axis=1)
        world = world[keep]
        self._map_cells = {}
        if not len(world):
            return
        cm = c.cell_m
        ix = np.floor(world[:, 0] / cm).astype(np.int64)
        iy = np.floor(world[:, 1] / cm).astype(np.int64)
        for a, b_ in set(zip(ix.tolist(), iy.tolist(), strict=True)):
            m = (ix == a) & (iy == b_)
            self._map_cells[region_of(a, b_)] = world[m]

    def observe(
        self,
        image: np.ndarray,
        world_T_cam: Array | None,
        boxes: Boxes,
        map_points: Array | None = None,
    ) -> tuple[tuple[GroundObservation, ...], np.ndarray]:
        """Add a frame; every ``every`` frames, planes of the regions under ``boxes`` and (with
        ``map_points``, the VO's converged points in the same world, (M, 3)) of every cell
        those points cover.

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
        use_map = c.map_points and map_points is not None and len(map_points) > 0
        use_sd = c.semidense.enabled and self._k % c.semidense.every == 0
        boxes_due = self._k % c.every == 0 and (len(boxes) > 0 or use_map)
        if not (boxes_due or use_sd):
            return (), regions
        tic = time.perf_counter()
        by_index = {f.index: f for f in self._frames}
        sd_cells: set[int] = set()
        if use_sd:
            sd_cells = self._semidense(gray, T, boxes, by_index)
            self.semidense_timing_s += time.perf_counter() - tic
        if not boxes_due:  # the semi-dense cells' planes only (the ray casting uses them)
            obs = [self._plane(r, T) for r in sorted(sd_cells)]
            self.timing_s += time.perf_counter() - tic
            if not c.semidense.observe_all:
                return (), regions
            return tuple(g for g in obs if g is not None), regions
        if use_map:
            self._add_map_points(T, map_points, boxes)
        others = []
        for o in c.offsets:
            f = by_index.get(self._k - o)
            if f is not None:
                others.append((f.gray, inv_T(f.world_T_cam) @ T))
        for i in range(len(boxes) if others else 0):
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
        observed = set(int(x) for x in regions if x != 0) | set(self._map_cells)
        if c.semidense.observe_all:
            observed |= sd_cells
        for r in sorted(observed | sd_cells):
            g = self._plane(r, T)
            if g is not None and r in observed:
                obs.append(g)
        self.timing_s += time.perf_counter() - tic
        return tuple(obs), regions

    def semidense_pixels(self, world_T_cam: Array, boxes: Boxes) -> tuple[Array, Array, Array]:
        """The semi-dense search's pixels for one frame: ``(uv (M, 2), ρ_lo (M,), ρ_hi (M,))``.

        A grid of ``semidense.grid`` over the image (shifted by half a step on alternate
        searches), less the pixels in an object's box grown by ``box_margin``, less those
        whose ray does not meet the band ``|z| ≤ height_band_m`` of the take-off ground within
        ``max_range``; the bounds are the inverse distances along the ray to the band's far
        and near side."""
        sd = self.config.semidense
        cam = self.camera
        rows, cols = sd.grid
        m = self.config.depth.patch / 2.0 + 1.0
        # A new sub-step shift at each search (golden-ratio sequence), so a cell's points
        # from successive searches interleave instead of repeating the same pixels.
        jx = (self._sd_calls * 0.6180339887) % 1.0
        jy = (self._sd_calls * 0.7548776662) % 1.0
        xs = m + (np.arange(cols) + jx) * (cam.width - 1 - 2 * m) / cols
        ys = self._ground_rows(world_T_cam, rows, jy, m)
        X, Y = np.meshgrid(xs, ys)
        uv = np.c_[X.ravel(), Y.ravel()]
        if len(boxes):
            b = boxes.ltwh
            gx, gy = sd.box_margin * b[:, 2], sd.box_margin * b[:, 3]
            inside = (uv[:, None, 0] >= b[None, :, 0] - gx) & (
                uv[:, None, 0] <= b[None, :, 0] + b[None, :, 2] + gx
            )
            inside &= (uv[:, None, 1] >= b[None, :, 1] - gy) & (
                uv[:, None, 1] <= b[None, :, 1] + b[None, :, 3] + gy
            )
            uv = uv[~inside.any(axis=1)]
        d = cam.rays(uv) @ world_T_cam[:3, :3].T
        down = -d[:, 2]
        z = float(world_T_cam[2, 3])
        hb = sd.height_band_m
        with np.errstate(divide="ignore", invalid="ignore"):
            t_near = np.maximum((z - hb) / down, self.config.depth.depth_min)
            t_far = np.minimum((z + hb) / down, self.config.max_range)
        ok = (down > 1e-3) & (t_near < t_far) & (t_near < self.config.max_range)
        return uv[ok], 1.0 / t_far[ok], 1.0 / t_near[ok]

    def _ground_rows(self, world_T_cam: Array, rows: int, jitter: float, margin: float) -> Array:
        """``rows`` image rows spaced evenly in distance along the flat ground (z = 0) under
        the image's centre column, out to ``max_range`` (a far cell is a few pixels tall: rows
        even in the image would leave it no points); even in the image where the centre column
        does not see the ground."""
        cam = self.camera
        v = np.arange(margin, cam.height - margin, 1.0)
        d = cam.rays(np.c_[np.full(len(v), cam.cx), v]) @ world_T_cam[:3, :3].T
        z = float(world_T_cam[2, 3])
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(d[:, 2] < -1e-3, z / -d[:, 2] * np.hypot(d[:, 0], d[:, 1]), np.inf)
        ok = np.isfinite(r) & (r < self.config.max_range)
        if z <= 0 or ok.sum() < 2 or np.any(np.diff(r[ok]) > 0):
            return margin + (np.arange(rows) + jitter) * (cam.height - 1 - 2 * margin) / rows
        rv, vv = r[ok][::-1], v[ok][::-1]  # distance falls down the image: increasing order
        want = rv[0] + (np.arange(rows) + jitter) * (rv[-1] - rv[0]) / rows
        return np.interp(want, rv, vv)

    def _semidense(
        self, gray: np.ndarray, T: Array, boxes: Boxes, by_index: dict[int, _Frame]
    ) -> set[int]:
        """Search the semi-dense grid's depths, bin the points into the cells; the cells that
        hold semi-dense points now."""
        c = self.config
        sd: SemiDenseConfig = c.semidense
        others = []
        for o in sd.offsets:
            f = by_index.get(self._k - o)
            if f is not None:
                others.append((f.gray, inv_T(f.world_T_cam) @ T))
        if others:
            uv, lo, hi = self.semidense_pixels(T, boxes)
            self._sd_calls += 1
            if len(uv):
                depth_cfg = dataclasses.replace(
                    c.depth, converge_ratio=sd.converge_ratio, propagation_passes=0
                )
                res = patch_depths(gray, others, self.camera, uv, None, depth_cfg, (lo, hi))
                rays = self.camera.rays(uv)
                dist = res.depth / np.maximum(rays[:, 2], 1e-9)
                ok = np.isfinite(res.depth) & (res.sigma_rho * dist < sd.max_rel_sigma)
                if ok.any():
                    world = transform(T, rays[ok] / rays[ok, 2:] * res.depth[ok, None])
                    cm = c.cell_m
                    ix = np.floor(world[:, 0] / cm).astype(np.int64)
                    iy = np.floor(world[:, 1] / cm).astype(np.int64)
                    # one sort bins every point (not a mask over all the points per cell)
                    cells, inv = np.unique(np.c_[ix, iy], axis=0, return_inverse=True)
                    inv = inv.ravel()
                    order = np.argsort(inv, kind="stable")
                    cuts = np.cumsum(np.bincount(inv, minlength=len(cells)))[:-1]
                    for (a, b_), rows in zip(cells, np.split(order, cuts), strict=True):
                        store = self._sd_points.setdefault(region_of(int(a), int(b_)), deque())
                        store.append((self._k, world[rows]))
        for r in list(self._sd_points):
            store = self._sd_points[r]
            while store and store[0][0] <= self._k - sd.keep_frames:
                store.popleft()
            if not store:
                del self._sd_points[r]
        return set(self._sd_points)

    def _plane(self, region: int, world_T_cam: Array) -> GroundObservation | None:
        c = self.config
        parts = [p for _, p in self._points.get(region, ())]
        parts += [p for _, p in self._sd_points.get(region, ())]
        if region in self._map_cells:
            parts.append(self._map_cells[region])
        if not parts:
            return None
        if sum(len(p) for p in parts) < c.min_points and region in self._map_cells:
            # The map is sparse (a hundred points over the view): a cell short of points takes
            # its neighbours' map points too, a local plane 3 cells wide centred on it.
            parts += [self._map_cells[nb] for nb in regions_around(region) if nb in self._map_cells]
        sd = c.semidense
        if (
            sd.neighbours
            and region in self._sd_points
            and sum(len(p) for p in parts) < 2 * sd.min_points
        ):
            # Far cells hold a few dozen noisy points: their tilt is off by degrees.  A local
            # plane over the cells around takes their semi-dense points too (the lever arm
            # and the count both grow; a ramp's start is blurred over the block).
            for nb in regions_around(region, sd.neighbours):
                parts += [p for _, p in self._sd_points.get(nb, ())]
        world_p = np.vstack(parts)
        rel, min_points = c.ransac_rel_threshold, c.min_points
        if region in self._sd_points:
            rel = max(rel, c.semidense.ransac_rel_threshold)
            min_points = max(min_points, c.semidense.min_points)
        if len(world_p) < min_points:
            return None
        cam_p = transform(inv_T(world_T_cam), world_p)
        thr = max(c.ransac_threshold, rel * float(np.median(cam_p[:, 2])))
        fit = fit_plane(cam_p, thr, c.ransac_iters, self._rng)
        if fit is None:
            return None
        n, d, inl, cov = fit
        if inl.sum() < min_points:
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
        # A gross gate against the take-off ground (z = 0) where the points are: roofs and
        # mismatched depths give planes metres off; real terrain rises no faster than
        # max_height_dev_rel per metre away (the camera's height is the least distance: a
        # ramp 60 m out may stand 7 m high, a roof beneath the drone may not).
        z = float(world_T_cam[2, 3])
        centre = transform(world_T_cam, cam_p[inl].mean(axis=0)[None])[0]
        away = max(z, float(np.hypot(*(centre[:2] - world_T_cam[:2, 3]))))
        if z > 0 and abs(float(centre[2])) > c.max_height_dev_rel * away + c.max_height_dev_m:
            return None
        # The inliers must span the plane, or the normal is unconstrained in some direction.
        q = cam_p[inl]
        B = np.linalg.svd(q - q.mean(axis=0))[2][:2]
        extent = np.ptp((q - q.mean(axis=0)) @ B.T, axis=0)
        if np.min(extent) < c.min_extent_m:
            return None
        cov = cov + np.diag([c.sigma_normal_floor**2] * 2 + [c.sigma_height_floor**2])
        world_n = world_T_cam[:3, :3] @ n
        self._world_planes[region] = (world_n, world_T_cam[:3, 3] - float(d) * world_n)
        return GroundObservation(region, n.copy(), float(d), cov)
