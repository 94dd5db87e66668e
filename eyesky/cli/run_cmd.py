"""``eyesky run FLIGHT --out RUN [--config FILE] [--offline] [--force] [--detector W]
[--workers N]``."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="track and localise the objects of a flight")
    p.add_argument("flight", metavar="FLIGHT", help="flight folder holding flight.yaml")
    p.add_argument("--out", metavar="RUN", required=True, help="run folder to write (created)")
    p.add_argument(
        "--config", metavar="FILE", help="YAML overriding configs/default.yaml (default: none)"
    )
    p.add_argument(
        "--offline",
        action="store_true",
        help="solve the whole flight at once (batch LM) instead of the sliding window: "
        "more accurate, outputs only at the end (measurements are written as they come)",
    )
    p.add_argument("--force", action="store_true", help="replace a run already in --out")
    p.add_argument(
        "--detector",
        metavar="W",
        help="detect the video with these weights (a .pt from eyesky train-detector, an .onnx, "
        "or 'small': the shipped ones) instead of reading the flight's detection file; the "
        "detections go to OUT/detections.txt",
    )
    p.add_argument(
        "--workers",
        metavar="N",
        type=_workers,
        help="processes to run the stages in: 1 (one after the other), 2 (VO + ground in a "
        "worker), 3 (the tracker in another), or auto (1 on two cores or fewer, else "
        "min(3, cores - 1)); the outputs are the same (default: the config's run.workers, 1)",
    )
    p.set_defaults(func=run)


def _workers(text: str) -> int | str:
    if text == "auto":
        return text
    if text in ("1", "2", "3"):
        return int(text)
    raise argparse.ArgumentTypeError(f"expected 1, 2, 3 or auto, got {text!r}")


def run(args: argparse.Namespace) -> int:
    from eyesky.cli._outputs import check_run_out
    from eyesky.cli._signals import stop_between_frames
    from eyesky.cli.progress import frame_bar
    from eyesky.config import load_config
    from eyesky.pipeline import run_flight

    config = load_config(args.config)
    check_run_out(args.out, args.force)
    with (
        frame_bar("detect", disable=args.quiet) as detect_bar,
        frame_bar("run", disable=args.quiet) as bar,
        stop_between_frames() as stop,
    ):

        def detect_progress(done: int, total: int, info: dict[str, Any]) -> None:
            detect_bar(done, total, info)
            stop.check()

        def progress(done: int, total: int, info: dict[str, Any]) -> None:
            bar(done, total, info)
            stop.check()  # Ctrl-C / SIGTERM: here, between frames, never mid-update

        result = run_flight(
            args.flight,
            args.out,
            config,
            progress=progress,
            offline=args.offline,
            detector=args.detector,
            detect_progress=detect_progress,
            workers=args.workers,
        )
    print(
        f"wrote {result.out_dir}: {result.frames_done}/{result.frames_total} frames, "
        f"{result.tracks} tracks, {result.fps:.1f} frames/s"
    )
    return 0
