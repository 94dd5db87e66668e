"""A small synthetic world for backend tests: exact or noisy measurements with known truth."""

from __future__ import annotations

import math

import numpy as np

from eyesky.frames import world_R_cam
from eyesky.records import Camera, FrameMeasurements, GroundObservation, TrackObservation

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
):
    """Returns (measurements, truth) where truth[frame] = (world_T_cam, {id: world_p})."""
    meas, truth = [], {}
    starts = rng.uniform([-12, 25], [12, 40], (objects, 2))
    vels = rng.normal(0, 1.0, (objects, 2))
    s = math.tan(math.radians(slope_deg))
    # GPS error as receivers have it: slowly varying (Gauss-Markov, tau = 20 s), not white.
    gps_err = np.zeros(3)
    a = math.exp(-1.0 / (fps * 20.0))
    for k in range(1, frames + 1):
        t = (k - 1) / fps
        yaw = 0.1 * t
        c = np.array([3.0 * t, 1.0 * t, 20.0])
        R = world_R_cam(0, 0, yaw, 0, math.radians(-45), 0)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, c
        pts = {}
        tracks = []
        for j in range(objects):
            xy = starts[j] + vels[j] * t
            p = np.array([xy[0], xy[1], s * xy[1]])  # a slope rising to the north
            cam_p = R.T @ (p - c)
            uv = CAMERA.project(cam_p[None])[0]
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
        if tilt_noise_deg:
            from scipy.spatial.transform import Rotation

            Rm = (
                Rotation.from_rotvec(rng.normal(0, math.radians(tilt_noise_deg), 3)).as_matrix() @ R
            )
        n_w = np.array([0.0, -s, 1.0]) / math.hypot(1.0, s)
        ground = ()
        if slope_deg:
            cam_n = R.T @ n_w
            height = float(n_w @ c)  # plane through the origin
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
            )
        )
    return meas, truth
