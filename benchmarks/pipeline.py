"""Speed of the whole ``eyesky run``, per stage, on a busy 960×540 flight.

    .venv/bin/python -m benchmarks.pipeline [--scene crowd] [--frames 150] [--work DIR]
    .venv/bin/python -m benchmarks.pipeline --workers 1,2,3 [--scene campus --scene crowd]
        [--frames 100] [--rounds 2] [--offline]

Simulates the flight once (the ``crowd`` scene holds 30+ objects in view), then runs it with the
full system (VO, ground planes, TNT, joint estimator) and, in the same run, with the first
version's components (no image frontend, the IoU tracker, the flat-ground localiser) as the
baseline.  Prints frames/s end to end and milliseconds per frame for each stage, the ratio to
real time (the video's frame rate) and to the baseline.  Targets (issue 6): ≥ 15 frames/s end
to end.

``--workers 1,2,3`` instead runs the full system with each ``eyesky run --workers`` value
(:mod:`eyesky.workers`), each run its own ``eyesky run`` process as a user's is (the worker
processes' start and imports counted, as the sequential run's own are), interleaved over
``--rounds`` rounds so the machine's load falls on every value alike.  Prints per value and
scene the wall-clock frames/s, its ratio to ``--workers 1`` in the same round (median over
the rounds), each stage's ms/frame (a stage in a worker: its busy time there), and whether
tracks.txt, objects.csv, camera.tum and measurements.jsonl are byte for byte the sequential
run's.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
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


#: the files a pipelined run must write byte for byte as the sequential one
OUTPUTS = ("tracks.txt", "objects.csv", "camera.tum", "measurements.jsonl")


def _flight(work: Path, scene: str, frames: int) -> Path:
    flight = work / f"{scene}-{frames}"
    if not (flight / "flight.yaml").exists():
        simulate_flight(flight, scene=scene, frames=frames)
    return flight


def _cli_run(flight: Path, out: Path, workers: int, offline: bool) -> tuple[float, dict]:
    """One ``eyesky run`` in its own process: wall time [s] and its summary.json."""
    cmd = [sys.executable, "-m", "eyesky.cli.main", "-q", "run", str(flight), "--out", str(out)]
    cmd += ["--force", "--workers", str(workers)] + (["--offline"] if offline else [])
    tic = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - tic, json.loads((out / "summary.json").read_text())


def compare_workers(
    work: Path, scenes: list[str], frames: int, workers: list[int], rounds: int, offline: bool
) -> None:
    flights = {s: _flight(work, s, frames) for s in scenes}
    wall: dict[tuple[str, int], list[float]] = {}
    ratio: dict[tuple[str, int], list[float]] = {}
    same: dict[tuple[str, int], bool] = {}
    last: dict[tuple[str, int], dict] = {}
    for r in range(rounds):
        for scene, flight in flights.items():
            for w in workers:
                out = work / f"run-{scene}-w{w}"
                seconds, summary = _cli_run(flight, out, w, offline)
                wall.setdefault((scene, w), []).append(seconds)
                last[(scene, w)] = summary
                print(f"# round {r + 1}: {scene} --workers {w}: {seconds:.1f} s", flush=True)
            for w in workers:
                base = wall[(scene, workers[0])][-1]
                ratio.setdefault((scene, w), []).append(base / wall[(scene, w)][-1])
                ref, mine = work / f"run-{scene}-w{workers[0]}", work / f"run-{scene}-w{w}"
                ok = all((ref / f).read_bytes() == (mine / f).read_bytes() for f in OUTPUTS)
                same[(scene, w)] = same.get((scene, w), True) and ok
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    mode = "offline" if offline else "online"
    print(
        f"\n# eyesky run --workers: {', '.join(scenes)}, {frames} frames at 960×540, {mode}, "
        f"{rounds} rounds interleaved, {cores} cores ({work})\n"
    )
    print(
        "| scene | workers | frames/s (wall, median) | × workers "
        f"{workers[0]} (median of rounds) | rounds | "
        + " | ".join(STAGES)
        + " [ms/frame] | outputs identical |"
    )
    print("|---|---|---|---|---|" + "---|" * len(STAGES) + "---|")
    for scene in scenes:
        for w in workers:
            s = last[(scene, w)]
            n = s["frames_done"]
            fps = n / statistics.median(wall[(scene, w)])
            ms = [1e3 * s["timings_s"].get(k, 0.0) / n for k in STAGES]
            print(
                f"| {scene} | {w} | {fps:.2f} | {statistics.median(ratio[(scene, w)]):.2f} | "
                + ", ".join(f"{x:.2f}" for x in ratio[(scene, w)])
                + " | "
                + " | ".join(f"{x:.1f}" for x in ms)
                + f" | {'yes' if same[(scene, w)] else 'NO'} |"
            )
    if 1 in workers:
        print(
            "\nBound on free cores, from the sequential run's stage times (the busiest process "
            "sets the pace; load and start-up left out): "
            + "; ".join(
                f"{scene} " + ", ".join(f"{w}: {b:.2f}×" for w, b in bounds(last[(scene, 1)]))
                for scene in scenes
            )
        )
        print(
            "(a session's processes share its slice of a contended machine: where other "
            "work fills the cores, more processes cannot run a flight faster)"
        )


def bounds(summary: dict) -> list[tuple[int, float]]:
    """Speed-ups ``--workers`` 2 and 3 can give at most where each process has a core: the
    sequential run's processing time over that of the busiest process (eyesky.workers:
    VO + ground in one worker, with 3 the tracker in another, the rest in the run's)."""
    t = summary["timings_s"]
    work = sum(t.get(k, 0.0) for k in STAGES)
    front = t.get("vo", 0.0) + t.get("ground", 0.0)
    track = t.get("tracking", 0.0)
    rest = work - front - track
    return [(2, work / max(front, rest + track)), (3, work / max(front, track, rest))]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.pipeline")
    ap.add_argument("--scene", action="append", help="scene (repeatable; default crowd)")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--work", help="folder for the flight and runs (default: a temp dir)")
    ap.add_argument(
        "--workers",
        help="compare these eyesky run --workers values, e.g. 1,2,3 (the first is the baseline)",
    )
    ap.add_argument("--rounds", type=int, default=2, help="with --workers: interleaved rounds")
    ap.add_argument("--offline", action="store_true", help="with --workers: eyesky run --offline")
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="eyesky-speed-"))
    scenes = args.scene or ["crowd"]
    if args.workers:
        values = [int(x) for x in args.workers.split(",")]
        compare_workers(work, scenes, args.frames, values, args.rounds, args.offline)
        return
    if len(scenes) > 1:
        ap.error("one --scene without --workers")
    args.scene = scenes[0]
    flight = _flight(work, args.scene, args.frames)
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
