"""The joint estimator over a long flight: memory against flight time, and speed at 30 objects.

    .venv/bin/python -m benchmarks.memory [--minutes 30] [--objects 30] [--no-vo] [--cell 12]

A synthetic flight generated on the fly (nothing is kept): the drone circles at 25 m with its
camera 60° down, always ``--objects`` pedestrians in view, each living 5–20 s and replaced by a
new one (new track id) when it dies or walks out of view — so tracks are born and leave all the
time, as in a real flight.  Measurements carry pixel, attitude, GPS and barometer noise.  The
online estimator (``keep_history=False``, as ``eyesky run`` uses it) eats it frame by frame.

As ``eyesky run`` feeds it, each frame also carries a VO relative pose (the true motion with
0.1° / 1 cm noise; ``--no-vo`` leaves it out) and the ground is cut into ``--cell`` metre
regions (``eyesky.regions``, the frontend's 12 m cells; 0: one region for the whole flight):
each box stands in its cell's region, and every 5th frame observes the plane of each region
with an object in view (the frontend's ``ground_every``).  The circle crosses ~100 cells and
comes back to them each lap, so regions are born, marginalised and re-opened all flight long.
The image frontend itself (feature tracking, depth) is not run: its cost is
``benchmarks.frontend``'s.

Printed: the process's resident memory and its C heap in use (``heap_mb``: what is allocated,
without the freed memory the allocator keeps) every simulated minute, their growth per minute
after the first window, the update time per frame (median / p99, all frames) and per keyframe
update, with the number of objects in view.
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import math
import os
import time
from collections.abc import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from eyesky.backend.estimator import Estimator
from eyesky.config import EstimatorConfig, GroundConfig
from eyesky.frames import world_R_cam
from eyesky.records import (
    Camera,
    FrameMeasurements,
    GroundObservation,
    RelativePose,
    TrackObservation,
)
from eyesky.regions import region_of

CAMERA = Camera.from_hfov(960, 540, 75.0)


def rss_mb() -> float:
    """Resident set size of this process [MB] (Linux /proc)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class _MallInfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()
        )
    ]


