"""2D tracking on real drone trajectories: MDMT ground truth -> faulty detections -> tracker.

    .venv/bin/python -m benchmarks.tracking [--sequences 26-1 31-2 ...] [--seed 0]

Detections are made from each sequence's ground truth with a detector's faults
(:mod:`eyesky.tracking.faults`: jitter, 10–30 % misses in bursts, fragments, false positives;
seeded, the miss rate drawn per sequence), then tracked; TrackEval HOTA / IDF1 / MOTA / IDSW per
sequence and combined, and the tracking speed in frames/s (detector excluded).  The tracker
today is the first-version IoU tracker; TNT (issue 5) is measured against it here, next to
ByteTrack and OC-SORT once those baselines are installed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from eyesky.evaluation.mot import mot_metrics, mot_metrics_combined
from eyesky.io.detections import read_ground_truth
from eyesky.tracking.faults import DetectorFaults, detections_from_ground_truth
from eyesky.tracking.iou import track_detections

MDMT = (
    Path(__file__).resolve().parents[1]
    / ".."
    / "shared"
    / "data"
    / "mdmt_multidrone_mot_gt"
    / "gt_mot"
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.tracking")
    ap.add_argument("--sequences", nargs="*", default=None, help="default: all 28")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    names = args.sequences or sorted(p.stem for p in MDMT.glob("*.txt"))
    rng = np.random.default_rng(args.seed)
    print("# tracking benchmark: MDMT ground truth with detector faults, IoU tracker\n")
    print("| sequence | frames | GT ids | miss rate | HOTA | IDF1 | MOTA | IDSW | frames/s |")
    print("|---|---|---|---|---|---|---|---|---|")
    pairs = []
    total_frames, total_s = 0, 0.0
    for name in names:
        gt = read_ground_truth(MDMT / f"{name}.txt")
        miss = float(rng.uniform(0.1, 0.3))
        det = detections_from_ground_truth(gt, rng, DetectorFaults(miss_rate=miss))
        tic = time.perf_counter()
        tracks = track_detections(det)
        dt = time.perf_counter() - tic
        n = int(gt.frame.max())
        total_frames += n
        total_s += dt
        m = mot_metrics(gt, tracks, motmetrics=False)
        pairs.append((gt, tracks))
        print(
            f"| {name} | {n} | {len(np.unique(gt.id))} | {miss:.2f} | {100 * m.hota:.1f} | "
            f"{100 * m.idf1:.1f} | {100 * m.mota:.1f} | {m.idsw} | {n / dt:.0f} |"
        )
    c = mot_metrics_combined(pairs, motmetrics=False)
    print(
        f"| **combined** | {total_frames} | | | {100 * c.hota:.1f} | {100 * c.idf1:.1f} | "
        f"{100 * c.mota:.1f} | {c.idsw} | {total_frames / total_s:.0f} |"
    )


if __name__ == "__main__":
    main()
