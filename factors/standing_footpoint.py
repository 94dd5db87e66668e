"""An object standing on the ground, seen by a camera: conditioned on both, informing neither.

One factor per object state, on (``world_T_cam``, ``world_p_obj``, ``world_T_ground``)::

    r = [ π(K, world_T_cam⁻¹ · q) − uv ;  n · (world_p_obj − o) ]      (3,) [px, px, m]

``q`` the footprint's near edge (:mod:`.extent_footpoint`; the point itself for radius 0),
``n`` / ``o`` the ground frame's up-axis and origin (:mod:`.ground_frame`).  The residual is
that of :mod:`.extent_footpoint` plus :func:`.ground_frame.make_on_ground_factors`' height, in
one factor and without the extra ``ground_p_obj`` variable.

**The Jacobians are one-way**: the object's (3, 3) is exact; the camera's and the ground's are
zero.  The factor *uses* the current camera and ground (its residual moves with them, and the
smoother relinearises it when they move), but its linearisation carries no information back
to them: the camera and the ground are estimated from their own sensors, and each object is
localised given them — the paper's back-projection, smoothed over the track.

Why not fully coupled.  Objects measure ranges only up to the scene's scale, and a moving
object's constant-velocity residuals (pixel noise times range, plus its true accelerations)
shrink with the scale.  The maximum a posteriori estimate over hundreds of object states
therefore shrinks the scene: measured on the project's simulator, an unobserved 12 m ground
cell under a drone at 8 m rose 5.9 m, and with well-observed planes the camera sank 1.2 m
below its barometer instead; both turned objects' errors of 0.5 m into 10 m.  The joint
posterior's marginal likelihood would cancel the pull (its log-determinant grows as the scene
shrinks); least squares has no such term, so the coupling is cut where the bias enters.
The camera's own uncertainty is added to each object's covariance afterwards (the estimator's
``object covariance``), since this factor does not carry it.

Numerically checked in the tests: the object Jacobian against central differences, and that
the residual does move with the camera and the ground (so the zero blocks are a choice, not a
missed dependence).
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from . import extent_footpoint
from ._geometry import Array

__all__ = [
    "hit_sensitivities",
    "hit_sensitivity",
    "make_standing_footpoint_factor",
    "observed_points",
    "residual",
]

_ZERO6 = np.zeros((3, 6))


def residual(
    world_T_cam: gtsam.Pose3,
    world_p_obj: ArrayLike,
    world_T_ground: gtsam.Pose3,
    uv: ArrayLike,
    K: gtsam.Cal3_S2,
    radius: float,
    compute_jacobians: bool = True,
) -> tuple[Array, Array | None]:
    """The (3,) residual [px, px, m] and ``res_D_world_p_obj`` (3, 3) (the only non-zero one)."""
    p = np.asarray(world_p_obj, dtype=float)
    r2, J = extent_footpoint.residual(world_T_cam, p, uv, K, radius, compute_jacobians)
    n = np.asarray(world_T_ground.rotation().matrix(), dtype=float)[:, 2]
    h = float(n @ (p - np.asarray(world_T_ground.translation(), dtype=float)))
    r = np.r_[r2, h]
    if J is None:
        return r, None
    return r, np.vstack([J[1], n])


def hit_sensitivity(
    world_T_cam: gtsam.Pose3, world_T_ground: gtsam.Pose3, cam_ray: ArrayLike
) -> tuple[Array, Array, Array] | None:
    """Where the camera ray ``cam_ray`` (3,) (optical frame) meets the ground frame's plane,
    and that point's Jacobians in the camera and the ground (each (3, 6), right perturbations
    ``[ω; v]``): what carries their uncertainty into an object the factor above localises
    *given* them.  None when the ray misses the plane.

    ``p = c + s d``, ``d = R r̂``, ``s = n·(o − c) / (n·d)``, ``A = I − d nᵀ / (n·d)``::

        ∂p/∂(ω, v)_cam    = [ −s A R [r̂]× ,  A R ]
        ∂p/∂(φ, u)_ground = [ −d (o − p)ᵀ R_g [e_z]× / (n·d) ,  d nᵀ R_g / (n·d) ]
    """
    r = np.asarray(cam_ray, dtype=float)
    r = r / np.linalg.norm(r)
    R = np.asarray(world_T_cam.rotation().matrix(), dtype=float)
    c = np.asarray(world_T_cam.translation(), dtype=float)
    Rg = np.asarray(world_T_ground.rotation().matrix(), dtype=float)
    o = np.asarray(world_T_ground.translation(), dtype=float)
    n, d = Rg[:, 2], R @ r
    nd = float(n @ d)
    if abs(nd) < 1e-9:
        return None
    s = float(n @ (o - c)) / nd
    if s <= 0.0:
        return None
    p = c + s * d
    A = np.eye(3) - np.outer(d, n) / nd
    AR = A @ R
    J_cam = np.hstack([-s * AR @ gtsam.SO3.Hat(r), AR])
    ez_hat = gtsam.SO3.Hat(np.array([0.0, 0.0, 1.0]))
    J_ground = np.hstack([-np.outer(d, o - p) @ Rg @ ez_hat / nd, np.outer(d, n) @ Rg / nd])
    return p, J_cam, J_ground


def _error(
    uv: Array,
    K: gtsam.Cal3_S2,
    radius: float,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H,
) -> Array:
    kx, kp, kg = this.keys()
    r, J = residual(
        values.atPose3(kx), values.atPoint3(kp), values.atPose3(kg), uv, K, radius, H is not None
    )
    if H is not None and J is not None:
        H[0], H[1], H[2] = _ZERO6, J, _ZERO6
    return r


def make_standing_footpoint_factor(
    pose_key: int,
    point_key: int,
    ground_key: int,
    uv: ArrayLike,
    K: gtsam.Cal3_S2,
    radius: float,
    sigma_px: float,
    sigma_ground: float,
    robust_k: float | None = None,
) -> gtsam.CustomFactor:
    """The factor on (``world_T_cam``, ``world_p_obj``, ``world_T_ground``): pixel noise
    ``sigma_px``, height above the plane ``sigma_ground`` [m]; ``robust_k``: Huber threshold
    [whitened σ] on the whole residual, or None."""
    if not (np.isfinite(radius) and radius >= 0.0):
        raise ValueError(f"footprint radius must be >= 0 m, got {radius}")
    if not (sigma_px > 0.0 and sigma_ground > 0.0):
        raise ValueError(f"sigmas must be > 0, got {sigma_px} px, {sigma_ground} m")
    uv_arr = np.asarray(uv, dtype=float).reshape(2)
    noise: gtsam.noiseModel.Base = gtsam.noiseModel.Diagonal.Sigmas(
        np.array([sigma_px, sigma_px, sigma_ground])
    )
    if robust_k is not None:
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(robust_k), noise
        )
    return gtsam.CustomFactor(
        noise,
        gtsam.KeyVector([pose_key, point_key, ground_key]),
        partial(_error, uv_arr, K, float(radius)),
    )


def observed_points(
    world_R_cam: ArrayLike,
    world_c: ArrayLike,
    ground_n: ArrayLike,
    ground_o: ArrayLike,
    cam_rays: ArrayLike,
    radius: ArrayLike,
    fx: float,
    fy: float,
) -> tuple[Array, Array, Array]:
    """The object points that make :func:`residual` zero, for ``M`` footpoints at once.

    The residual's three rows (two pixels, the height above the plane) in three unknowns have
    one root: with ``d = R r̂`` and ``ĥ`` the unit horizontal of ``d``, the near edge is on the
    ray, ``q = c + s d``, and the centre ``p = q + radius · ĥ`` is on the plane, so
    ``s = n·(o − c − radius ĥ) / (n·d)``.  Given the camera and the ground the footpoint is
    therefore a measurement of the point itself, with information ``Jᵀ Σ⁻¹ J`` (``J`` the
    residual's (3, 3) Jacobian at the root): what lets an object's track be smoothed outside
    the camera's graph, as a linear-Gaussian chain.

    Arguments are stacked: ``world_R_cam`` (M, 3, 3), ``world_c`` / ``ground_n`` / ``ground_o``
    / ``cam_rays`` (M, 3) (``cam_rays`` in the optical frame, e.g. ``K⁻¹ [u, v, 1]``),
    ``radius`` (M,).  Returns ``p`` (M, 3), ``J`` (M, 3, 3) and ``ok`` (M,): False where the
    ray misses the plane (upward, grazing, or beyond 2 km), whose rows are NaN.
    """
    R = np.asarray(world_R_cam, dtype=float).reshape(-1, 3, 3)
    c = np.asarray(world_c, dtype=float).reshape(-1, 3)
    n = np.asarray(ground_n, dtype=float).reshape(-1, 3)
    o = np.asarray(ground_o, dtype=float).reshape(-1, 3)
    rays = np.asarray(cam_rays, dtype=float).reshape(-1, 3)
    rad = np.broadcast_to(np.asarray(radius, dtype=float), (len(R),))
    d = np.einsum("mij,mj->mi", R, rays / np.linalg.norm(rays, axis=1, keepdims=True))
    flat = np.array([1.0, 1.0, 0.0])
    dh = d * flat
    dh_norm = np.linalg.norm(dh, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u_h = np.where(dh_norm[:, None] > 1e-9, dh / dh_norm[:, None], 0.0)
        nd = np.einsum("mi,mi->m", n, d)
        s = np.einsum("mi,mi->m", n, o - c - rad[:, None] * u_h) / nd
        p = c + s[:, None] * d + rad[:, None] * u_h
        ok = (nd < -1e-3) & (s > 0.0) & (s < 2000.0) & np.all(np.isfinite(p), axis=1)
        # The residual's Jacobian in p at the root: the extent's chain rule (see
        # extent_footpoint), the pinhole's, and the plane's normal for the height row.
        h = (p - c) * flat
        hn = np.linalg.norm(h, axis=1)
        far = (hn >= extent_footpoint._MIN_H) & (rad > 0.0)
        u = np.where(far[:, None], h / np.where(far, hn, 1.0)[:, None], 0.0)
        J_u = (np.eye(3)[None] - u[:, :, None] * u[:, None, :]) * flat[None, None, :]
        J_u = J_u / np.where(far, hn, 1.0)[:, None, None]
        q_D_p = np.eye(3)[None] - np.where(far, rad, 0.0)[:, None, None] * J_u
        cam_q = np.einsum("mji,mj->mi", R, c + s[:, None] * d - c)
        z = cam_q[:, 2]
        pi = np.zeros((len(R), 2, 3))
        pi[:, 0, 0] = fx / z
        pi[:, 0, 2] = -fx * cam_q[:, 0] / z**2
        pi[:, 1, 1] = fy / z
        pi[:, 1, 2] = -fy * cam_q[:, 1] / z**2
        J2 = pi @ np.transpose(R, (0, 2, 1)) @ q_D_p
    J = np.concatenate([J2, n[:, None, :]], axis=1)
    p[~ok] = np.nan
    J[~ok] = np.nan
    return p, J, ok


def hit_sensitivities(
    world_T_cam: gtsam.Pose3, ground_R: ArrayLike, ground_o: ArrayLike, cam_rays: ArrayLike
) -> tuple[Array, Array, Array]:
    """:func:`hit_sensitivity` for ``M`` rays of one camera at once: ground frames'
    rotations ``ground_R`` (M, 3, 3) and origins ``ground_o`` (M, 3), rays (M, 3).  Returns
    ``J_cam`` (M, 3, 6), ``J_ground`` (M, 3, 6) and ``ok`` (M,) (False where the ray misses
    its plane; those rows are zero)."""
    Rg = np.asarray(ground_R, dtype=float).reshape(-1, 3, 3)
    o = np.asarray(ground_o, dtype=float).reshape(-1, 3)
    r = np.asarray(cam_rays, dtype=float).reshape(-1, 3)
    r = r / np.linalg.norm(r, axis=1, keepdims=True)
    R = np.asarray(world_T_cam.rotation().matrix(), dtype=float)
    c = np.asarray(world_T_cam.translation(), dtype=float)
    M = len(r)
    n = Rg[:, :, 2]
    d = r @ R.T
    nd = np.einsum("mi,mi->m", n, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.einsum("mi,mi->m", n, o - c) / nd
    ok = (np.abs(nd) >= 1e-9) & (s > 0.0) & np.isfinite(s)
    nd_ = np.where(ok, nd, 1.0)
    s_ = np.where(ok, s, 0.0)
    p = c + s_[:, None] * d
    A = np.eye(3)[None] - d[:, :, None] * n[:, None, :] / nd_[:, None, None]
    AR = A @ R
    r_hat = np.zeros((M, 3, 3))
    r_hat[:, 0, 1], r_hat[:, 0, 2] = -r[:, 2], r[:, 1]
    r_hat[:, 1, 0], r_hat[:, 1, 2] = r[:, 2], -r[:, 0]
    r_hat[:, 2, 0], r_hat[:, 2, 1] = -r[:, 1], r[:, 0]
    J_cam = np.concatenate([-s_[:, None, None] * AR @ r_hat, AR], axis=2)
    ez_hat = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    J_rot = -(d[:, :, None] * (o - p)[:, None, :]) @ Rg @ ez_hat / nd_[:, None, None]
    J_tr = (d[:, :, None] * n[:, None, :]) @ Rg / nd_[:, None, None]
    J_ground = np.concatenate([J_rot, J_tr], axis=2)
    J_cam[~ok] = 0.0
    J_ground[~ok] = 0.0
    return J_cam, J_ground, ok
