"""Footpoint of an object with extent: a box's bottom edge images the object's *near* edge.

The paper's footpoint (:mod:`.footpoint`) takes the bottom-centre pixel of a box for the image
of the ground point under the object's centre.  For an object with a footprint it is not: the
lowest image point of the object is the footprint's edge nearest the camera.  Measured with
the true camera and ground on the simulator, the bottom edge sits 0.07-0.13 box heights below
the centre's projection for pedestrians and 0.3 for cars (over a metre along the ray for a
car); that error is constant per object and view, so no motion model averages it out.

Model: the footprint is a disc of radius ``r`` [m] about the centre ground point (a class's
heading-averaged half-extent, see ``eyesky.backend.config.FootprintConfig``); its near edge
seen from the camera is

    h = S (world_p_obj − t),  S = diag(1, 1, 0),   û = h / |h|,   q = world_p_obj − r û

and the residual is the pinhole projection of ``q`` against the pixel (:mod:`.footpoint`'s):

    r(T, p) = π(K, Tᵀ q) − uv                                           (2,) [px]

Jacobians by the chain rule, with ``J_û = (I − û ûᵀ) S / |h|``:

    ∂q/∂p = I − r J_û,    ∂q/∂t = r J_û,    ∂t/∂ξ = [0 | R]   (right perturbation [ω; v])
    res_D_world_T_cam = footpoint.res_D_pose(T, q) + footpoint.res_D_point(T, q) · r J_û [0 | R]
    res_D_world_p_obj = footpoint.res_D_point(T, q) · (I − r J_û)

With ``r = 0`` it is exactly :mod:`.footpoint`'s residual.  Directly beneath the camera
(|h| → 0) the near edge has no direction; below 1 cm the offset is dropped (q = p), which
changes the residual by less than the footprint itself at that geometry.

gtsam has no such factor, so it is a ``CustomFactor`` (a Python callback): where ``r = 0`` the
estimator uses the built-in :func:`.footpoint.make_footpoint_factor` instead.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from . import footpoint
from ._geometry import Array

__all__ = ["beyond_near_edge", "make_extent_footpoint_factor", "near_edge", "residual"]

_MIN_H = 0.01  # [m] horizontal camera-object distance below which û is undefined


def near_edge(world_p_obj: ArrayLike, world_p_cam: ArrayLike, radius: float) -> Array:
    """The footprint's near edge ``q`` (3,) [m] seen from ``world_p_cam``."""
    p = np.asarray(world_p_obj, dtype=float)
    h = (p - np.asarray(world_p_cam, dtype=float)) * np.array([1.0, 1.0, 0.0])
    n = float(np.linalg.norm(h))
    return p if n < _MIN_H or radius == 0.0 else p - radius * h / n


def beyond_near_edge(world_p_edge: ArrayLike, world_p_cam: ArrayLike, radius: float) -> Array:
    """The centre ground point ``radius`` [m] beyond a near edge (:func:`near_edge`'s inverse)."""
    q = np.asarray(world_p_edge, dtype=float)
    h = (q - np.asarray(world_p_cam, dtype=float)) * np.array([1.0, 1.0, 0.0])
    n = float(np.linalg.norm(h))
    return q if n < _MIN_H or radius == 0.0 else q + radius * h / n


def residual(
    world_T_cam: gtsam.Pose3,
    world_p_obj: ArrayLike,
    uv: ArrayLike,
    K: gtsam.Cal3_S2,
    radius: float,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array] | None]:
    """``π(K, world_T_cam⁻¹ · q) − uv`` (2,) [px], ``q`` the near edge; Jacobians (2, 6), (2, 3)."""
    p = np.asarray(world_p_obj, dtype=float)
    t = np.asarray(world_T_cam.translation(), dtype=float)
    q = near_edge(p, t, radius)
    r, J = footpoint.residual(world_T_cam, q, uv, K, compute_jacobians)
    if J is None:
        return r, None
    res_D_pose, res_D_q = J
    h = (p - t) * np.array([1.0, 1.0, 0.0])
    n = float(np.linalg.norm(h))
    if n < _MIN_H or radius == 0.0:
        return r, (res_D_pose, res_D_q)
    u = h / n
    J_u = (np.eye(3) - np.outer(u, u)) @ np.diag([1.0, 1.0, 0.0]) / n
    t_D_pose = np.hstack([np.zeros((3, 3)), world_T_cam.rotation().matrix()])
    res_D_pose = res_D_pose + res_D_q @ (radius * J_u) @ t_D_pose
    res_D_point = res_D_q @ (np.eye(3) - radius * J_u)
    return r, (res_D_pose, res_D_point)


def _error(
    uv: Array, K: gtsam.Cal3_S2, radius: float, this: gtsam.CustomFactor, values: gtsam.Values, H
) -> Array:
    keys = this.keys()
    r, J = residual(values.atPose3(keys[0]), values.atPoint3(keys[1]), uv, K, radius, H is not None)
    if H is not None and J is not None:
        H[0], H[1] = J
    return r


def make_extent_footpoint_factor(
    pose_key: int,
    point_key: int,
    uv: ArrayLike,
    K: gtsam.Cal3_S2,
    radius: float,
    sigma_px: float | tuple[float, float] = 2.0,
    robust_k: float | None = None,
) -> gtsam.NonlinearFactor:
    """The extent-aware footpoint on (``world_T_cam``, ``world_p_obj``); ``radius`` [m] the
    footprint's (0: the built-in point footpoint, :func:`.footpoint.make_footpoint_factor`)."""
    if not (np.isfinite(radius) and radius >= 0.0):
        raise ValueError(f"footprint radius must be >= 0 m, got {radius}")
    if radius == 0.0:
        return footpoint.make_footpoint_factor(pose_key, point_key, uv, K, sigma_px, robust_k)
    uv_arr, noise = footpoint.pixel_noise(uv, sigma_px, robust_k)
    return gtsam.CustomFactor(
        noise, gtsam.KeyVector([pose_key, point_key]), partial(_error, uv_arr, K, float(radius))
    )
