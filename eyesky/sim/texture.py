"""Procedural ground textures: multi-scale noise, patches, paths, roads, courts.

Textures are non-repetitive at every scale a feature tracker sees (value noise at several
octaves, random patches and curved paths, painted lines), so visual odometry has corners to
follow.  All drawing happens in texel coordinates: texel (i, j) is the world point
``x = x0 + i·res``, ``y = y0 + j·res`` (row j grows north).  Colours are built RGB in [0, 1]
and returned BGR uint8 for OpenCV.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from eyesky.sim.terrain import Terrain

F32 = NDArray[np.float32]

GRASS_A = np.array([0.30, 0.45, 0.18], np.float32)
GRASS_B = np.array([0.42, 0.52, 0.22], np.float32)
DIRT = np.array([0.50, 0.42, 0.30], np.float32)
CONCRETE = np.array([0.68, 0.66, 0.62], np.float32)
ASPHALT = np.array([0.30, 0.30, 0.31], np.float32)
PAINT = np.array([0.92, 0.92, 0.88], np.float32)
COURT = np.array([0.62, 0.34, 0.22], np.float32)
COURT_KEY = np.array([0.20, 0.36, 0.55], np.float32)


@dataclass(frozen=True)
class TextureFeatures:
    """World-frame features painted into the texture.

    ``roads``: (point (2,), unit direction (2,), width [m]) straight roads.
    ``court``: (centre (2,), yaw [rad from east], length, width [m]) or None.
    ``plazas``: (centre (2,), yaw, half x, half y [m]) paved rectangles (around buildings).
    """

    roads: tuple[tuple[tuple[float, float], tuple[float, float], float], ...] = ()
    court: tuple[tuple[float, float], float, float, float] | None = None
    plazas: tuple[tuple[tuple[float, float], float, float, float], ...] = field(default=())


def value_noise(shape: tuple[int, int], cell: float, rng: np.random.Generator) -> F32:
    """Smooth noise in [0, 1] (roughly) with feature size ``cell`` texels."""
    h, w = shape
    if cell <= 1.5:
        return rng.random(shape, dtype=np.float32)
    gh, gw = int(np.ceil(h / cell)) + 3, int(np.ceil(w / cell)) + 3
    small = rng.random((gh, gw), dtype=np.float32)
    big = cv2.resize(small, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
    o = int(cell)
    return np.ascontiguousarray(big[o : o + h, o : o + w])


def tileable_noise(n: int, cells: tuple[int, ...], rng: np.random.Generator) -> F32:
    """(n, n) periodic fractal noise in [0, 1]; each cell size must divide ``n``."""
    out = np.zeros((n, n), np.float32)
    amp, tot = 1.0, 0.0
    for c in cells:
        m = n // c
        small = np.pad(rng.random((m, m), dtype=np.float32), 2, mode="wrap")
        big = cv2.resize(small, ((m + 4) * c, (m + 4) * c), interpolation=cv2.INTER_CUBIC)
        out += amp * big[2 * c : 2 * c + n, 2 * c : 2 * c + n]
        tot += amp
        amp *= 0.6
    out /= tot
    return out


def detail_tile(rng: np.random.Generator, n: int = 1024) -> NDArray[np.uint8]:
    """Fine ground detail (grain, pebbles), 128 = neutral, tileable."""
    a = tileable_noise(n, (2, 4, 16), rng)
    a = (a - a.mean()) / (a.std() + 1e-6)
    return np.clip(128 + 40 * a, 0, 255).astype(np.uint8)


class _Canvas:
    """World -> texel drawing helpers on one (h, w, 3) float32 RGB image."""

    SHIFT = 3

    def __init__(self, img: F32, x0: float, y0: float, res: float) -> None:
        self.img, self.x0, self.y0, self.res = img, x0, y0, res
        self.h, self.w = img.shape[:2]

    def px(self, xy: NDArray[np.float64]) -> NDArray[np.int32]:
        xy = np.atleast_2d(xy)
        ij = np.stack([(xy[:, 0] - self.x0) / self.res, (xy[:, 1] - self.y0) / self.res], 1)
        return np.round(ij * (1 << self.SHIFT)).astype(np.int32)

    def mask(self) -> NDArray[np.uint8]:
        return np.zeros((self.h, self.w), np.uint8)

    def blend(
        self, m: NDArray[np.uint8], colour: F32, blur_m: float = 0.0, mod: F32 | None = None
    ) -> None:
        """Paint RGB ``colour`` (times the (h, w) brightness map ``mod``) through mask ``m``
        with soft edges (only inside the mask's bounding rectangle)."""
        x, y, bw, bh = cv2.boundingRect(m)
        if bw == 0 or bh == 0:
            return
        s = max(blur_m / self.res, 0.5) if blur_m > 0 else 0.0
        pad = int(np.ceil(3 * s)) + 1
        x0, y0 = max(x - pad, 0), max(y - pad, 0)
        x1, y1 = min(x + bw + pad, self.w), min(y + bh + pad, self.h)
        a = m[y0:y1, x0:x1].astype(np.float32) * (1.0 / 255.0)
        if s > 0:
            a = cv2.GaussianBlur(a, (0, 0), s)
        sub = self.img[y0:y1, x0:x1]
        c = np.asarray(colour, np.float32)
        if mod is not None:
            c = c * mod[y0:y1, x0:x1, None]
        sub += a[..., None] * (c - sub)

    def polyline(self, m: NDArray[np.uint8], xy: NDArray[np.float64], width_m: float) -> None:
        th = max(int(round(width_m / self.res)), 1)
        cv2.polylines(m, [self.px(xy)], False, 255, th, cv2.LINE_AA, self.SHIFT)

    def polygon(self, m: NDArray[np.uint8], xy: NDArray[np.float64]) -> None:
        cv2.fillPoly(m, [self.px(xy)], 255, cv2.LINE_AA, self.SHIFT)


def _rect(c: tuple[float, float], yaw: float, hx: float, hy: float) -> NDArray[np.float64]:
    u = np.array([np.cos(yaw), np.sin(yaw)])
    v = np.array([-np.sin(yaw), np.cos(yaw)])
    cc = np.asarray(c, float)
    return np.array(
        [cc + sx * hx * u + sy * hy * v for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    )


def _curve(rng: np.random.Generator, p0: NDArray[np.float64], length: float) -> NDArray[np.float64]:
    """A smooth random curve from ``p0`` (a path across a lawn) as (N, 2) points."""
    n = max(int(length / 0.5), 2)
    head = rng.uniform(0, 2 * np.pi)
    k = np.cumsum(rng.normal(0, 0.02, n))
    k = np.convolve(k, np.ones(15) / 15, mode="same")
    ang = head + np.cumsum(k)
    return p0 + np.cumsum(0.5 * np.stack([np.cos(ang), np.sin(ang)], 1), axis=0)


def make_ground_texture(
    style: str,
    terrain: Terrain,
    x0: float,
    y0: float,
    res: float,
    shape: tuple[int, int],
    features: TextureFeatures,
    sun: NDArray[np.float64],
    rng: np.random.Generator,
) -> NDArray[np.uint8]:
    """The ground texture (h, w, 3) uint8 BGR over the texels of ``(x0, y0, res, shape)``,
    with Lambert shading by the terrain normal and ``sun`` (ENU unit vector) baked in."""
    h, w = shape

    def noise(size_m: float) -> F32:
        return value_noise(shape, size_m / res, rng)

    low, mid, fine = noise(12.0), noise(2.5), noise(0.5)
    grain = noise(0.15)
    mix = np.clip(low * 1.6 - 0.3, 0, 1)[..., None]
    img = GRASS_A + mix * (GRASS_B - GRASS_A)
    img = img * (0.78 + 0.28 * mid + 0.14 * fine + 0.14 * grain)[..., None]
    img = img.astype(np.float32)
    cv = _Canvas(img, x0, y0, res)
    ext = np.array([w * res, h * res])
    lo = np.array([x0, y0])

    # patches: bare soil, dark/light grass, clover, flower beds, drawn premultiplied in one
    # layer (colour·alpha and alpha), blurred once, composited once
    n_patch = int(np.clip(ext[0] * ext[1] / 120.0, 20, 400))
    layer = np.zeros((h, w, 3), np.float32)
    alpha = np.zeros((h, w), np.float32)
    for _ in range(n_patch):
        c = lo + rng.random(2) * ext
        ax = rng.uniform(0.4, 4.0, 2)
        kind = rng.random()
        if kind < 0.3:
            col = DIRT * rng.uniform(0.8, 1.1)
        elif kind < 0.6:
            col = GRASS_A * rng.uniform(0.6, 0.85)
        elif kind < 0.85:
            col = GRASS_B * rng.uniform(1.05, 1.25)
        else:
            col = np.array(rng.choice([[0.85, 0.8, 0.3], [0.8, 0.35, 0.5], [0.9, 0.9, 0.85]]))
            col = col * 0.8 + 0.2 * GRASS_B
        centre = tuple(int(v) for v in cv.px(c)[0])
        axes = tuple(int(v) for v in np.round(ax / res * 8).astype(int))
        ang = float(rng.uniform(0, 180))
        cv2.ellipse(
            layer, centre, axes, ang, 0, 360, tuple(float(v) for v in col), -1, cv2.LINE_AA, 3
        )
        cv2.ellipse(alpha, centre, axes, ang, 0, 360, 1.0, -1, cv2.LINE_AA, 3)
    # small high-contrast specks (stones, tufts, leaves, litter): corners for feature trackers
    n_specks = int(np.clip(ext[0] * ext[1] * 1.5, 2000, 60000))
    sc = lo + rng.random((n_specks, 2)) * ext
    sr = rng.uniform(0.04, 0.25, n_specks)
    kinds = rng.random(n_specks)
    for c, r, kd in zip(sc, sr, kinds, strict=True):
        if kd < 0.4:
            col = DIRT * 0.6
        elif kd < 0.7:
            col = GRASS_A * 0.5
        elif kd < 0.9:
            col = CONCRETE * 1.1
        else:
            col = GRASS_B * 1.4
        ctr = tuple(int(v) for v in cv.px(c)[0])
        rad = max(int(r / res * 8), 8)
        cv2.circle(layer, ctr, rad, tuple(float(v) for v in col), -1, cv2.LINE_AA, 3)
        cv2.circle(alpha, ctr, rad, 1.0, -1, cv2.LINE_AA, 3)
    sblur = max(0.08 / res, 0.5)
    layer = cv2.GaussianBlur(layer, (0, 0), sblur)
    alpha = cv2.GaussianBlur(alpha, (0, 0), sblur)
    col_img = layer / np.maximum(alpha, 1e-3)[..., None] * (0.9 + 0.2 * mid[..., None])
    img += np.clip(alpha, 0, 1)[..., None] * (col_img - img)
    del layer, col_img

    # trodden dirt paths (grass) or paved walkways (campus)
    n_paths = max(int(ext.max() / 25), 3)
    m_dirt, m_paved = cv.mask(), cv.mask()
    for _ in range(n_paths):
        paved = style == "campus" and rng.random() < 0.6
        m = m_paved if paved else m_dirt
        cv.polyline(
            m, _curve(rng, lo + rng.random(2) * ext, ext.max() * 0.8), rng.uniform(0.8, 2.0)
        )
    cv.blend(m_dirt, DIRT * 0.95, 0.4, 0.85 + 0.25 * fine)
    cv.blend(m_paved, CONCRETE, 0.05, 0.85 + 0.25 * fine)

    for c, yaw, hx, hy in features.plazas:
        m = cv.mask()
        cv.polygon(m, _rect(c, yaw, hx, hy))
        cv.blend(m, CONCRETE, 0.02, 0.88 + 0.2 * fine)
        m = cv.mask()
        u = np.array([np.cos(yaw), np.sin(yaw)])
        v = np.array([-np.sin(yaw), np.cos(yaw)])
        for s in np.arange(-hx, hx, 1.2):
            cv.polyline(m, np.array(c) + np.array([s * u - hy * v, s * u + hy * v]), 0.04)
        for s in np.arange(-hy, hy, 1.2):
            cv.polyline(m, np.array(c) + np.array([s * v - hx * u, s * v + hx * u]), 0.04)
        cv.blend(m, CONCRETE * 0.7)

    for p, d, width in features.roads:
        pp, dd = np.asarray(p), np.asarray(d)
        nn = np.array([-dd[1], dd[0]])
        L = float(ext.max() * 2)
        m = cv.mask()
        cv.polyline(m, np.array([pp - L * dd, pp + L * dd]), width)
        cv.blend(m, ASPHALT, 0.05, 0.75 + 0.15 * mid + 0.2 * fine + 0.2 * grain)
        m = cv.mask()
        for side in (-1, 1):
            q = pp + side * (width / 2 - 0.3) * nn
            cv.polyline(m, np.array([q - L * dd, q + L * dd]), 0.15)
        for s in np.arange(-L, L, 9.0):
            cv.polyline(m, np.array([pp + s * dd, pp + (s + 3.0) * dd]), 0.15)
        cv.blend(m, PAINT)
        # a parking strip with bays beside the road
        m = cv.mask()
        for s in np.arange(-30.0, 30.0, 2.7):
            q = pp + (width / 2 + 1.0) * nn + s * dd
            cv.polyline(m, np.array([q, q + 5.0 * nn]), 0.12)
        cv.blend(m, PAINT * 0.95)

    if features.court is not None:
        c, yaw, L, W = features.court
        u = np.array([np.cos(yaw), np.sin(yaw)])
        v = np.array([-np.sin(yaw), np.cos(yaw)])
        cc = np.asarray(c, float)
        m = cv.mask()
        cv.polygon(m, _rect(c, yaw, L / 2 + 4, W / 2 + 4))
        cv.blend(m, ASPHALT, 0.05, 0.75 + 0.35 * fine + 0.25 * grain)
        m = cv.mask()
        cv.polygon(m, _rect(c, yaw, L / 2, W / 2))
        cv.blend(m, COURT, 0.02, 0.85 + 0.15 * mid + 0.12 * fine + 0.08 * grain)
        m = cv.mask()
        for sx in (-1, 1):
            cv.polygon(m, _rect(tuple(cc + sx * (L / 2 - 2.9) * u), yaw, 2.9, 2.45))
        cv.blend(m, COURT_KEY, 0.02)
        m = cv.mask()
        cv.polyline(
            m, np.vstack([_rect(c, yaw, L / 2, W / 2), _rect(c, yaw, L / 2, W / 2)[:1]]), 0.06
        )
        cv.polyline(m, np.array([cc - W / 2 * v, cc + W / 2 * v]), 0.06)
        a = np.linspace(0, 2 * np.pi, 64)
        circ = np.stack([np.cos(a), np.sin(a)], 1)
        cv.polyline(m, cc + 1.8 * circ, 0.06)
        for sx in (-1, 1):
            hoop = cc + sx * (L / 2 - 1.6) * u
            arc = np.linspace(-1.2, 1.2, 48)
            pts = (
                hoop[None]
                - sx * 6.75 * (np.cos(arc)[:, None] * u)
                + 6.75 * np.sin(arc)[:, None] * v
            )
            cv.polyline(m, pts, 0.06)
            cv.polyline(m, cc + sx * (L / 2 - 5.8) * u + 1.8 * circ, 0.06)
        cv.blend(m, PAINT)

    # shading by the terrain normal, from a coarse grid
    step = max(int(round(0.5 / res)), 1)
    gh, gw = h // step + 2, w // step + 2
    X, Y = np.meshgrid(x0 + res * step * np.arange(gw), y0 + res * step * np.arange(gh))
    n = terrain.normal(X, Y)
    shade = (0.55 + 0.45 * np.maximum(n @ sun, 0.0)).astype(np.float32)
    shade /= 0.55 + 0.45 * max(float(sun[2]), 0.0)  # flat ground keeps its colour
    shade_big = cv2.resize(shade, (gw * step, gh * step), interpolation=cv2.INTER_LINEAR)
    off = step // 2
    img *= shade_big[off : off + h, off : off + w, None]
    out = np.clip(img[..., ::-1] * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(out)
