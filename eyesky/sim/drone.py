"""The simulated drone's true motion and its gimbal-stabilised camera.

Timeline (seconds from the log's start): idle on the ground at home, a smooth vertical climb
to the scene's altitude, a short hover, acceleration to cruise speed along the initial
heading, then the video: slow forward flight with a gentle turn (a test bed with yaw swings,
:class:`eyesky.sim.scenes.BedLayout`, also turns its yaw away from the course and back at up to
200°/s while the course keeps its gentle turn).  The vehicle's roll and
pitch follow its horizontal acceleration (a multicopter tilts to accelerate); the gimbal
(FORMATS mount mode ``gimbal``) removes them, so the camera's orientation is
``world_R_cam(roll, pitch, yaw, mount_roll + j_r, mount_pitch + j_p, mount_yaw + j_y)`` where
``j`` is a small smooth gimbal jitter that is *not* in the log.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from eyesky.frames import world_R_cam
from eyesky.sim.scenes import BedLayout, SceneParams

Array = NDArray[np.float64]

GRAVITY = 9.80665
_DT = 0.01  # [s] the integration grid


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _smooth_noise(
    rng: np.random.Generator, t: Array, rms: float, f_lo: float, f_hi: float
) -> Array:
    """A sum of four sinusoids with random frequencies [Hz] and phases, RMS ``rms``."""
    f = rng.uniform(f_lo, f_hi, 4)
    ph = rng.uniform(0, 2 * np.pi, 4)
    a = rng.uniform(0.5, 1.0, 4)
    a *= rms * np.sqrt(2.0) / np.sqrt(np.sum(a**2))
    return np.sum(a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None]), axis=0)


@dataclass(frozen=True)
class DronePath:
    """True vehicle state on a 100 Hz grid.

    ``t``: (M,) [s] from the log's start.  ``world_p``: (M, 3) ENU [m] (camera centre; the
    lever arm is neglected).  ``world_v``: (M, 3) ENU [m/s].  ``rpy``: (M, 3) vehicle roll,
    pitch, yaw [rad], body FRD w.r.t. NED (yaw unwrapped).  ``jitter``: (M, 3) gimbal
    jitter roll, pitch, yaw [rad].  ``mount``: mount roll, pitch, yaw [rad].
    ``t_video``: time of frame 1 [s]; ``t_takeoff``: when the climb starts [s].
    """

    t: Array
    world_p: Array
    world_v: Array
    rpy: Array
    jitter: Array
    mount: tuple[float, float, float]
    t_video: float
    t_takeoff: float

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def _interp(self, a: Array, times: ArrayLike) -> Array:
        times = np.atleast_1d(np.asarray(times, dtype=float))
        return np.stack([np.interp(times, self.t, a[:, j]) for j in range(a.shape[1])], axis=1)

    def position(self, times: ArrayLike) -> Array:
        """(N, 3) ENU camera centre [m] at ``times`` [s from the log start]."""
        return self._interp(self.world_p, times)

    def velocity(self, times: ArrayLike) -> Array:
        return self._interp(self.world_v, times)

    def attitude(self, times: ArrayLike) -> Array:
        """(N, 3) true vehicle roll, pitch, yaw [rad] (yaw unwrapped)."""
        return self._interp(self.rpy, times)

    def world_R_cam(self, times: ArrayLike) -> Array:
        """(N, 3, 3) TRUE camera orientation (gimbal mode, with jitter) in ENU."""
        rpy = self.attitude(times)
        jit = self._interp(self.jitter, times)
        mr, mp, my = self.mount
        return np.stack(
            [
                world_R_cam(r, p, y, mr + jr, mp + jp, my + jy, "gimbal")
                for (r, p, y), (jr, jp, jy) in zip(rpy, jit, strict=True)
            ]
        )


def make_drone_path(
    scene: SceneParams, frames: int, fps: float, rng: np.random.Generator
) -> DronePath:
    """Draw the drone's flight for ``frames`` video frames at ``fps`` (see module doc)."""
    A = scene.altitude_m
    t_idle = float(rng.uniform(3.0, 5.0))
    T_climb = 1.5 * A / scene.climb_rate_mps  # smoothstep's peak rate is 1.5 A / T
    t_acc = t_idle + T_climb + 1.0
    T_acc = 3.0
    t_video = t_acc + T_acc
    D = (frames - 1) / fps
    t_end = t_video + D + 1.5
    t = np.arange(0.0, t_end + _DT / 2, _DT)

    yaw0 = float(rng.uniform(-np.pi, np.pi))
    turn_sign = float(rng.choice([-1.0, 1.0]))
    omega = (
        np.radians(scene.turn_rate_deg_s) * turn_sign * _smoothstep((t - t_video - 0.25 * D) / 2.0)
    )
    yaw = yaw0 + np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * _DT)])
    speed = scene.speed_mps * _smoothstep((t - t_acc) / T_acc)
    fwd = np.stack([np.sin(yaw), np.cos(yaw)], axis=1)  # NED yaw -> ENU (east, north)
    right = np.stack([np.cos(yaw), -np.sin(yaw)], axis=1)

    z = A * _smoothstep((t - t_idle) / T_climb)
    z = z + 0.4 * _smoothstep((t - t_acc) / T_acc) * np.sin(2 * np.pi * (t - t_acc) / 17.0)
    vxy = speed[:, None] * fwd
    vz = np.gradient(z, _DT)
    xy = np.concatenate(
        [np.zeros((1, 2)), np.cumsum(0.5 * (vxy[1:] + vxy[:-1]) * _DT, axis=0)], axis=0
    )
    world_p = np.column_stack([xy, z])
    world_v = np.column_stack([vxy, vz])

    acc = np.gradient(world_v, _DT, axis=0)
    a_fwd = np.sum(acc[:, :2] * fwd, axis=1)
    a_right = np.sum(acc[:, :2] * right, axis=1)
    airborne = _smoothstep((t - t_idle) / 1.0)
    wind_r = _smooth_noise(rng, t, np.radians(0.6), 0.1, 0.6) * airborne
    wind_p = _smooth_noise(rng, t, np.radians(0.6), 0.1, 0.6) * airborne
    pitch = -np.arctan2(a_fwd, GRAVITY) + wind_p
    roll = np.arctan2(a_right, GRAVITY) + wind_r
    rpy = np.column_stack([roll, pitch, yaw])

    jitter = np.column_stack(
        [_smooth_noise(rng, t, np.radians(0.3), 0.3, 2.5) * airborne for _ in range(3)]
    )
    bed = scene.testbed
    if bed is not None and bed.yaw_swings:
        # drawn after everything else, so the paths without swings keep their draws; the
        # course stays, only the body (and the gimbal's yaw with it) swings
        yaw = yaw + yaw_swings(bed, t, t_video, t_end, rng)
        fwd = np.stack([np.sin(yaw), np.cos(yaw)], axis=1)
        right = np.stack([np.cos(yaw), -np.sin(yaw)], axis=1)
        a_fwd = np.sum(acc[:, :2] * fwd, axis=1)
        a_right = np.sum(acc[:, :2] * right, axis=1)
        pitch = -np.arctan2(a_fwd, GRAVITY) + wind_p
        roll = np.arctan2(a_right, GRAVITY) + wind_r
        rpy = np.column_stack([roll, pitch, yaw])
    mount = (0.0, np.radians(scene.mount_pitch_deg), np.radians(scene.mount_yaw_deg))
    return DronePath(t, world_p, world_v, rpy, jitter, mount, float(t_video), t_idle)


