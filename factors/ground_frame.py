"""The ground as a frame: plane observations from a camera, and objects standing on it.

Variable ``world_T_ground`` (``gtsam.Pose3``): a frame whose x-y plane is a local piece of the
ground and whose z axis is its up-normal.  Its in-plane position and heading are a gauge (no
measurement sees them), fixed by :func:`make_gauge_prior`.

Why a frame and not an ``OrientedPlane3``: objects must lie on the ground, and the point-on-plane
residual ``n·p + d`` has no gtsam built-in (a Python ``CustomFactor`` per object state costs
~18× a built-in and, inside gtsam's optimisers, grows with the graph).  With a frame, every
factor here is a C++ built-in:

- **Object on the ground** (:func:`make_on_ground_factors`), two per object state:
  ``ReferenceFrameFactorPoint3Pose3(ground_p_obj, world_T_ground, world_p_obj)`` —
  ``world_p_obj = world_T_ground · ground_p_obj``, a change of variables — and a rank-1
  ``PriorFactorPoint3`` holding ``ground_p_obj.z`` (height above the plane) at 0 ± σ.
- **Plane observation** (:func:`make_ground_observation_factor`): the depth frontend measures,
  in the camera frame, the ground's up-normal ``cam_n`` and the camera's height above the
  plane ``h``.  That fixes three of the six numbers of ``cam_T_ground`` (tilt and height); the
  other three (heading, position along the plane) are the gauge.  The measurement becomes a
  full pose ``Z`` whose three unmeasured numbers are taken from the current estimate
  (:func:`plane_measurement`), and the factor is a ``BetweenFactorPose3(world_T_cam,
  world_T_ground, Z)`` with a rank-3 noise model that weighs only the measured three::

      e = Log(Z⁻¹ · world_T_cam⁻¹ · world_T_ground)        (6,) in the ground frame, [ω; ν]
      W = diag(1/σ_n, 1/σ_n, 0, 0, 0, 1/σ_h)                  tilt about ground x, y; height

  ``e`` is zero at the truth for any values of the unmeasured three, and to first order the
  weighted rows are the normal's tangent error [rad] and the height error [m].
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from ._geometry import Array

__all__ = [
    "make_gauge_prior",
    "make_ground_observation_factor",
    "make_plane_seen_factor",
    "make_on_ground_factors",
    "make_terrain_continuity",
    "make_terrain_prior",
    "plane_measurement",
    "residual",
    "seen_residual",
]


def _rotation_between(a: Array, b: Array) -> Array:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b`` (3, 3)."""
    v = np.cross(a, b)
    s, c = float(np.linalg.norm(v)), float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return np.asarray(gtsam.Rot3.AxisAngle(axis / np.linalg.norm(axis), np.pi).matrix())
    return np.asarray(gtsam.Rot3.AxisAngle(v / s, float(np.arctan2(s, c))).matrix())


def plane_measurement(
    cam_n: ArrayLike, height: float, cam_T_ground_guess: gtsam.Pose3
) -> gtsam.Pose3:
    """``cam_T_ground`` with up-normal ``cam_n`` (optical frame) and camera height ``height``
    [m], and heading / in-plane position as close as possible to ``cam_T_ground_guess``."""
    n = np.asarray(cam_n, dtype=float)
    n = n / np.linalg.norm(n)
    R0 = cam_T_ground_guess.rotation().matrix()
    R = _rotation_between(R0[:, 2], n) @ R0
    o = np.asarray(cam_T_ground_guess.translation(), dtype=float)
    o = o + (-height - n @ o) * n  # the camera (origin) is `height` above the plane: n·o = −h
    return gtsam.Pose3(gtsam.Rot3(R), o)


