"""Frame-rate telemetry of a flight folder for the frontends' tests and benchmarks.

The pipeline samples telemetry itself; this is the same sampling (attitude and barometer
interpolated at each frame's log time, camera orientation from the mount) for code that runs a
frontend over a flight without the pipeline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eyesky.frontend.flatground import Mount, camera_state
from eyesky.io.flight import Flight, load_flight
from eyesky.io.outputs import read_tum
from eyesky.records import Array


@dataclass(frozen=True)
class FlightFrames:
    """``world_R_cam``: (N, 3, 3) from the logged attitude and the mount (NaN where missing);
    ``baro_alt``: (N,) [m]; ``times``: (N,) video times [s]; ``gt_world_T_cam``: (N, 4, 4)
    true camera poses where ``gt/camera.tum`` exists, else None."""

    flight: Flight
    world_R_cam: Array
    baro_alt: Array
    times: Array
    gt_world_T_cam: Array | None


def flight_frames(flight_dir: str | Path, n_frames: int | None = None) -> FlightFrames:
    """Telemetry at the first ``n_frames`` frames (all by default) of a flight folder."""
    from eyesky.io.video import open_frames

    fl = load_flight(flight_dir)
    m = fl.manifest
    frames = open_frames(fl.root / m.video, fps=m.fps)
    n = len(frames) if n_frames is None else min(n_frames, len(frames))
    times = np.arange(n) / frames.fps
    log_t = m.first_frame_time + times
    tel = fl.telemetry
    att = tel.attitude.at(log_t) if tel.attitude is not None else np.full((n, 3), np.nan)
    if tel.baro is not None:
        baro = tel.baro.at(log_t)[:, tel.baro.columns.index("alt")]
    else:
        baro = np.full(n, np.nan)
    mount = Mount(
        m.mount.mode,
        math.radians(m.mount.roll_deg),
        math.radians(m.mount.pitch_deg),
        math.radians(m.mount.yaw_deg),
    )
    R = np.full((n, 3, 3), np.nan)
    for k in range(n):
        if np.all(np.isfinite(att[k])):
            R[k] = camera_state(att[k], float(baro[k]), None, mount).world_R_cam
    gt = None
    tum = fl.root / "gt" / "camera.tum"
    if tum.is_file():
        traj = read_tum(tum)
        gt = np.tile(np.eye(4), (len(traj.t), 1, 1))
        gt[:, :3, :3] = traj.world_R_cam
        gt[:, :3, 3] = traj.world_p_cam
        gt = gt[:n]
    return FlightFrames(fl, R, baro, times, gt)