def yaw_swings(
    bed: BedLayout, t: Array, t_video: float, t_end: float, rng: np.random.Generator
) -> Array:
    """Yaw offset [rad] (M,) on the grid ``t`` [s]: swings of a raised-cosine yaw rate.

    A swing of peak rate ``W`` [rad/s] turning ``A`` [rad] lasts ``T = 2A/W`` and has rate
    ``W (1 - cos(2π (t - t_s) / T)) / 2`` on ``[t_s, t_s + T]``; signs alternate.  Swings
    start from ``t_video + first`` until ``t_end``.
    """
    rate = np.zeros_like(t)
    ts = t_video + float(rng.uniform(*bed.yaw_swing_first_s))
    sign = float(rng.choice([-1.0, 1.0]))
    while ts < t_end:
        W = np.radians(float(rng.uniform(*bed.yaw_swing_peak_deg_s)))
        A = np.radians(float(rng.uniform(*bed.yaw_swing_deg)))
        T = 2.0 * A / W
        u = (t - ts) / T
        inside = (u >= 0.0) & (u <= 1.0)
        rate = rate + np.where(inside, sign * W * 0.5 * (1.0 - np.cos(2.0 * np.pi * u)), 0.0)
        sign = -sign
        ts = ts + T + float(rng.uniform(*bed.yaw_swing_gap_s))
    return np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * _DT)])