def residual(
    world_T_cam: gtsam.Pose3,
    world_T_ground: gtsam.Pose3,
    cam_T_ground_meas: gtsam.Pose3,
    compute_jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array] | None]:
    """``e = Log(Z⁻¹ · X⁻¹ · W)`` (6,) and ``(res_D_world_T_cam, res_D_world_T_ground)`` (6, 6).

    With ``B = X⁻¹W``: ``∂B/∂X = −Ad(B⁻¹)``, ``∂B/∂W = I``, and ``∂e/∂B = J_r⁻¹(e)``.
    """
    B = world_T_cam.between(world_T_ground)
    e = np.asarray(gtsam.Pose3.Logmap(cam_T_ground_meas.between(B)), dtype=float)
    if not compute_jacobians:
        return e, None
    Jinv = np.asarray(gtsam.Pose3.LogmapDerivative(e), dtype=float)
    res_D_W = Jinv
    res_D_X = -Jinv @ B.inverse().AdjointMap()
    return e, (res_D_X, res_D_W)


def make_ground_observation_factor(
    pose_key: int,
    ground_key: int,
    cam_n: ArrayLike,
    height: float,
    cam_T_ground_guess: gtsam.Pose3,
    sigma_normal: float = 0.02,
    sigma_height: float = 0.1,
    robust_k: float | None = None,
) -> gtsam.BetweenFactorPose3:
    """Built-in ``BetweenFactorPose3``: camera ``pose_key`` sees ground ``ground_key`` as
    (``cam_n``, ``height``) ± (``sigma_normal`` [rad], ``sigma_height`` [m]); with
    ``robust_k``, a Huber kernel at that many (whitened) sigmas.

    ``cam_T_ground_guess``: the current estimate of ``world_T_cam⁻¹ · world_T_ground`` (it
    supplies the three unmeasured numbers; their residual carries no weight).
    """
    n = np.asarray(cam_n, dtype=float)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
        raise ValueError(f"cam_n must be a finite non-zero 3-vector, got {cam_n!r}")
    if not (sigma_normal > 0 and sigma_height > 0 and np.isfinite(height)):
        raise ValueError("ground observation sigmas must be > 0 and the height finite")
    Z = plane_measurement(n, float(height), cam_T_ground_guess)
    W = np.diag([1.0 / sigma_normal, 1.0 / sigma_normal, 0.0, 0.0, 0.0, 1.0 / sigma_height])
    noise = gtsam.noiseModel.Gaussian.SqrtInformation(W)
    if robust_k is not None:
        if not robust_k > 0:
            raise ValueError(f"robust_k must be > 0, got {robust_k}")
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(robust_k), noise
        )
    return gtsam.BetweenFactorPose3(pose_key, ground_key, Z, noise)


def make_on_ground_factors(
    world_point_key: int, ground_key: int, ground_point_key: int, sigma_height: float = 0.05
) -> tuple[gtsam.ReferenceFrameFactorPoint3Pose3, gtsam.PriorFactorPoint3]:
    """Two built-ins putting ``world_p_obj`` on the ground frame's x-y plane (± sigma_height [m]).

    ``ground_point_key`` is an extra Point3 variable, the object in the ground frame;
    initialise it as ``world_T_ground.transformTo(world_p_obj)``.
    """
    if not sigma_height > 0:
        raise ValueError(f"sigma_height must be > 0, got {sigma_height}")
    link = gtsam.ReferenceFrameFactorPoint3Pose3(
        ground_point_key, ground_key, world_point_key, gtsam.noiseModel.Isotropic.Sigma(3, 1e-2)
    )
    R = np.zeros((3, 3))
    R[2, 2] = 1.0 / sigma_height
    on_plane = gtsam.PriorFactorPoint3(
        ground_point_key, np.zeros(3), gtsam.noiseModel.Gaussian.SqrtInformation(R)
    )
    return link, on_plane


def _rank3(sigma_tilt: float, sigma_height: float) -> gtsam.noiseModel.Base:
    """Tilt about the frame's x, y and height along its z weighed; the gauge three not."""
    if not (sigma_tilt > 0 and sigma_height > 0):
        raise ValueError(f"sigmas must be > 0, got {sigma_tilt} rad, {sigma_height} m")
    return gtsam.noiseModel.Gaussian.SqrtInformation(
        np.diag([1 / sigma_tilt, 1 / sigma_tilt, 0.0, 0.0, 0.0, 1 / sigma_height])
    )


