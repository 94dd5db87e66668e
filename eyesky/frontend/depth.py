"""Multi-view depth of small image regions: ZNCC epipolar search, depth filters, propagation.

For a reference frame (the newest) and pixels ``u`` in it, each earlier frame of a sliding
window (poses from VO) gives one depth measurement per pixel by **epipolar search**: inverse
depths ``ρ`` sampled uniformly in ``[1/d_max, 1/d_min]``, the point ``π(T · ρ⁻¹ · f(u))``
projected into the other frame, and the square patch there scored against the reference
patch by **zero-mean normalised cross-correlation** (the paper's Eq. 2 misprints NCC; this is
ZNCC)::

    ZNCC(a, b) = Σ (a − ā)(b − b̄) / sqrt(Σ (a − ā)² · Σ (b − b̄)²)        ∈ [−1, 1]

The best sample is refined by a parabola through its neighbours; its variance is one pixel
along the epipolar line (SVO's ``computeTau``).  Measurements from all frames of the window
are fused per pixel by the Gaussian × uniform **depth filter** (:mod:`._depthfilter`).
**PatchMatch-style propagation** then fills low-texture or ambiguous pixels: each pixel tries
its grid neighbours' depths and keeps the one with the best ZNCC summed over the window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eyesky.frontend._depthfilter import Seeds, inverse_depth_tau2
from eyesky.frontend._geometry import inv_T, transform
from eyesky.frontend._image import patch_offsets, sample
from eyesky.frontend.config import DepthConfig
from eyesky.records import Array, Camera

__all__ = ["DepthConfig", "DepthResult", "epipolar_search", "patch_depths", "zncc"]


@dataclass(frozen=True)
class DepthResult:
    """Per reference pixel: ``depth`` (N,) along the optical axis [m] (NaN where none),
    ``sigma_rho`` (N,) inverse-depth σ [1/m], ``score`` (N,) mean ZNCC over the window,
    ``n_meas`` (N,) measurements fused, ``propagated`` (N,) depth taken from a neighbour."""

    depth: Array
    sigma_rho: Array
    score: Array
    n_meas: np.ndarray
    propagated: np.ndarray


def zncc(a: Array, b: Array) -> Array:
    """ZNCC of patches along the last axis (..., P) -> (...); 0 where either is flat."""
    a = a - a.mean(axis=-1, keepdims=True)
    b = b - b.mean(axis=-1, keepdims=True)
    den = np.sqrt(np.sum(a * a, axis=-1) * np.sum(b * b, axis=-1))
    return np.where(den > 1e-9, np.sum(a * b, axis=-1) / np.maximum(den, 1e-9), 0.0)


def _zncc_each(a: Array, b: Array) -> Array:
    """ZNCC of each reference patch ``a`` (N, P) against its candidates ``b`` (N, S, P) ->
    (N, S): :func:`zncc`'s arithmetic, value for value, with the reference's mean and energy
    computed once instead of once per candidate (the search's costliest step)."""
    a = a - a.mean(axis=-1, keepdims=True)
    b = b - b.mean(axis=-1, keepdims=True)
    den = np.sqrt(np.sum(a * a, axis=-1)[:, None] * np.sum(b * b, axis=-1))
    num = np.sum(a[:, None, :] * b, axis=-1)
    return np.where(den > 1e-9, num / np.maximum(den, 1e-9), 0.0)


def _scores(
    ref_patch: Array,
    other: np.ndarray,
    camera: Camera,
    other_T_ref: Array,
    rays: Array,
    rho: Array,
    offs: Array,
) -> Array:
    """ZNCC (N, S) of reference patches against the other image at inverse depths rho (N, S)."""
    n, s = rho.shape
    p = rays[:, None, :] / rho[..., None]  # (N, S, 3) in the reference frame
    q = transform(other_T_ref, p.reshape(-1, 3))
    front = q[:, 2] > 1e-3
    uv = camera.project(np.where(front[:, None], q, 1.0))
    x = uv[:, :1] + offs[:, 0]
    y = uv[:, 1:] + offs[:, 1]
    patches = sample(other, x, y, outside=-1.0)  # (N·S, P); -1 outside the image
    sc = _zncc_each(ref_patch, patches.reshape(n, s, -1)).reshape(-1)
    bad = ~front | np.any(patches < 0, axis=1)
    return np.where(bad, -1.0, sc).reshape(n, s)


def epipolar_search(
    ref: np.ndarray,
    other: np.ndarray,
    camera: Camera,
    other_T_ref: Array,
    uv: Array,
    config: DepthConfig | None = None,
    rho_bounds: tuple[Array, Array] | None = None,
) -> tuple[Array, Array, Array]:
    """Best depth of each reference pixel along its epipolar line in ``other``.

    ``ref``, ``other``: float32 grey images; ``other_T_ref``: (4, 4); ``uv``: (N, 2) pixels.
    ``rho_bounds``: per pixel ``(ρ_lo, ρ_hi)`` (N,), (N,) [1/m] along the unit bearing, the
    segment searched instead of ``[1/depth_max, 1/depth_min]`` (a prior on where the ground
    can be shortens the segment, so fewer samples cover it at the same pixel spacing).
    Returns the inverse depth along the unit bearing ρ (N,) [1/m] (NaN where no sample scored
    ``zncc_min`` or the segment is shorter than ``min_parallax_px``), its variance (N,) and
    the best ZNCC (N,).
    """
    c = config or DepthConfig()
    n = len(uv)
    offs = patch_offsets(c.patch)
    rays = camera.rays(uv)
    ref_patch = sample(ref, uv[:, :1] + offs[:, 0], uv[:, 1:] + offs[:, 1], outside=-1.0)
    rho_out = np.full(n, np.nan)
    var_out = np.full(n, np.nan)
    best_sc = np.full(n, -1.0)
    if n == 0:
        return rho_out, var_out, best_sc
    if rho_bounds is None:
        rho_lo = np.full(n, 1.0 / c.depth_max)
        rho_hi = np.full(n, 1.0 / c.depth_min)
    else:
        rho_lo, rho_hi = (np.asarray(b, float).reshape(n) for b in rho_bounds)
    # The segment's length in pixels: a search with no parallax measures nothing.
    near = camera.project(transform(other_T_ref, rays / rho_hi[:, None]))
    far = camera.project(transform(other_T_ref, rays / rho_lo[:, None]))
    seg = np.linalg.norm(near - far, axis=1)
    # Enough samples that neighbours are ≤ ~1 px apart, capped.
    s = int(min(max(c.n_samples, np.nanmax(seg) if np.isfinite(seg).any() else 0), 4 * c.n_samples))
    if rho_bounds is None:  # one segment for all pixels
        rho = np.linspace(rho_lo[0], rho_hi[0], s)[None, :].repeat(n, axis=0)
    else:
        rho = rho_lo[:, None] + (rho_hi - rho_lo)[:, None] * np.linspace(0.0, 1.0, s)[None, :]
    sc = _scores(ref_patch, other, camera, other_T_ref, rays, rho, offs)
    k = np.argmax(sc, axis=1)
    best_sc = sc[np.arange(n), k]
    # Parabola through the best sample and its neighbours, in ρ.
    km, kp = np.clip(k - 1, 0, s - 1), np.clip(k + 1, 0, s - 1)
    y0, ym, yp = best_sc, sc[np.arange(n), km], sc[np.arange(n), kp]
    den = ym - 2 * y0 + yp
    shift = np.where(
        (k > 0) & (k < s - 1) & (den < -1e-9),
        0.5 * (ym - yp) / np.where(den < -1e-9, den, -1.0),
        0.0,
    )
    step = (rho_hi - rho_lo) / (s - 1)
    rho_best = rho[np.arange(n), k] + np.clip(shift, -1, 1) * step
    ok = (best_sc >= c.zncc_min) & (seg >= c.min_parallax_px) & (k > 0) & (k < s - 1)
    ok &= np.std(ref_patch, axis=1) >= c.min_texture
    if ok.any():
        ref_p_other = inv_T(other_T_ref)[:3, 3]
        px_angle = 2.0 * math.atan(c.px_sigma / (2.0 * camera.fx))
        d = 1.0 / rho_best[ok]
        var_out[ok] = inverse_depth_tau2(rays[ok], d, ref_p_other, px_angle)
        rho_out[ok] = rho_best[ok]
    return rho_out, var_out, best_sc


def patch_depths(
    ref: np.ndarray,
    others: list[tuple[np.ndarray, Array]],
    camera: Camera,
    uv: Array,
    grid_shape: tuple[int, int] | None = None,
    config: DepthConfig | None = None,
    rho_bounds: tuple[Array, Array] | None = None,
) -> DepthResult:
    """Depths of reference pixels from a window of other frames, filtered and propagated.

    ``ref``: grey image (uint8 or float32) of the reference frame; ``others``: (image,
    ``other_T_ref`` (4, 4)) of the window's other frames; ``uv``: (N, 2) reference pixels,
    row-major on a grid of ``grid_shape`` (rows, cols) when propagation is wanted;
    ``rho_bounds``: per-pixel search segments (:func:`epipolar_search`), which also set each
    depth filter's outlier range (``ρ_hi``, as ``1/depth_min`` does without them).
    """
    c = config or DepthConfig()
    n = len(uv)
    ref32 = np.asarray(ref, np.float32)
    others32 = [(np.asarray(img, np.float32), T) for img, T in others]
    rays = camera.rays(uv) if n else np.zeros((0, 3))
    if rho_bounds is None:
        d_min = np.full(n, c.depth_min)
        d_mid = np.full(n, math.sqrt(c.depth_min * c.depth_max))
    else:
        lo, hi = (np.asarray(b, float).reshape(n) for b in rho_bounds)
        if np.any(~(lo > 0)) or np.any(~(hi > lo)):
            raise ValueError("rho_bounds must satisfy 0 < rho_lo < rho_hi for every pixel")
        d_min, d_mid = 1.0 / hi, 1.0 / np.sqrt(lo * hi)
    seeds = Seeds.new(d_mid, d_min)
    n_meas = np.zeros(n, int)
    for img, T in others32:
        rho, var, _ = epipolar_search(ref32, img, camera, T, uv, c, rho_bounds)
        m = np.isfinite(rho)
        # A seed starts at its first measurement (a pair of frames then gives a depth); the
        # later ones update it through the mixture model, and outliers lower a/(a+b).
        first = m & (n_meas == 0)
        seeds.mu[first], seeds.sigma2[first] = rho[first], var[first]
        later = m & (n_meas > 0)
        seeds.update(rho[later], var[later], np.flatnonzero(later))
        n_meas += m
    good = (n_meas >= c.min_measurements) & seeds.converged(c.converge_ratio)
    good &= seeds.inlier_ratio() >= 0.5
    rho = np.where(good, seeds.mu, np.nan)
    propagated = np.zeros(n, bool)
    offs = patch_offsets(c.patch)
    ref_patch = (
        sample(ref32, uv[:, :1] + offs[:, 0], uv[:, 1:] + offs[:, 1], outside=-1.0) if n else None
    )

    def window_score(rho_try: Array) -> Array:
        """Mean ZNCC over the window of each pixel at the given inverse depths (N,)."""
        tot = np.zeros(n)
        cnt = np.zeros(n)
        ok = np.isfinite(rho_try)
        if not ok.any():
            return np.full(n, -1.0)
        for img, T in others32:
            sc = _scores(ref_patch[ok], img, camera, T, rays[ok], rho_try[ok, None], offs)[:, 0]
            valid = sc > -1.0
            tot[np.flatnonzero(ok)[valid]] += sc[valid]
            cnt[np.flatnonzero(ok)[valid]] += 1
        return np.where(cnt > 0, tot / np.maximum(cnt, 1), -1.0)

    score = window_score(rho)
    if grid_shape is not None and n and others32:
        rows, cols = grid_shape
        if rows * cols != n:
            raise ValueError(f"grid_shape {grid_shape} does not match {n} pixels")
        for p in range(c.propagation_passes):
            # PatchMatch: each pixel tries its left/up (even pass) or right/down neighbour.
            r = rho.reshape(rows, cols)
            shifted = []
            if p % 2 == 0:
                shifted.append(np.c_[np.full((rows, 1), np.nan), r[:, :-1]])
                shifted.append(np.r_[np.full((1, cols), np.nan), r[:-1]])
            else:
                shifted.append(np.c_[r[:, 1:], np.full((rows, 1), np.nan)])
                shifted.append(np.r_[r[1:], np.full((1, cols), np.nan)])
            for cand in shifted:
                cand = cand.ravel()
                sc = window_score(cand)
                better = np.isfinite(cand) & (sc > np.maximum(score, c.zncc_min))
                rho = np.where(better, cand, rho)
                score = np.where(better, sc, score)
                propagated |= better & ~good
    depth = (
        np.where(np.isfinite(rho), rays[:, 2] / np.where(np.isfinite(rho), rho, 1.0), np.nan)
        if n
        else np.zeros(0)
    )
    return DepthResult(depth, np.sqrt(seeds.sigma2), score, n_meas, propagated)
