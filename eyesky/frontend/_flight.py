"""Frame-rate telemetry of a flight folder for the frontends' tests and benchmarks.

The same sampling as the pipeline's (:func:`eyesky.io.flight.frame_telemetry`), with the camera
orientation per frame and the true poses, for code that runs a frontend over a flight without
the pipeline.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eyesky.io.flight import Flight, frame_telemetry, load_flight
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
    frames = open_frames(fl.root / fl.manifest.video, fps=fl.manifest.fps)
    n = len(frames) if n_frames is None else min(n_frames, len(frames))
    tel = frame_telemetry(fl, n, frames.fps)
    R = np.full((n, 3, 3), np.nan)
    for i in range(n):
        if np.all(np.isfinite(tel.attitude[i])):
            R[i] = tel.state(i).world_R_cam
    gt = None
    tum = fl.root / "gt" / "camera.tum"
    if tum.is_file():
        traj = read_tum(tum)
        gt = np.tile(np.eye(4), (len(traj.t), 1, 1))
        gt[:, :3, :3] = traj.world_R_cam
        gt[:, :3, 3] = traj.world_p_cam
        gt = gt[:n]
    return FlightFrames(fl, R, tel.baro_alt, tel.times, gt)