def make_terrain_prior(
    ground_key: int, world_p: ArrayLike, sigma_tilt: float, sigma_height: float
) -> gtsam.PriorFactorPose3:
    """The prior of a ground cell before anything measures it: level, through ``world_p`` (3,)
    (the take-off datum under the cell), within ``sigma_tilt`` [rad] and ``sigma_height`` [m].

    Rank 3, like a plane observation: ``e = Log(L⁻¹ · world_T_ground)`` with ``L`` the level
    frame at ``world_p``, weighing tilt and height; the frame's heading and in-plane position
    are the gauge's.  Without it an unobserved cell's plane is whatever the objects make it.
    """
    L = gtsam.Pose3(gtsam.Rot3(), np.asarray(world_p, dtype=float))
    return gtsam.PriorFactorPose3(ground_key, L, _rank3(sigma_tilt, sigma_height))


def make_terrain_continuity(
    ground_key_a: int,
    ground_key_b: int,
    a_p_b: ArrayLike,
    sigma_tilt: float,
    sigma_height: float,
    robust_k: float | None = None,
) -> gtsam.BetweenFactorPose3:
    """Neighbouring ground cells continue each other: cell b's frame lies on cell a's plane,
    at ``a_p_b`` (3,) (b's origin in a's frame when they are coplanar; its z is 0), with
    the same normal, within ``sigma_tilt`` [rad] and ``sigma_height`` [m].

    ``e = Log(Z⁻¹ · world_T_a⁻¹ · world_T_b)``, ``Z = (I, a_p_b)``: to first order its tilt
    rows are the normals' difference and its height row is b's origin above a's plane
    extrapolated (a ramp that goes on across the boundary costs nothing; a terrace step
    does, hence ``robust_k``, a Cauchy threshold [whitened σ]).
    """
    noise = _rank3(sigma_tilt, sigma_height)
    if robust_k is not None:
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Cauchy.Create(robust_k), noise
        )
    Z = gtsam.Pose3(gtsam.Rot3(), np.asarray(a_p_b, dtype=float))
    return gtsam.BetweenFactorPose3(ground_key_a, ground_key_b, Z, noise)


