"""A small synthetic world for backend tests: exact or noisy measurements with known truth.

Every noise is drawn from the ``rng`` passed in (seeded by the tests' fixture or by hand), so a
world is reproducible; zero noise (the default) gives exact measurements.
"""

from __future__ import annotations

import math

import numpy as np

from eyesky.factors.extent_footpoint import near_edge
from eyesky.frames import world_R_cam
from eyesky.records import (
    Camera,
    FrameMeasurements,
    GroundObservation,
    RelativePose,
    TrackObservation,
    VelocityFix,
)

CAMERA = Camera.from_hfov(960, 540, 75.0)


def world(
    rng: np.random.Generator,
    frames: int = 60,
    fps: float = 30.0,
    objects: int = 6,
    px_noise: float = 0.0,
    tilt_noise_deg: float = 0.0,
    gps_noise: float = 0.0,
    baro_noise: float = 0.0,
    slope_deg: float = 0.0,
    gps_tau_s: float = 20.0,
    plane_noise_deg: float = 0.0,
    plane_height_noise: float = 0.0,
    accel_psd: float = 0.0,
    yaw_bias_deg: float = 0.0,
    footprint_m: float = 0.25,
    yaw_noise_deg: float = 0.0,
    vo_noise: tuple[float, float] | None = None,
    gps_velocity_hz: float = 0.0,
    gps_velocity_noise: float = 0.1,
):
    """Returns (measurements, truth) where truth[frame] = (world_T_cam, {id: world_p}).

    Noise (1-σ, all drawn from ``rng``): ``px_noise`` [px] on each footpoint (the box moves
    with it); ``tilt_noise_deg`` [deg] on the attitude, a rotation vector about the world
    axes, white; ``gps_noise`` [m] per axis, Gauss-Markov with time constant ``gps_tau_s`` [s]
    (0: white); ``baro_noise`` [m], white; on sloped worlds, ``plane_noise_deg`` [deg] on each
    plane observation's normal (per tangent axis) and ``plane_height_noise`` [m] on its height.
    Objects move at constant velocity, or with ``accel_psd`` > 0 [m²/s³] under white
    acceleration of that power spectral density (east and north; the motion factor's model).

    ``yaw_bias_deg``: the logged yaw is the true yaw plus this (a compass's bias), and white
    ``yaw_noise_deg``.  ``vo_noise``: (rot [rad], trans [m]) per frame: VO from the true poses.
    ``gps_velocity_hz``: GPS velocity fixes at this rate (white ``gps_velocity_noise`` [m/s]),
    each in the first frame at or after it.  ``footprint_m``: the objects (pedestrians) have
    a footprint of this radius, and each box's bottom edge images its near edge.
    """
    meas, truth = [], {}
    starts = rng.uniform([-12, 25], [12, 40], (objects, 2))
    vels = rng.normal(0, 1.0, (objects, 2))
    xys = starts.copy()
    dt = 1.0 / fps
    # White acceleration over one frame: the exact discrete (position, velocity) covariance.
    q_step = accel_psd * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    s = math.tan(math.radians(slope_deg))
    # GPS error as receivers have it: slowly varying (Gauss-Markov, tau = 20 s), not white.
    gps_err = np.zeros(3)
    a = math.exp(-1.0 / (fps * gps_tau_s)) if gps_tau_s > 0 else 0.0
    prev_T = None
    fix_times = (
        np.arange(0.0, frames / fps, 1.0 / gps_velocity_hz) + 0.013 if gps_velocity_hz else []
    )
    fix_times = list(fix_times)
    for k in range(1, frames + 1):
        t = (k - 1) / fps
        yaw = 0.1 * t
        c = np.array([3.0 * t, 1.0 * t, 20.0])
        R = world_R_cam(0, 0, yaw, 0, math.radians(-45), 0)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, c
        pts = {}
        tracks = []
        if accel_psd and k > 1:
            w = rng.multivariate_normal(np.zeros(2), q_step, size=(objects, 2))  # (obj, axis, pv)
            xys = xys + vels * dt + w[:, :, 0]
            vels = vels + w[:, :, 1]
        for j in range(objects):
            xy = xys[j] if accel_psd else starts[j] + vels[j] * t
            p = np.array([xy[0], xy[1], s * xy[1]])  # a slope rising to the north
            cam_p = R.T @ (p - c)
            # The box's bottom edge images the footprint's near edge (a person's 0.25 m).
            uv = CAMERA.project((R.T @ (near_edge(p, c, footprint_m) - c))[None])[0]
            if not (0 <= uv[0] < CAMERA.width and 0 <= uv[1] < CAMERA.height):
                continue
            pts[j + 1] = p
            uvn = uv + rng.normal(0, px_noise, 2) if px_noise else uv
            h = 600.0 / cam_p[2]
            box = np.array([uvn[0] - h / 6, uvn[1] - h, h / 3, h])
            region = 1 if slope_deg else 0  # region 0 is the (level) take-off ground
            tracks.append(TrackObservation(j + 1, "pedestrian", uvn, box, 0.9, region))
        truth[k] = (T, pts)
        if gps_noise:
            if k == 1:
                gps_err = rng.normal(0, gps_noise, 3)
            gps_err = a * gps_err + rng.normal(0, gps_noise * math.sqrt(1 - a * a), 3)
        Rm = R
        if yaw_bias_deg or yaw_noise_deg:
            white = rng.normal(0, yaw_noise_deg) if yaw_noise_deg else 0.0
            noisy = yaw + math.radians(yaw_bias_deg + white)
            Rm = world_R_cam(0, 0, noisy, 0, math.radians(-45), 0)
        if tilt_noise_deg:
            from scipy.spatial.transform import Rotation

            Rm = (
                Rotation.from_rotvec(rng.normal(0, math.radians(tilt_noise_deg), 3)).as_matrix()
                @ Rm
            )
        n_w = np.array([0.0, -s, 1.0]) / math.hypot(1.0, s)
        ground = ()
        if slope_deg:
            cam_n = R.T @ n_w
            height = float(n_w @ c)  # plane through the origin
            if plane_noise_deg:
                t1 = np.cross(cam_n, [1.0, 0.0, 0.0])
                t1 /= np.linalg.norm(t1)
                t2 = np.cross(cam_n, t1)
                tilt = rng.normal(0, math.radians(plane_noise_deg), 2)
                cam_n = cam_n + tilt[0] * t1 + tilt[1] * t2
                cam_n /= np.linalg.norm(cam_n)
            if plane_height_noise:
                height += float(rng.normal(0, plane_height_noise))
            ground = (GroundObservation(1, cam_n, height),)
        meas.append(
            FrameMeasurements(
                frame=k,
                time=t,
                world_R_cam=Rm,
                baro_alt=float(c[2] + rng.normal(0, baro_noise)) if baro_noise else float(c[2]),
                gps_enu=c + gps_err,
                tracks=tuple(tracks),
                ground=ground,
                vo=_vo(prev_T, T, vo_noise, rng),
                gps_velocity=tuple(
                    VelocityFix(
                        fix_times.pop(0),
                        np.array([3.0, 1.0, 0.0]) + rng.normal(0, gps_velocity_noise, 3),
                    )
                    for _ in range(sum(f <= t + 1e-9 for f in fix_times))
                ),
            )
        )
        prev_T = T
    return meas, truth


def _vo(
    prev_T: np.ndarray | None,
    T: np.ndarray,
    noise: tuple[float, float] | None,
    rng: np.random.Generator,
) -> RelativePose | None:
    """The true relative pose from ``prev_T`` to ``T`` times Exp(ξ), ξ ~ N(0, diag(σ²))."""
    if noise is None or prev_T is None:
        return None
    import gtsam

    rel = gtsam.Pose3(prev_T).between(gtsam.Pose3(T))
    sig = np.r_[np.full(3, noise[0]), np.full(3, noise[1])]
    noisy = rel.compose(gtsam.Pose3.Expmap(rng.normal(0, sig)))
    return RelativePose(np.asarray(noisy.matrix(), float), np.diag(sig**2))