def heap_mb() -> float:
    """Bytes the C heap holds allocated now [MB] (glibc's ``mallinfo2``: the arenas' blocks
    in use plus mmapped ones; NaN without glibc 2.33+).  Python's objects, numpy's arrays and
    gtsam's graph all live there: RSS also counts freed memory the allocator has not handed
    back, which comes and goes with fragmentation."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallinfo2.restype = _MallInfo2
    except (OSError, AttributeError):
        return math.nan
    info = libc.mallinfo2()
    return (info.uordblks + info.hblkhd) / 2**20


VO_SIGMA_ROT = math.radians(0.1)  # [rad]
VO_SIGMA_TRANS = 0.01  # [m]
GROUND_EVERY = GroundConfig().every  # frames between plane observations, as eyesky run's


def flight(
    rng: np.random.Generator,
    frames: int,
    objects: int,
    fps: float = 30.0,
    vo: bool = True,
    cell_m: float = 12.0,
) -> Iterator[FrameMeasurements]:
    """The synthetic flight, one frame at a time (module docstring)."""
    radius, speed, alt, pitch = 200.0, 3.0, 25.0, math.radians(-60.0)
    pool: list[dict] = []
    next_id = 1
    prev_T: np.ndarray | None = None
    vo_cov = np.diag([VO_SIGMA_ROT**2] * 3 + [VO_SIGMA_TRANS**2] * 3)

    def region(p: np.ndarray) -> int:
        if cell_m <= 0:
            return 0
        return region_of(math.floor(p[0] / cell_m), math.floor(p[1] / cell_m))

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
            tracks.append(TrackObservation(o["id"], "pedestrian", uvn, box, 0.9, region(p)))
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
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, c
        rel = None
        if vo and prev_T is not None:
            prev_T_cur = np.linalg.inv(prev_T) @ T
            noisy = np.eye(4)
            noisy[:3, :3] = (
                prev_T_cur[:3, :3]
                @ Rotation.from_rotvec(rng.normal(0.0, VO_SIGMA_ROT, 3)).as_matrix()
            )
            noisy[:3, 3] = prev_T_cur[:3, 3] + rng.normal(0.0, VO_SIGMA_TRANS, 3)
            rel = RelativePose(noisy, vo_cov)
        prev_T = T
        ground = ()
        if k % GROUND_EVERY == 0:  # flat ground at up = 0: each region's plane is the same
            cam_n = R.T @ np.array([0.0, 0.0, 1.0])
            ground = tuple(
                GroundObservation(r, cam_n, float(c[2] + rng.normal(0.0, 0.1)))
                for r in sorted({o.region for o in tracks})
            )
        yield FrameMeasurements(
            frame=k,
            time=t,
            world_R_cam=Rm,
            baro_alt=float(c[2] + rng.normal(0.0, 0.1)),
            gps_enu=c + rng.normal(0.0, 0.3, 3),
            tracks=tuple(tracks),
            vo=rel,
            ground=ground,
        )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.memory")
    ap.add_argument("--minutes", type=float, default=30.0, help="flight length [min]")
    ap.add_argument("--objects", type=int, default=30, help="objects in view at any time")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-covariances", action="store_true", help="skip the marginal covariances")
    ap.add_argument("--no-vo", action="store_true", help="no VO relative poses")
    ap.add_argument(
        "--cell", type=float, default=12.0, help="ground region cell [m]; 0: one region"
    )
    args = ap.parse_args(argv)
    fps = 30.0
    n = int(args.minutes * 60 * fps)
    cfg = dataclasses.replace(EstimatorConfig(), covariances=not args.no_covariances)
    est = Estimator(CAMERA, cfg, keep_history=False)
    rng = np.random.default_rng(args.seed)
    vo = not args.no_vo
    regions = f"{args.cell:g} m ground regions" if args.cell > 0 else "ONE ground region"
    print(
        f"# estimator over a {args.minutes:g}-minute flight, {args.objects} objects in view, "
        f"{'VO relative poses' if vo else 'NO VO (telemetry deltas only)'}, {regions} with "
        f"plane observations every {GROUND_EVERY} frames; the image frontend is not run\n"
    )
    print(
        "| flight time [min] | RSS [MB] | heap in use [MB] | frames | objects in view | wall [s] |"
    )
    print("|---|---|---|---|---|---|")
    tic = time.perf_counter()
    marks: list[tuple[float, float, float]] = []
    # preallocated: lists of 54,000 Python floats would grow the heap this measures
    in_view = np.zeros(n, np.int32)
    frame_s = np.zeros(n)
    regions_seen: set[int] = set()
    for m in flight(rng, n, args.objects, fps, vo=vo, cell_m=args.cell):
        regions_seen.update(o.region for o in m.tracks)
        t0 = time.perf_counter()
        est.add_frame(m)
        frame_s[m.frame - 1] = time.perf_counter() - t0
        in_view[m.frame - 1] = len(m.tracks)
        if m.frame % int(60 * fps) == 0:
            minute = m.frame / (60 * fps)
            marks.append((minute, rss_mb(), heap_mb()))
            last_minute = in_view[m.frame - int(60 * fps) : m.frame]
            print(
                f"| {minute:.0f} | {marks[-1][1]:.0f} | {marks[-1][2]:.1f} | {m.frame} | "
                f"{np.mean(last_minute):.1f} | {time.perf_counter() - tic:.0f} |",
                flush=True,
            )
    est.finish()
    if len(marks) >= 2:
        (m0, r0, h0), (m1, r1, h1) = marks[0], marks[-1]
        span = max(m1 - m0, 1e-9)
        print(
            f"\nRSS growth from minute {m0:.0f} to {m1:.0f}: {r1 - r0:+.1f} MB "
            f"({(r1 - r0) / span:+.2f} MB per minute of flight); heap in use "
            f"{h1 - h0:+.1f} MB ({(h1 - h0) / span:+.2f} MB per minute)"
        )
    f = np.array(frame_s) * 1e3
    u = np.array(est.stats.update_s) * 1e3
    print(
        f"update per frame: median {np.median(f):.1f} ms, p99 {np.percentile(f, 99):.1f} ms, "
        f"mean {f.mean():.1f} ms (targets: median ≤ 10, p99 ≤ 50); per keyframe update: "
        f"median {np.median(u):.1f} ms, p99 {np.percentile(u, 99):.1f} ms; "
        f"{np.mean(in_view):.1f} objects in view; recoveries {est.stats.recoveries}; "
        f"{len(regions_seen)} ground regions; VO rejected {est.vo_rejected}"
    )


if __name__ == "__main__":
    main()
