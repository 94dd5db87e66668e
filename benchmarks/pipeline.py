"""Speed of the whole ``eyesky run``, per stage, on a busy 960×540 flight.

    .venv/bin/python -m benchmarks.pipeline [--scene crowd] [--frames 150] [--work DIR]

Simulates the flight once (the ``crowd`` scene holds 30+ objects in view), then runs it with the
full system (VO, ground planes, TNT, joint estimator) and, in the same run, with the first
version's components (no image frontend, the IoU tracker, the flat-ground localiser) as the
baseline.  Prints frames/s end to end and milliseconds per frame for each stage, the ratio to
real time (the video's frame rate) and to the baseline.  Targets (issue 6): ≥ 15 frames/s end
to end.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

from eyesky.config import FrontendConfig, PipelineConfig
from eyesky.pipeline import run_flight
from eyesky.sim import simulate_flight

STAGES = ("read_frames", "vo", "ground", "tracking", "localization", "write")


def configs() -> dict[str, PipelineConfig]:
    full = PipelineConfig()
    base = dataclasses.replace(
        full,
        frontend=FrontendConfig(
            vo=dataclasses.replace(full.frontend.vo, enabled=False),
            ground=dataclasses.replace(full.frontend.ground, enabled=False),
        ),
        tracker=dataclasses.replace(full.tracker, method="iou"),
        localizer=dataclasses.replace(full.localizer, method="flat"),
    )
    return {"full system": full, "baseline (IoU + flat ground)": base}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.pipeline")
    ap.add_argument("--scene", default="crowd")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--work", help="folder for the flight and runs (default: a temp dir)")
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="eyesky-speed-"))
    flight = work / f"{args.scene}-{args.frames}"
    if not (flight / "flight.yaml").exists():
        simulate_flight(flight, scene=args.scene, frames=args.frames)
    rows = {}
    for name, cfg in configs().items():
        out = work / ("full" if name == "full system" else "baseline")
        run_flight(flight, out, cfg)
        rows[name] = json.loads((out / "summary.json").read_text())
    fps_video = 30.0
    full = rows["full system"]
    boxes = sum(1 for _ in (work / "full" / "tracks.txt").open()) / max(full["frames_done"], 1)
    print(f"# eyesky run speed: {args.scene}, {args.frames} frames at 960×540 ({work})\n")
    print(f"{boxes:.1f} tracked objects per frame (full system)\n")
    print("| | end to end [frames/s] | × real time | " + " | ".join(STAGES) + " [ms/frame] |")
    print("|---|---|---|" + "---|" * len(STAGES))
    for name, s in rows.items():
        n = s["frames_done"]
        fps = s["fps"]["end_to_end"]
        ms = [1e3 * s["timings_s"].get(k, 0.0) / n for k in STAGES]
        print(
            f"| {name} | {fps:.1f} | {fps / fps_video:.2f} | "
            + " | ".join(f"{x:.1f}" for x in ms)
            + " |"
        )
    base_fps = rows["baseline (IoU + flat ground)"]["fps"]["end_to_end"]
    print(
        f"\nfull system / baseline: {full['fps']['end_to_end'] / base_fps:.3f} of its frame "
        f"rate (target: ≥ 15 frames/s end to end, i.e. {15 / fps_video:.2f} × real time)"
    )


if __name__ == "__main__":
    main()
