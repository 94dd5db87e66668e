"""The robust plane fit shared by the ground planes and the VO's initialisation (numpy only).

RANSAC on three points, then total least squares through the inliers' centroid (the paper's
Cramer's-rule solution, Sec. 3.3, is the same least squares), with the covariance of the
plane from the inliers' scatter.
"""

from __future__ import annotations

import numpy as np

from eyesky.records import Array

__all__ = ["fit_plane"]


def fit_plane(
    p: Array, threshold: float, iters: int, rng: np.random.Generator
) -> tuple[Array, float, Array, Array] | None:
    """RANSAC + total least squares plane through (N, 3) points.

    Returns ``(n, d, inliers (N,), cov)`` for ``n·x + d = 0`` (|n| = 1), with ``cov`` (3, 3)
    of (two normal tangent angles [rad] in the basis ``B`` orthogonal to ``n`` from
    :func:`_tangent_basis`, ``d`` [m]); None with fewer than 3 inliers.
    """
    m = len(p)
    if m < 3:
        return None
    idx = rng.integers(0, m, size=(iters, 3))
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    n = np.cross(b - a, c - a)  # all hypotheses at once
    nn = np.linalg.norm(n, axis=1)
    good = nn > 1e-9
    if not good.any():
        return None
    n = n[good] / nn[good, None]
    dist = np.abs(p @ n.T - np.sum(n * a[good], axis=1))  # (N, H)
    counts = np.sum(dist < threshold, axis=0)
    h = int(np.argmax(counts))
    if counts[h] < 3:
        return None
    best = dist[:, h] < threshold
    inl = best
    for _ in range(2):  # least squares on the inliers, re-select, refit
        q = p[inl]
        c = q.mean(axis=0)
        n = np.linalg.svd(q - c)[2][-1]
        d = -float(n @ c)
        inl = np.abs(p @ n + d) < threshold
        if inl.sum() < 3:
            return None
    q = p[inl]
    c = q.mean(axis=0)
    _, sv, vt = np.linalg.svd(q - c)
    n = vt[-1]
    d = -float(n @ c)
    k = len(q)
    r = q @ n + d
    sigma2 = float(np.sum(r**2)) / max(k - 3, 1)
    # Normal: small rotation ε of n along B: r_i ≈ (q_i − c)·B ε → Cov(ε) = σ² (Aᵀ A)⁻¹.
    B = _tangent_basis(n)
    A = (q - c) @ B
    cov_eps = sigma2 * np.linalg.inv(A.T @ A + 1e-12 * np.eye(2))
    # d = −n·c: Var from the centroid (σ²/k) and from the normal through c.
    J = -(c @ B)
    var_d = sigma2 / k + float(J @ cov_eps @ J)
    cov = np.zeros((3, 3))
    cov[:2, :2] = cov_eps
    cov[:2, 2] = cov[2, :2] = cov_eps @ J
    cov[2, 2] = var_d
    return n, d, inl, cov


def _tangent_basis(n: Array) -> Array:
    """(3, 2) orthonormal basis of the plane orthogonal to unit ``n``."""
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(n, b1)], axis=1)
