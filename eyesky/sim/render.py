"""A vectorised numpy/OpenCV ray caster: textured height-field ground, boxes and people.

Every pixel's ray ``world_p_cam + t · world_R_cam · [(u-cx)/fx, (v-cy)/fy, 1]`` is cast in
the ENU world, so ``t`` is the depth along the optical axis [m] (the depth buffer).

- Ground: ``f(t) = o_z + t d_z - h(o_xy + t d_xy) = 0`` is solved by Newton steps on a
  4×-subsampled grid of rays (``h`` and its gradient are bilinear look-ups in a height grid
  with ``cv2.remap``), upsampled, and polished by Newton steps at full resolution (the
  height field is smooth and gentler than every ray, so the hit depth is smooth in the
  image).  Texture: two mip levels blended by footprint, a fine detail tile near the camera.
  With ``first_hit`` (the test beds' steep terrace steps, which a ray can pass over and hit
  the ground behind) each ray is marched instead, from where it comes down to the grid's
  highest ground to where it reaches the lowest, and its first crossing bisected: on the
  low-resolution grid, and again at full resolution where the low-resolution depth jumps.
- Objects: oriented boxes (slab test) and people (two stacked vertical cylinders: body and
  head), each cast only inside its projected bounding rectangle; a depth test against the
  buffer and an id buffer (-1 sky, 0 ground, actor ids > 0, static ids >= 1000).
- Cheap Lambert shading with a sun direction (the ground's is baked into its texture).

Images are BGR uint8 (OpenCV's order); colours in this module are BGR floats in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from eyesky.records import Camera

Array = NDArray[np.float64]
F32 = NDArray[np.float32]

SKY_ID = -1
GROUND_ID = 0
AMBIENT = 0.55


def lambert(n_dot_sun: NDArray[np.floating]) -> NDArray[np.floating]:
    """Shading factor for a surface with ``n·sun`` (ambient + diffuse, 1 at normal sun)."""
    return AMBIENT + (1.0 - AMBIENT) * np.maximum(n_dot_sun, 0.0)


@dataclass(frozen=True)
class BoxShape:
    """An oriented box: ``world_p_centre`` (3,) [m], ``world_R_obj`` (3, 3) (columns: the
    box's x forward, y left, z up in ENU), ``half`` (3,) half extents [m]; ``paint`` selects
    the face pattern (car, bus, building, billboard); ``colour`` (3,) BGR [0, 1]."""

    world_p_centre: Array
    world_R_obj: Array
    half: Array
    paint: str
    colour: Array
    seed: int = 0

    def hull(self) -> Array:
        """(8, 3) corners in ENU [m]."""
        s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        return self.world_p_centre + (s * self.half) @ self.world_R_obj.T


@dataclass(frozen=True)
class PersonShape:
    """A person: body cylinder (radius ``radius``, up to ``body_h``) and head cylinder
    (radius ``head_r``, ``body_h`` .. ``height``) standing upright on ``world_p_base`` (3,)
    [m ENU].  ``colours``: (3, 3) BGR trousers, shirt, hair; ``yaw`` [rad] turns the shirt
    pattern with the walking direction."""

    world_p_base: Array
    radius: float
    height: float
    colours: Array
    yaw: float = 0.0
    body_h: float = 1.5
    head_r: float = 0.12

    def hull(self, n: int = 24) -> Array:
        """Points on the rims bounding the silhouette (2·n + n, 3) [m ENU]."""
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        ring = np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1)
        b = self.world_p_base
        lo = b + self.radius * ring
        mid = b + self.radius * ring + [0, 0, self.body_h]
        top = b + self.head_r * ring + [0, 0, self.height]
        return np.concatenate([lo, mid, top])


Shape = BoxShape | PersonShape


@dataclass
class GroundModel:
    """What the ground renderer samples.

    ``grid``: (ny, nx, 3) float32 (h, dh/dx, dh/dy) at ``x = grid_x0 + i·grid_res``,
    ``y = grid_y0 + j·grid_res``.  ``texture``: (Ht, Wt, 3) uint8 BGR, shading baked in,
    texel (i, j) at ``x = tex_x0 + i·tex_res``, ``y = tex_y0 + j·tex_res``.  ``detail``:
    (n, n) uint8 tileable fine detail (128 = neutral) with texel size ``detail_res``.
    """

    grid: F32
    grid_x0: float
    grid_y0: float
    grid_res: float
    texture: NDArray[np.uint8]
    tex_x0: float
    tex_y0: float
    tex_res: float
    detail: NDArray[np.uint8]
    detail_res: float
    sky: tuple[float, float, float] = (0.92, 0.80, 0.62)
    texture_half: NDArray[np.uint8] = field(init=False)

    def __post_init__(self) -> None:
        self.texture_half = cv2.pyrDown(self.texture)


@dataclass(frozen=True)
class RenderOutput:
    """One rendered frame: ``image`` (H, W, 3) uint8 BGR, ``depth`` (H, W) float32 [m along
    the optical axis, inf for sky], ``ids`` (H, W) int32, ``full_px``: shape id -> pixels the
    shape covers in the image when nothing occludes it."""

    image: NDArray[np.uint8]
    depth: F32
    ids: NDArray[np.int32]
    full_px: dict[int, int]


class Renderer:
    """Renders frames of one camera over one ground; reuse it for every frame."""

    def __init__(
        self,
        camera: Camera,
        ground: GroundModel,
        sun: Array,
        rng: np.random.Generator,
        noise_sigma: float = 1.5,
        first_hit: bool = False,
    ) -> None:
        self.camera = camera
        self.first_hit = first_hit
        self.ground = ground
        self.sun = np.asarray(sun, float) / np.linalg.norm(sun)
        W, H = camera.width, camera.height
        u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        self.cam_rays = np.dstack(
            [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)]
        ).astype(np.float32)
        self.step = 4 if min(W, H) >= 64 else 1
        s = self.step
        self.cam_rays_low = np.ascontiguousarray(self.cam_rays[s // 2 :: s, s // 2 :: s])
        pad = 16
        self._noise = (rng.standard_normal((H + pad, W + pad, 3)) * noise_sigma).astype(np.float32)
        self._noise_pad = pad
        self.tmax = 2000.0

    # -- ground -----------------------------------------------------------------------------
    def _newton(
        self, o: Array, D: F32, t: F32, iters: int, max_rel_step: float | None = None
    ) -> tuple[F32, F32]:
        g = self.ground
        dx, dy, dz = D[..., 0], D[..., 1], D[..., 2]
        fp = dz
        for _ in range(iters):
            mx = ((o[0] - g.grid_x0) / g.grid_res + t * (dx / g.grid_res)).astype(np.float32)
            my = ((o[1] - g.grid_y0) / g.grid_res + t * (dy / g.grid_res)).astype(np.float32)
            s = cv2.remap(g.grid, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            f = o[2] + t * dz - s[..., 0]
            fp = dz - (s[..., 1] * dx + s[..., 2] * dy)
            fp = np.minimum(fp, -1e-4)
            step = f / fp
            if max_rel_step is not None:  # a polish, never a jump to another root
                lim = max_rel_step * t
                step = np.clip(step, -lim, lim)
            t = np.clip(t - step, 0.05, self.tmax).astype(np.float32)
        return t, fp

    def _height(self, o: Array, D: F32, t: F32) -> F32:
        g = self.ground
        mx = ((o[0] - g.grid_x0) / g.grid_res + t * (D[..., 0] / g.grid_res)).astype(np.float32)
        my = ((o[1] - g.grid_y0) / g.grid_res + t * (D[..., 1] / g.grid_res)).astype(np.float32)
        s = cv2.remap(g.grid, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return s[..., 0]

    def _first_root(self, o: Array, D: F32, t: F32, march: int = 32) -> F32:
        """The first ground crossing along each ray, by marching (``t`` where none is found).

        Every crossing of ``f(s) = o_z + s d_z - h(s)`` lies between where the ray comes down
        to the grid's highest ground and where it reaches its lowest, so ``f`` is sampled at
        ``march`` steps over that span (Newton alone can land on a farther root, past a
        crest, or diverge on a steep edge) and the first bracket is bisected (12 halvings).
        """
        dz = np.minimum(D[..., 2], -1e-4)
        h = self.ground.grid[..., 0]
        h_max, h_min = float(h.max()), float(h.min())
        t0 = np.clip((o[2] - h_max) / -dz, 0.05, self.tmax).astype(np.float32)
        t1 = np.clip((o[2] - h_min) / -dz + 0.1, 0.05, self.tmax).astype(np.float32)
        lo, hi = t0.copy(), t1.copy()
        found = np.zeros(t.shape, bool)
        prev = t0
        for i in range(1, march + 1):
            s = (t0 + (t1 - t0) * (i / march)).astype(np.float32)
            f = o[2] + s * D[..., 2] - self._height(o, D, s)
            new = ~found & (f <= 0.0)
            lo = np.where(new, prev, lo)
            hi = np.where(new, s, hi)
            found |= new
            prev = s
        for _ in range(12):
            mid = (0.5 * (lo + hi)).astype(np.float32)
            f = o[2] + mid * D[..., 2] - self._height(o, D, mid)
            below = f <= 0.0
            hi = np.where(below, mid, hi)
            lo = np.where(below, lo, mid)
        return np.where(found, hi, t).astype(np.float32)

    def _first_root_flat(self, o: Array, D: F32, t: F32, march: int) -> F32:
        """:meth:`_first_root` of (N, 3) rays, laid out in rows (remap wants < 32767 a side)."""
        n, w = len(t), 1024
        rows = -(-n // w)
        Dp = np.zeros((rows * w, 3), np.float32)
        Dp[:, 2] = -1.0
        Dp[:n] = D
        tp = np.ones(rows * w, np.float32)
        tp[:n] = t
        out = self._first_root(o, Dp.reshape(rows, w, 3), tp.reshape(rows, w), march)
        return out.reshape(-1)[:n]

    def _ground(self, o: Array, D: F32, D_low: F32) -> tuple[F32, F32, NDArray[np.bool_]]:
        """Ground colour (H, W, 3) float32, depth (H, W), sky mask."""
        g = self.ground
        H, W = D.shape[:2]
        dz_low = np.minimum(D_low[..., 2], -1e-4)
        t_low = np.clip(-o[2] / dz_low, 0.05, self.tmax).astype(np.float32)
        t_low, _ = self._newton(o, D_low, t_low, 5)
        if self.first_hit:
            t_low = self._first_root(o, D_low, t_low)
        if self.step > 1:
            t = cv2.resize(t_low, (W, H), interpolation=cv2.INTER_LINEAR)
        else:
            t = t_low
        if self.first_hit:
            # upsampling blends the near and the far root across an occluding edge: march
            # again at full resolution where the low-resolution depth jumps
            spread = cv2.dilate(t_low, None) - cv2.erode(t_low, None)
            jump = (spread > 0.05 * t_low).astype(np.uint8)
            jump = cv2.resize(jump, (W, H), interpolation=cv2.INTER_NEAREST) > 0
            if self.step > 1 and jump.any():
                t_jump = self._first_root_flat(o, D[jump], t[jump], march=32)
            # Newton polishes the upsampled depth; the marched pixels keep their bisection
            # (near a crest f' -> 0 and a Newton step would jump)
            t, fp = self._newton(o, D, t, 3, max_rel_step=0.05)
            if self.step > 1 and jump.any():
                t[jump] = t_jump
        else:
            t, fp = self._newton(o, D, t, 1)
        sky = (D[..., 2] > -1e-3) | (t >= self.tmax * 0.999)
        # texture look-up, two mip levels blended by the footprint [texels per pixel]
        mx = ((o[0] - g.tex_x0) / g.tex_res + t * (D[..., 0] / g.tex_res)).astype(np.float32)
        my = ((o[1] - g.tex_y0) / g.tex_res + t * (D[..., 1] / g.tex_res)).astype(np.float32)
        col = cv2.remap(g.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        foot = t * (1.0 / (self.camera.fx * g.tex_res))
        # grazing rays stretch the footprint along the ray: |d| / |f'| ~ 1 / sin(incidence)
        foot = foot * np.sqrt(np.sum(D * D, axis=2)) * np.minimum(1.0 / np.abs(fp), 8.0)
        col = col.astype(np.float32)
        if float(foot.max()) > 1.5:
            col2 = cv2.remap(
                g.texture_half,
                mx * 0.5 - 0.25,
                my * 0.5 - 0.25,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REFLECT_101,
            ).astype(np.float32)
            w = np.clip(foot - 1.5, 0.0, 1.0)[..., None]
            col = col + w * (col2 - col)
        near = float(t.min())
        if near < 20.0:
            k = 1.0 / g.detail_res
            dmx = ((o[0] + t * D[..., 0]) * k).astype(np.float32)
            dmy = ((o[1] + t * D[..., 1]) * k).astype(np.float32)
            n = g.detail.shape[0]
            dmx = np.mod(dmx, n).astype(np.float32)
            dmy = np.mod(dmy, n).astype(np.float32)
            det = cv2.remap(g.detail, dmx, dmy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            amp = np.clip(1.0 - (t - 5.0) / 15.0, 0.0, 1.0) * (0.3 / 128.0)
            col *= (1.0 + amp * (det.astype(np.float32) - 128.0))[..., None]
        col *= 1.0 / 255.0
        col[sky] = g.sky
        t = t.copy()
        t[sky] = np.inf
        return col, t, sky

    # -- objects ----------------------------------------------------------------------------
    def _rect(self, pts: Array, world_R_cam: Array, o: Array) -> tuple[int, int, int, int] | None:
        cam_p = (pts - o) @ world_R_cam
        if np.all(cam_p[:, 2] <= 0.05):
            return None
        W, H = self.camera.width, self.camera.height
        if np.any(cam_p[:, 2] <= 0.05):
            return 0, 0, W, H
        uv = self.camera.project(cam_p)
        u0 = max(int(np.floor(uv[:, 0].min())) - 1, 0)
        v0 = max(int(np.floor(uv[:, 1].min())) - 1, 0)
        u1 = min(int(np.ceil(uv[:, 0].max())) + 2, W)
        v1 = min(int(np.ceil(uv[:, 1].max())) + 2, H)
        if u1 <= u0 or v1 <= v0:
            return None
        return u0, v0, u1, v1

    def render(
        self,
        world_R_cam: Array,
        world_p_cam: Array,
        shapes: list[tuple[int, Shape]],
        rng: np.random.Generator,
    ) -> RenderOutput:
        """Render one frame of ``shapes`` (id, shape) seen by the camera at ``world_T_cam``."""
        o = np.asarray(world_p_cam, float)
        R32 = np.asarray(world_R_cam, np.float32)
        D = cv2.transform(self.cam_rays, R32)
        D_low = cv2.transform(self.cam_rays_low, R32)
        col, depth, sky = self._ground(o, D, D_low)
        ids = np.where(sky, SKY_ID, GROUND_ID).astype(np.int32)
        full_px: dict[int, int] = {}
        for sid, shape in shapes:
            rect = self._rect(shape.hull(), world_R_cam, o)
            if rect is None:
                full_px[sid] = 0
                continue
            u0, v0, u1, v1 = rect
            d = D[v0:v1, u0:u1]
            if isinstance(shape, BoxShape):
                th, c = _cast_box(shape, o, d, self.sun)
            else:
                th, c = _cast_person(shape, o, d, self.sun)
            hit = np.isfinite(th)
            full_px[sid] = int(hit.sum())
            z = depth[v0:v1, u0:u1]
            upd = hit & (th < z)
            z[upd] = th[upd]
            ids[v0:v1, u0:u1][upd] = sid
            col[v0:v1, u0:u1][upd] = c[upd]
        p = self._noise_pad
        du, dv = int(rng.integers(0, p)), int(rng.integers(0, p))
        H, W = ids.shape
        img = col * 255.0 + self._noise[dv : dv + H, du : du + W]
        image = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        return RenderOutput(image, depth, ids, full_px)


# -- primitive casts: (h, w, 3) rays -> depth (inf where missed) and BGR colour ------------------


def _hash(a: Array, b: Array, seed: int) -> Array:
    """A cheap deterministic hash of integer lattice coordinates to [0, 1)."""
    x = np.sin(a * 12.9898 + b * 78.233 + seed * 37.719) * 43758.5453
    return x - np.floor(x)


def _cast_box(s: BoxShape, o: Array, d: F32, sun: Array) -> tuple[F32, F32]:
    R = s.world_R_obj.astype(np.float32)
    lo = ((o - s.world_p_centre) @ s.world_R_obj).astype(np.float32)  # origin, box frame
    ld = cv2.transform(np.ascontiguousarray(d), R.T.copy())  # ray directions, box frame
    half = s.half.astype(np.float32)
    tmin_k, tmax_k = [], []
    for k in range(3):
        dk = ld[..., k]
        small = np.abs(dk) < 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.float32(1.0) / np.where(small, np.float32(1e-9), dk)
        a = (-half[k] - lo[k]) * inv
        b = (half[k] - lo[k]) * inv
        lo_k, hi_k = np.minimum(a, b), np.maximum(a, b)
        if small.any():
            inside = abs(lo[k]) <= half[k]
            lo_k[small] = -np.inf if inside else np.inf
            hi_k[small] = np.inf if inside else -np.inf
        tmin_k.append(lo_k)
        tmax_k.append(hi_k)
    tn = np.maximum(np.maximum(tmin_k[0], tmin_k[1]), tmin_k[2])
    tf = np.minimum(np.minimum(tmax_k[0], tmax_k[1]), tmax_k[2])
    hit = (tn <= tf) & (tn > 0.05)
    th = np.where(hit, tn, np.float32(np.inf))
    axis = np.where(tmin_k[0] == tn, 0, np.where(tmin_k[1] == tn, 1, 2))
    dsel = np.where(axis == 0, ld[..., 0], np.where(axis == 1, ld[..., 1], ld[..., 2]))
    sign = -np.sign(dsel)
    p = lo + np.where(hit, tn, np.float32(0.0))[..., None] * ld
    u = p / half  # normalised face coordinates in [-1, 1]
    base = _paint(s, u, p, axis, sign)
    # n_world · sun = sign · (R[:, axis] · sun)
    rs = (s.world_R_obj.T @ sun).astype(np.float32)
    shade = lambert(sign * rs[axis])
    return th, base * shade[..., None].astype(np.float32)


def _paint(s: BoxShape, u: Array, p: Array, axis: Array, sign: Array) -> Array:
    """Face patterns (BGR) at normalised box coordinates ``u`` (…, 3), local point ``p``."""
    c = np.empty(u.shape, np.float32)
    c[:] = s.colour
    side = axis == 1
    end = axis == 0
    top = (axis == 2) & (sign > 0)
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    glass = np.array([0.28, 0.22, 0.18])
    if s.paint == "car":
        win = (side & (uz > 0.15) & (np.abs(ux) < 0.6)) | (end & (uz > 0.15) & (np.abs(uy) < 0.85))
        win |= top & (((ux > 0.3) & (ux < 0.62)) | ((ux < -0.5) & (ux > -0.75)))
        c[win] = glass
        lights = end & (uz > -0.45) & (uz < -0.15) & (np.abs(uy) > 0.55)
        c[lights & (sign > 0)] = (0.85, 0.95, 1.0)
        c[lights & (sign < 0)] = (0.1, 0.1, 0.75)
        c[(side | end) & (uz < -0.7)] = (0.08, 0.08, 0.08)
    elif s.paint == "bus":
        pillar = np.mod(p[..., 0] + 0.4, 1.3) < 0.18
        c[side & (uz > 0.05) & (uz < 0.7) & ~pillar & (np.abs(ux) < 0.92)] = glass
        c[end & (uz > -0.1) & (uz < 0.75) & (np.abs(uy) < 0.88)] = glass
        c[top] = (0.82, 0.82, 0.8)
        ac = top & (np.abs(uy) < 0.5) & ((np.abs(ux - 0.3) < 0.12) | (np.abs(ux + 0.4) < 0.1))
        c[ac] = (0.45, 0.45, 0.45)
        c[(side | end) & (uz < -0.8)] = (0.1, 0.1, 0.1)
        stripe = side & (uz > -0.45) & (uz < -0.3)
        c[stripe] = (0.2, 0.6, 0.95)
    elif s.paint == "building":
        wall = (side | end) & ~top
        along = np.where(axis == 0, p[..., 1], p[..., 0])
        zabs = p[..., 2] + s.half[2]
        floor_i = np.floor(zabs / 3.2)
        col_i = np.floor((along + 50.0) / 2.6)
        wz = np.mod(zabs, 3.2)
        wa = np.mod(along + 50.0, 2.6)
        win = wall & (wz > 0.9) & (wz < 2.5) & (wa > 0.5) & (wa < 2.1) & (zabs > 0.6)
        h = _hash(floor_i, col_i + 7 * axis, s.seed)
        c[win] = np.array([0.45, 0.38, 0.3]) * (0.6 + 0.6 * h[win, None])
        c[wall & (zabs < 0.4)] = c[wall & (zabs < 0.4)] * 0.6
        roof = top
        hr = _hash(np.floor(p[..., 0] / 0.7), np.floor(p[..., 1] / 0.7), s.seed + 1)
        c[roof] = np.array([0.55, 0.56, 0.58]) * (0.85 + 0.25 * hr[roof, None])
        c[roof & ((np.abs(ux) > 0.96) | (np.abs(uy) > 0.94))] = (0.35, 0.35, 0.36)
        unit = roof & (np.abs(ux - 0.3) < 0.1) & (np.abs(uy + 0.2) < 0.15)
        c[unit] = (0.75, 0.75, 0.74)
    elif s.paint == "billboard":
        face = end
        bi = np.floor((uy + 1) * 2.5)
        bj = np.floor((uz + 1) * 1.5)
        h = _hash(bi, bj, s.seed)
        pal = np.array(
            [
                [0.1, 0.2, 0.9],
                [0.9, 0.7, 0.1],
                [0.95, 0.95, 0.95],
                [0.1, 0.7, 0.2],
                [0.1, 0.8, 0.95],
            ]
        )
        c[face] = pal[(h[face] * len(pal)).astype(int) % len(pal)]
        text = face & (np.mod(p[..., 2] * 4.0, 1.0) < 0.35) & (np.mod(p[..., 1] * 3.1, 1.0) < 0.6)
        text &= np.abs(uz - 0.4) < 0.25
        c[text] = (0.1, 0.1, 0.1)
        c[face & ((np.abs(uy) > 0.95) | (np.abs(uz) > 0.95))] = (0.3, 0.3, 0.3)
        c[~face] = (0.35, 0.35, 0.37)
    return c


def _cast_person(s: PersonShape, o: Array, d_: F32, sun: Array) -> tuple[Array, Array]:
    lo = o - s.world_p_base
    d = d_.astype(np.float64)
    th = np.full(d.shape[:2], np.inf)
    nrm = np.zeros(d.shape)
    part = np.zeros(d.shape[:2], np.int8)  # 0 trousers, 1 shirt, 2 hair/face
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    a = dx * dx + dy * dy
    for z0, z1, r in ((0.0, s.body_h, s.radius), (s.body_h, s.height, s.head_r)):
        bq = lo[0] * dx + lo[1] * dy
        cq = lo[0] ** 2 + lo[1] ** 2 - r * r
        disc = bq * bq - a * cq
        with np.errstate(invalid="ignore", divide="ignore"):
            ts = (-bq - np.sqrt(disc)) / a
        zs = lo[2] + ts * dz
        side = (disc >= 0) & (ts > 0.05) & (zs >= z0) & (zs <= z1)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (z1 - lo[2]) / dz
        px, py = lo[0] + tt * dx, lo[1] + tt * dy
        cap = (tt > 0.05) & (px * px + py * py <= r * r) & (lo[2] > z1)
        tcand = np.where(side, ts, np.inf)
        tcand = np.where(cap & (tt < tcand), tt, tcand)
        better = tcand < th
        th = np.where(better, tcand, th)
        is_cap = better & cap & (tcand == tt)
        hx, hy = lo[0] + tcand * dx, lo[1] + tcand * dy
        nrm[better] = np.stack([hx / r, hy / r, np.zeros_like(hx)], axis=-1)[better]
        nrm[is_cap] = (0.0, 0.0, 1.0)
        zhit = lo[2] + tcand * dz
        pidx = np.where(zhit < 0.85, 0, 1) if z0 == 0.0 else np.full(zhit.shape, 2)
        part = np.where(better, pidx, part).astype(np.int8)
    col = s.colours[part]
    # the face: skin on the side of the head facing the walking direction
    fwd = np.array([np.cos(s.yaw), np.sin(s.yaw), 0.0])
    face = (part == 2) & (nrm @ fwd > 0.2)
    col[face] = (0.55, 0.68, 0.85)
    shade = lambert(nrm @ sun)
    return th, col * shade[..., None]