def _basis(n: Array) -> Array:
    """An orthonormal (3, 2) basis of the plane perpendicular to unit ``n``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(n, b1)], axis=1)


def _hat(w: Array) -> Array:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def seen_residual(
    world_T_cam: gtsam.Pose3,
    world_T_ground: gtsam.Pose3,
    cam_n: ArrayLike,
    height: float,
    compute_jacobians: bool = True,
    blind_horizontal: bool = False,
    basis: Array | None = None,
) -> tuple[Array, tuple[Array, Array] | None]:
    """The plane as the camera sees it against the measured ``cam_n`` (unit, optical frame)
    and ``height`` [m]: ``r = [Bᵀ Rᵀ n ;  n · (c − o) − h]`` (3,) [rad, rad, m], ``B`` a fixed
    basis about the measured normal, ``n``/``o`` the ground frame's up-axis and origin.

    Exactly blind to the frame's heading and in-plane origin (the gauge), unlike the
    ``BetweenFactorPose3`` form below, whose rank-3 weighting is blind to them only to first
    order: its height row picks up half the tilt error times the in-plane distance from the
    guess it froze, and over a flight those pulls dragged a camera whose GPS offset was a free
    state 4-5 m off (oracle basketball flight).  Jacobians (right perturbations)::

        ∂r/∂(ω, v)_cam    = [[Bᵀ [n_c]×, 0], [0, nᵀ R]]
        ∂r/∂(φ, u)_ground = [[−Bᵀ Rᵀ R_g [e_z]×, 0], [−(c − o)ᵀ R_g [e_z]×, −e_zᵀ]]

    ``blind_horizontal``: the height row's camera Jacobian keeps only the camera's *world
    height* (``nᵀ R → n_z e_zᵀ R``): the observation then uses the camera's horizontal
    position without informing it.  On a plane tilted by θ, a height error δh reads as
    δh / θ of horizontal shift (0.05 m on 1° is 3 m), and with the GPS offset a free state the
    noisy tilts and the terrain's continuity dragged the camera 2-4 m (oracle basketball).

    ``basis``: ``B`` (3, 2) for this ``cam_n`` if already known (a factor computes it once).
    """
    if basis is None:
        m = np.asarray(cam_n, dtype=float)
        basis = _basis(m / np.linalg.norm(m))
    B = basis
    R = np.asarray(world_T_cam.rotation().matrix(), dtype=float)
    c = np.asarray(world_T_cam.translation(), dtype=float)
    Rg = np.asarray(world_T_ground.rotation().matrix(), dtype=float)
    o = np.asarray(world_T_ground.translation(), dtype=float)
    n = Rg[:, 2]
    n_c = R.T @ n
    r = np.r_[B.T @ n_c, float(n @ (c - o)) - float(height)]
    if not compute_jacobians:
        return r, None
    ez = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # [e_z]×
    J_cam = np.zeros((3, 6))
    J_cam[:2, :3] = B.T @ _hat(n_c)
    J_cam[2, 3:] = (np.array([0.0, 0.0, n[2]]) if blind_horizontal else n) @ R
    J_g = np.zeros((3, 6))
    J_g[:2, :3] = -B.T @ R.T @ Rg @ ez
    J_g[2, :3] = -(c - o) @ Rg @ ez
    J_g[2, 3:] = [0.0, 0.0, -1.0]
    return r, (J_cam, J_g)


def _seen_error(
    cam_n: Array,
    height: float,
    blind_horizontal: bool,
    basis: Array,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H,
) -> Array:
    kx, kg = this.keys()
    r, J = seen_residual(
        values.atPose3(kx),
        values.atPose3(kg),
        cam_n,
        height,
        H is not None,
        blind_horizontal,
        basis,
    )
    if H is not None and J is not None:
        H[0], H[1] = J
    return r


def make_plane_seen_factor(
    pose_key: int,
    ground_key: int,
    cam_n: ArrayLike,
    height: float,
    sigma_normal: float = 0.02,
    sigma_height: float = 0.1,
    robust_k: float | None = None,
    blind_horizontal: bool = True,
) -> gtsam.CustomFactor:
    """Camera ``pose_key`` sees ground ``ground_key`` as (``cam_n``, ``height``) ± (σ [rad],
    σ [m]) (:func:`seen_residual`, by default blind to the camera's horizontal position);
    with ``robust_k``, a Huber kernel at that many σ."""
    n = np.asarray(cam_n, dtype=float)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
        raise ValueError(f"cam_n must be a finite non-zero 3-vector, got {cam_n!r}")
    if not (sigma_normal > 0 and sigma_height > 0 and np.isfinite(height)):
        raise ValueError("ground observation sigmas must be > 0 and the height finite")
    noise: gtsam.noiseModel.Base = gtsam.noiseModel.Diagonal.Sigmas(
        np.array([sigma_normal, sigma_normal, sigma_height])
    )
    if robust_k is not None:
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(robust_k), noise
        )
    return gtsam.CustomFactor(
        noise,
        gtsam.KeyVector([pose_key, ground_key]),
        partial(
            _seen_error,
            n / np.linalg.norm(n),
            float(height),
            bool(blind_horizontal),
            _basis(n / np.linalg.norm(n)),  # fixed by the measurement: once, not per call
        ),
    )


def make_gauge_prior(
    ground_key: int,
    world_T_ground: gtsam.Pose3,
    sigma_heading: float = 1.0,
    sigma_along: float = 10.0,
    sigma_tilt: float | None = None,
    sigma_height: float | None = None,
) -> gtsam.PriorFactorPose3:
    """Prior on a ground frame's unobservable in-plane numbers — heading about its normal
    [rad] and position along the plane [m] — and optionally on its tilt [rad] and height [m]
    (the take-off ground: level, at the barometer's zero).  All in the ground frame's own
    tangent (gtsam's right perturbation, [ω; ν])."""
    d = np.zeros(6)
    d[2] = 1.0 / sigma_heading
    d[3] = d[4] = 1.0 / sigma_along
    if sigma_tilt is not None:
        d[0] = d[1] = 1.0 / sigma_tilt
    if sigma_height is not None:
        d[5] = 1.0 / sigma_height
    return gtsam.PriorFactorPose3(
        ground_key, world_T_ground, gtsam.noiseModel.Gaussian.SqrtInformation(np.diag(d))
    )
