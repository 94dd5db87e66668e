"""Per-feature depth filters: Gaussian × uniform inlier model (Vogiatzis & Hernández 2011).

Each seed models its inverse depth ``ρ`` as the mixture

    p(x | ρ, π) = π · N(x; ρ, τ²) + (1 − π) · U(x; 0, ρ_max)

with a Gaussian × Beta posterior ``N(ρ; μ, σ²) · Beta(π; a, b)``, updated moment-matched after
every measurement ``x`` (SVO's ``updateSeed``, Forster et al. 2014, Eq. 4 and the paper's
Eq. 3–4, where the source's σ formula is garbled — this is the published update).  The
measurement's standard deviation ``τ`` comes from one pixel of image noise along the
epipolar line (SVO ``computeTau``).  All arrays are vectorised over seeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eyesky.records import Array


@dataclass
class Seeds:
    """Vectorised filter state (mutable, owned by one frontend).

    ``mu``: (S,) inverse-depth mean [1/m]; ``sigma2``: (S,) its variance; ``a``, ``b``: (S,)
    Beta parameters (inlier / outlier counts); ``rho_range``: (S,) the uniform outlier
    support ``ρ_max`` [1/m].
    """

    mu: Array
    sigma2: Array
    a: Array
    b: Array
    rho_range: Array

    @classmethod
    def new(cls, depth_mean: Array, depth_min: Array) -> Seeds:
        """Seeds at ``depth_mean`` [m] with the outlier range up to ``1/depth_min``."""
        depth_mean = np.asarray(depth_mean, float)
        rho_range = 1.0 / np.asarray(depth_min, float) * np.ones_like(depth_mean)
        n = len(depth_mean)
        return cls(
            1.0 / depth_mean,
            rho_range**2 / 36.0,
            np.full(n, 10.0),
            np.full(n, 10.0),
            rho_range,
        )

    def __len__(self) -> int:
        return len(self.mu)

    def select(self, keep: Array) -> Seeds:
        return Seeds(
            self.mu[keep], self.sigma2[keep], self.a[keep], self.b[keep], self.rho_range[keep]
        )

    @staticmethod
    def concat(a: Seeds, b: Seeds) -> Seeds:
        return Seeds(
            np.r_[a.mu, b.mu],
            np.r_[a.sigma2, b.sigma2],
            np.r_[a.a, b.a],
            np.r_[a.b, b.b],
            np.r_[a.rho_range, b.rho_range],
        )

    def update(self, x: Array, tau2: Array, which: Array | None = None) -> None:
        """Bayesian update with inverse-depth measurements ``x`` (K,) of variance ``tau2``.

        ``which``: indices (K,) or a boolean mask of the seeds measured (default: all).
        """
        idx = np.arange(len(self.mu)) if which is None else np.asarray(which)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        if len(idx) == 0:
            return
        mu, s2, a, b = self.mu[idx], self.sigma2[idx], self.a[idx], self.b[idx]
        rr = self.rho_range[idx]
        norm_s = np.sqrt(s2 + tau2)
        s2n = 1.0 / (1.0 / s2 + 1.0 / tau2)
        m = s2n * (mu / s2 + x / tau2)
        c1 = a / (a + b) * np.exp(-0.5 * ((x - mu) / norm_s) ** 2) / (np.sqrt(2 * np.pi) * norm_s)
        c2 = b / (a + b) / rr
        z = np.maximum(c1 + c2, 1e-300)
        c1, c2 = c1 / z, c2 / z
        f = c1 * (a + 1) / (a + b + 1) + c2 * a / (a + b + 1)
        e = c1 * (a + 1) * (a + 2) / ((a + b + 1) * (a + b + 2)) + c2 * a * (a + 1) / (
            (a + b + 1) * (a + b + 2)
        )
        mu_new = c1 * m + c2 * mu
        s2_new = c1 * (s2n + m * m) + c2 * (s2 + mu * mu) - mu_new * mu_new
        a_new = (e - f) / (f - e / f)
        b_new = a_new * (1.0 - f) / f
        good = np.isfinite(mu_new) & np.isfinite(s2_new) & (s2_new > 0) & (a_new > 0)
        self.mu[idx] = np.where(good, mu_new, mu)
        self.sigma2[idx] = np.where(good, s2_new, s2)
        self.a[idx] = np.where(good, a_new, a)
        self.b[idx] = np.where(good, b_new, b)

    def converged(self, ratio: float) -> Array:
        """Seeds whose σ fell below ``rho_range / ratio`` (SVO: ratio 200), mask (S,)."""
        return np.sqrt(self.sigma2) < self.rho_range / ratio

    def inlier_ratio(self) -> Array:
        return self.a / (self.a + self.b)


def inverse_depth_tau2(
    ref_f: Array, depth: Array, ref_p_cur: Array, px_error_angle: float
) -> Array:
    """Variance (K,) of an inverse-depth measurement from one pixel of error (SVO ``computeTau``).

    ``ref_f``: (K, 3) unit bearings in the reference frame; ``depth``: (K,) [m] along them;
    ``ref_p_cur``: (3,) the current camera centre in the reference frame [m];
    ``px_error_angle``: the angle of one pixel, ``2·atan(1 / (2 f))`` [rad].
    """
    t = np.asarray(ref_p_cur, float)
    t_norm = max(float(np.linalg.norm(t)), 1e-9)
    a = ref_f * depth[:, None] - t
    a_norm = np.maximum(np.linalg.norm(a, axis=1), 1e-9)
    alpha = np.arccos(np.clip(ref_f @ t / t_norm, -1.0, 1.0))
    beta = np.arccos(np.clip(-(a @ t) / (t_norm * a_norm), -1.0, 1.0))
    beta_plus = beta + px_error_angle
    gamma_plus = np.pi - alpha - beta_plus
    z_plus = t_norm * np.sin(beta_plus) / np.maximum(np.sin(gamma_plus), 1e-9)
    tau = np.abs(z_plus - depth)
    tau_inv = 0.5 * (1.0 / np.maximum(depth - tau, 1e-3) - 1.0 / (depth + tau))
    return np.maximum(tau_inv, 1e-9) ** 2
