"""The simulated ground: a smooth analytic height field over the ENU world.

``height(x, y)`` [m] is zero (exactly) around home and is the sum of components:

- :class:`Ramp`: a planar slope band.  Along the unit direction ``(cos a, sin a)`` (ENU,
  ``a`` from east towards north) at signed distance ``s`` from home the height is
  ``grade · (hinge(s - start) - hinge(s - start - length))``, where ``hinge`` is a C¹
  quadratic blend of width ``blend`` between 0 and the identity.  Inside the band the ground
  is a plane of slope ``atan(grade)``; beyond it a terrace at ``grade · length``.
- :class:`Plateau`: a raised rounded rectangle of height ``height`` whose edge rises with a
  smoothstep over ``edge`` metres (centred on the rectangle's outline).

The terrain is rebuilt from ``scene.json`` with :meth:`Terrain.from_dict`; ``normal(x, y)``
gives the true ground normal (ENU, unit, up-pointing) a ground-plane estimator is scored on.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def _hinge(s: Array, w: float) -> Array:
    """C¹ blend of 0 (s < -w/2) and s (s > w/2): quadratic in between."""
    if w <= 0:
        return np.maximum(s, 0.0)
    return np.where(s <= -w / 2, 0.0, np.where(s >= w / 2, s, (s + w / 2) ** 2 / (2 * w)))


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class Ramp:
    """A slope band: uphill direction ``azimuth`` [rad, ENU from east], ``start`` and
    ``length`` [m] along it (signed distance from home), ``grade`` = tan(slope) (negative:
    downhill), ``blend`` [m] width of the rounded crease at both ends."""

    azimuth: float
    start: float
    length: float
    grade: float
    blend: float = 4.0

    @property
    def slope_deg(self) -> float:
        return float(np.degrees(np.arctan(abs(self.grade))))

    def height(self, x: Array, y: Array) -> Array:
        s = x * np.cos(self.azimuth) + y * np.sin(self.azimuth)
        b = self.blend
        return self.grade * (_hinge(s - self.start, b) - _hinge(s - self.start - self.length, b))

    def inside(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.bool_]:
        """Where the ground is exactly the ramp's plane (away from both creases)."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        s = x * np.cos(self.azimuth) + y * np.sin(self.azimuth)
        return (s > self.start + self.blend / 2) & (s < self.start + self.length - self.blend / 2)


@dataclass(frozen=True)
class Plateau:
    """A raised area: centre ``(cx, cy)`` [m ENU], half sizes ``(hx, hy)`` [m] along its own
    axes rotated by ``yaw`` [rad from east], corner radius ``corner`` [m], ``height`` [m]
    (negative: a hollow), edge rise width ``edge`` [m] (smoothstep; max slope
    ``atan(1.5·height/edge)``)."""

    cx: float
    cy: float
    hx: float
    hy: float
    yaw: float
    height: float
    edge: float = 8.0
    corner: float = 4.0

    @property
    def max_edge_slope_deg(self) -> float:
        return float(np.degrees(np.arctan(1.5 * abs(self.height) / self.edge)))

    def sdf(self, x: Array, y: Array) -> Array:
        """Signed distance to the rounded-rectangle outline [m] (negative inside)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        dx, dy = x - self.cx, y - self.cy
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        r = min(self.corner, self.hx, self.hy)
        qx, qy = np.abs(lx) - self.hx + r, np.abs(ly) - self.hy + r
        outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
        return outside + np.minimum(np.maximum(qx, qy), 0.0) - r

    def height_at(self, x: Array, y: Array) -> Array:
        return self.height * _smoothstep(0.5 - self.sdf(x, y) / self.edge)

    def top(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.bool_]:
        """Where the plateau is at its full height (flat top)."""
        return self.sdf(np.asarray(x, float), np.asarray(y, float)) < -self.edge / 2


@dataclass(frozen=True)
class Terrain:
    """Sum of ramps and plateaus; z = 0 at home (the take-off point) and around it."""

    ramps: tuple[Ramp, ...] = ()
    plateaus: tuple[Plateau, ...] = ()
    flat_radius: float = field(default=8.0)

    def height(self, x: ArrayLike, y: ArrayLike) -> Array:
        """Ground height [m, ENU up] at east ``x``, north ``y`` [m]; any broadcastable shapes."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        h = np.zeros(np.broadcast(x, y).shape)
        for r in self.ramps:
            h = h + r.height(x, y)
        for p in self.plateaus:
            h = h + p.height_at(x, y)
        return h

    def gradient(self, x: ArrayLike, y: ArrayLike, eps: float = 1e-3) -> tuple[Array, Array]:
        """(dh/dx, dh/dy) [m/m] by central differences of the analytic height."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        gx = (self.height(x + eps, y) - self.height(x - eps, y)) / (2 * eps)
        gy = (self.height(x, y + eps) - self.height(x, y - eps)) / (2 * eps)
        return gx, gy

    def normal(self, x: ArrayLike, y: ArrayLike) -> Array:
        """Unit up-pointing ground normal (..., 3) in ENU."""
        gx, gy = self.gradient(x, y)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def slope_deg(self, x: ArrayLike, y: ArrayLike) -> Array:
        """Slope angle of the ground [deg]."""
        return np.degrees(np.arccos(np.clip(self.normal(x, y)[..., 2], -1.0, 1.0)))

    def grid(self, x0: float, y0: float, res: float, nx: int, ny: int) -> NDArray[np.float32]:
        """(ny, nx, 3) float32 samples ``(h, dh/dx, dh/dy)`` at ``x = x0 + i·res``,
        ``y = y0 + j·res`` (row j, column i), for bilinear look-ups with ``cv2.remap``."""
        xs = x0 + res * np.arange(nx)
        ys = y0 + res * np.arange(ny)
        X, Y = np.meshgrid(xs, ys)
        gx, gy = self.gradient(X, Y)
        return np.stack([self.height(X, Y), gx, gy], axis=-1).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (the ``terrain`` entry of ``gt/scene.json``)."""
        return {
            "model": "eyesky.sim.terrain.Terrain",
            "height": "sum of ramps (C1 hinge bands) and plateaus (smoothstep rounded boxes)",
            "flat_radius": self.flat_radius,
            "ramps": [asdict(r) | {"slope_deg": r.slope_deg} for r in self.ramps],
            "plateaus": [
                asdict(p) | {"max_edge_slope_deg": p.max_edge_slope_deg} for p in self.plateaus
            ],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Terrain:
        """Inverse of :meth:`to_dict` (derived keys such as ``slope_deg`` are ignored)."""
        rk = set(Ramp.__dataclass_fields__)
        pk = set(Plateau.__dataclass_fields__)
        return cls(
            ramps=tuple(Ramp(**{k: v for k, v in r.items() if k in rk}) for r in d["ramps"]),
            plateaus=tuple(
                Plateau(**{k: v for k, v in p.items() if k in pk}) for p in d["plateaus"]
            ),
            flat_radius=float(d.get("flat_radius", 8.0)),
        )
