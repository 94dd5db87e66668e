"""``eyesky overlay OUT [--flight FLIGHT] [--video FILE]``: the tracks drawn over the video."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "overlay", help="draw a run's boxes, track ids and ranges over its video (mp4)"
    )
    p.add_argument("out", help="run folder (from eyesky run)")
    p.add_argument("--flight", help="flight folder (default: the one in OUT/summary.json)")
    p.add_argument("--video", help="video to write (default: OUT/overlay.mp4)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from eyesky.cli.progress import frame_bar
    from eyesky.viz.overlay import render_overlay

    with frame_bar("overlay", disable=getattr(args, "quiet", False)) as bar:
        path = render_overlay(args.out, flight_dir=args.flight, out_path=args.video, progress=bar)
    print(f"wrote {path}")
    return 0
