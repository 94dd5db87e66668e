"""TNT's camera motion between frames at reduced resolution, against full resolution.

    .venv/bin/python -m benchmarks.motion [--flight DIR | --scene crowd --seed 0]
                                          [--frames 60] [--rounds 3] [--work DIR]

:func:`eyesky.tracking.tracklets.motion_from_images` measures the frame-to-frame similarity
(corners, optical flow, RANSAC) on the images halved until their long side is at most
``MOTION_MAX_SIDE`` (640 px).  On ``--frames`` consecutive frames of a 960×540 flight
(simulated into ``WORK/<scene>-<seed>`` unless ``--flight`` names one), each frame pair is
measured both ways in turn, alternating which goes first, ``--rounds`` times: the baseline is
the same function with the limit lifted (every image at full resolution), in the same process.
Printed: ms per frame pair each way and their ratio, and how far the two translations are apart
[px] (median, p95).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from eyesky.io.detections import read_detections
from eyesky.io.flight import load_flight
from eyesky.io.video import open_frames
from eyesky.sim import simulate_flight
from eyesky.tracking import tracklets


def _measure(prev: np.ndarray, cur: np.ndarray, boxes: np.ndarray, limit: int | None):
    t0 = time.perf_counter()
    A = tracklets.motion_from_images(prev, cur, boxes, max_side=limit)
    return A, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.motion", description=__doc__.splitlines()[0])
    ap.add_argument("--flight", type=Path, default=None, help="a flight folder to use")
    ap.add_argument("--scene", default="crowd")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--work", type=Path, default=Path("motion_work"))
    args = ap.parse_args(argv)
    flight = args.flight
    if flight is None:
        flight = args.work / f"{args.scene}-{args.seed}"
        if not (flight / "flight.yaml").is_file():
            simulate_flight(flight, scene=args.scene, seed=args.seed, frames=args.frames)
    fl = load_flight(flight)
    frames = open_frames(fl.root / fl.manifest.video, fps=fl.manifest.fps)
    n = min(args.frames, len(frames))
    gray = [cv2.cvtColor(frames.read(k), cv2.COLOR_BGR2GRAY) for k in range(1, n + 1)]
    det_path = fl.manifest.detections_path(fl.root)
    if det_path is None:
        raise SystemExit(f"{flight}: flight.yaml names no detections")
    dets = read_detections(det_path)
    boxes = [dets.in_frame(k).ltwh for k in range(1, n + 1)]
    ways = {"reduced": None, "full": 10**9}
    spent = dict.fromkeys(ways, 0.0)
    apart: list[float] = []
    for r in range(args.rounds):
        for k in range(1, n):
            order = list(ways) if (r + k) % 2 == 0 else list(ways)[::-1]
            got = {}
            for name in order:
                got[name], dt = _measure(gray[k - 1], gray[k], boxes[k - 1], ways[name])
                spent[name] += dt
            if got["reduced"] is not None and got["full"] is not None:
                apart.append(float(np.abs(got["reduced"][:, 2] - got["full"][:, 2]).max()))
    pairs = args.rounds * (n - 1)
    h, w = gray[0].shape
    red, full = (1e3 * spent[k] / pairs for k in ("reduced", "full"))
    print(
        f"# {flight}: {n} frames at {w}x{h}, {args.rounds} rounds, MOTION_MAX_SIDE "
        f"{tracklets.MOTION_MAX_SIDE} px\n"
    )
    print("| | ms per frame pair |\n|---|---|")
    print(f"| full resolution (baseline) | {full:.1f} |\n| reduced | {red:.1f} |")
    print(f"\nratio reduced / full: {red / full:.2f}")
    if apart:
        print(
            f"translations apart [px]: median {np.median(apart):.2f}, "
            f"p95 {np.percentile(apart, 95):.2f} ({len(apart)} pairs)"
        )


if __name__ == "__main__":
    main()
