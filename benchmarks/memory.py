"""The joint estimator over a long flight: memory against flight time, and speed at 30 objects.

    .venv/bin/python -m benchmarks.memory [--minutes 30] [--objects 30]

A synthetic flight generated on the fly (nothing is kept): the drone circles at 25 m with its
camera 60° down, always ``--objects`` pedestrians in view, each living 5–20 s and replaced by a
new one (new track id) when it dies or walks out of view — so tracks are born and leave all the
time, as in a real flight.  Measurements carry pixel, attitude, GPS and barometer noise.  The
online estimator (``keep_history=False``, as ``eyesky run`` uses it) eats it frame by frame.

Printed: the process's resident memory every simulated minute, its growth per minute after the
first window, the update time per frame (median / p99, all frames) and per keyframe update, with
the number of objects in view.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time
from collections.abc import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from eyesky.backend.estimator import Estimator
from eyesky.config import EstimatorConfig
from eyesky.frames import world_R_cam
from eyesky.records import Camera, FrameMeasurements, TrackObservation

CAMERA = Camera.from_hfov(960, 540, 75.0)


def rss_mb() -> float:
    """Resident set size of this process [MB] (Linux /proc)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def flight(
    rng: np.random.Generator, frames: int, objects: int, fps: float = 30.0
) -> Iterator[FrameMeasurements]:
    """The synthetic flight, one frame at a time."""
    radius, speed, alt, pitch = 200.0, 3.0, 25.0, math.radians(-60.0)
    pool: list[dict] = []
    next_id = 1
    for k in range(1, frames + 1):
        t = (k - 1) / fps
        a = speed * t / radius
        c = np.array([radius * math.cos(a), radius * math.sin(a), alt])
        heading = a + math.pi / 2  # along the circle
        yaw_enu = heading  # ENU yaw of the camera's forward direction
        R = world_R_cam(0.0, 0.0, math.pi / 2 - yaw_enu, 0.0, pitch, 0.0)
        fwd = np.array([math.cos(yaw_enu), math.sin(yaw_enu), 0.0])
        centre = c[:2] + fwd[:2] * (alt / math.tan(-pitch))
        tracks = []
        alive = []
        for o in pool:
            p = np.array([*(o["p0"] + o["v"] * (t - o["t0"])), 0.0])
            cam_p = R.T @ (p - c)
            uv = CAMERA.project(cam_p[None])[0] if cam_p[2] > 1.0 else np.array([-1.0, -1.0])
            inside = 0 <= uv[0] < CAMERA.width and 0 <= uv[1] < CAMERA.height
            if not inside or t > o["t1"]:
                continue
            alive.append(o)
            h = 600.0 / cam_p[2]
            uvn = uv + rng.normal(0.0, 1.0, 2)
            box = np.array([uvn[0] - h / 6, uvn[1] - h, h / 3, h])
            tracks.append(TrackObservation(o["id"], "pedestrian", uvn, box, 0.9, 0))
        pool = alive
        while len(pool) < objects:
            pool.append(
                {
                    "id": next_id,
                    "p0": centre + rng.uniform(-8.0, 8.0, 2),
                    "v": rng.normal(0.0, 1.0, 2),
                    "t0": t,
                    "t1": t + rng.uniform(5.0, 20.0),
                }
            )
            next_id += 1
        Rm = Rotation.from_rotvec(rng.normal(0.0, math.radians(0.2), 3)).as_matrix() @ R
        yield FrameMeasurements(
            frame=k,
            time=t,
            world_R_cam=Rm,
            baro_alt=float(c[2] + rng.normal(0.0, 0.1)),
            gps_enu=c + rng.normal(0.0, 0.3, 3),
            tracks=tuple(tracks),
        )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.memory")
    ap.add_argument("--minutes", type=float, default=30.0, help="flight length [min]")
    ap.add_argument("--objects", type=int, default=30, help="objects in view at any time")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-covariances", action="store_true", help="skip the marginal covariances")
    args = ap.parse_args(argv)
    fps = 30.0
    n = int(args.minutes * 60 * fps)
    cfg = dataclasses.replace(EstimatorConfig(), covariances=not args.no_covariances)
    est = Estimator(CAMERA, cfg, keep_history=False)
    rng = np.random.default_rng(args.seed)
    print(f"# estimator over a {args.minutes:g}-minute flight, {args.objects} objects in view\n")
    print("| flight time [min] | RSS [MB] | frames | objects in view | wall [s] |")
    print("|---|---|---|---|---|")
    tic = time.perf_counter()
    marks: list[tuple[float, float]] = []
    in_view: list[int] = []
    frame_s: list[float] = []
    for m in flight(rng, n, args.objects, fps):
        t0 = time.perf_counter()
        est.add_frame(m)
        frame_s.append(time.perf_counter() - t0)
        in_view.append(len(m.tracks))
        if m.frame % int(60 * fps) == 0:
            minute = m.frame / (60 * fps)
            marks.append((minute, rss_mb()))
            print(
                f"| {minute:.0f} | {marks[-1][1]:.0f} | {m.frame} | "
                f"{np.mean(in_view[-int(60 * fps) :]):.1f} | {time.perf_counter() - tic:.0f} |",
                flush=True,
            )
    est.finish()
    if len(marks) >= 2:
        (m0, r0), (m1, r1) = marks[0], marks[-1]
        print(
            f"\nRSS growth from minute {m0:.0f} to {m1:.0f}: {r1 - r0:+.1f} MB "
            f"({(r1 - r0) / max(m1 - m0, 1e-9):+.2f} MB per minute of flight)"
        )
    f = np.array(frame_s) * 1e3
    u = np.array(est.stats.update_s) * 1e3
    print(
        f"update per frame: median {np.median(f):.1f} ms, p99 {np.percentile(f, 99):.1f} ms, "
        f"mean {f.mean():.1f} ms (targets: median ≤ 10, p99 ≤ 50); per keyframe update: "
        f"median {np.median(u):.1f} ms, p99 {np.percentile(u, 99):.1f} ms; "
        f"{np.mean(in_view):.1f} objects in view; recoveries {est.stats.recoveries}"
    )


if __name__ == "__main__":
    main()
