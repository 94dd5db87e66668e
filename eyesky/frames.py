"""Frame conventions, fixed once for the whole package (FORMATS.md "Conventions").

- world: ENU metres (x east, y north, z up), origin at home, z = 0 at the barometer's zero.
- body: FRD (x forward, y right, z down); MAVLink ``ATTITUDE`` is body w.r.t. NED, Z-Y-X Euler.
- camera: OpenCV optical (x right, y down, z forward).

Names carry their frames: ``a_R_b`` rotates vectors from frame b to frame a, ``a_p_b`` is the
position of b in a, ``a_T_b`` is the 4×4 pose.  Angles are radians unless the name says deg.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# ENU <-> NED is a fixed axis permutation (x<->y, z flipped); it is its own inverse.
ENU_R_NED: Array = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_R_ENU: Array = ENU_R_NED.T.copy()

# Optical z -> body x (forward), optical x -> body y (right), optical y -> body z (down).
BODY_R_OPT: Array = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def rot_x(a: float) -> Array:
    """Rotation about x by ``a`` [rad]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> Array:
    """Rotation about y by ``a`` [rad]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> Array:
    """Rotation about z by ``a`` [rad]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_zyx(roll: float, pitch: float, yaw: float) -> Array:
    """``Rz(yaw) · Ry(pitch) · Rx(roll)``: MAVLink/aerospace Z-Y-X Euler angles [rad]."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def euler_from_matrix(R: ArrayLike) -> tuple[float, float, float]:
    """Inverse of :func:`euler_zyx`: (roll, pitch, yaw) [rad], pitch in [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=float)
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def ned_R_cam(
    roll: float,
    pitch: float,
    yaw: float,
    mount_roll: float,
    mount_pitch: float,
    mount_yaw: float,
    mode: str = "gimbal",
) -> Array:
    """Camera orientation in NED from vehicle attitude and mount angles [rad].

    ``gimbal``: earth-stabilised, ``Rz(yaw + mount_yaw) · Ry(mount_pitch) · Rx(mount_roll) ·
    body_R_opt`` (vehicle roll and pitch do not reach the camera).
    ``fixed``: ``ned_R_body(roll, pitch, yaw) · Rz(mount_yaw) · Ry(mount_pitch) ·
    Rx(mount_roll) · body_R_opt``.
    """
    if mode == "gimbal":
        return euler_zyx(mount_roll, mount_pitch, yaw + mount_yaw) @ BODY_R_OPT
    if mode == "fixed":
        return (
            euler_zyx(roll, pitch, yaw) @ euler_zyx(mount_roll, mount_pitch, mount_yaw) @ BODY_R_OPT
        )
    raise ValueError(f"mount mode must be 'gimbal' or 'fixed', not {mode!r}")


def world_R_cam(
    roll: float,
    pitch: float,
    yaw: float,
    mount_roll: float,
    mount_pitch: float,
    mount_yaw: float,
    mode: str = "gimbal",
) -> Array:
    """Camera orientation in the ENU world; see :func:`ned_R_cam`."""
    return ENU_R_NED @ ned_R_cam(roll, pitch, yaw, mount_roll, mount_pitch, mount_yaw, mode)


def make_T(R: ArrayLike, t: ArrayLike) -> Array:
    """4×4 pose ``a_T_b`` from ``a_R_b`` (3, 3) and ``a_p_b`` (3,) [m] (or (3, 1))."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def geodetic_to_enu(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, home: tuple[float, float, float]
) -> Array:
    """Lat/lon [deg], altitude [m] -> ENU metres about ``home = (lat, lon, alt)``; (N, 3)."""
    import pymap3d

    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, float), np.asarray(lon_deg, float), np.asarray(alt_m, float), *home
    )
    return np.stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)], axis=-1)


def enu_to_geodetic(enu: ArrayLike, home: tuple[float, float, float]) -> Array:
    """ENU metres (N, 3) about ``home`` -> (N, 3) lat [deg], lon [deg], alt [m]."""
    import pymap3d

    enu = np.atleast_2d(np.asarray(enu, dtype=float))
    lat, lon, alt = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], *home)
    return np.stack([np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt)], axis=-1)
