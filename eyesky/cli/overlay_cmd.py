"""``eyesky overlay RUN [--flight FLIGHT] [--out FILE]``: the tracks drawn over the video."""

from __future__ import annotations

import argparse

from eyesky.cli._args import Deprecated


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "overlay", help="draw a run's boxes, track ids and ranges over its video (H.264 mp4)"
    )
    p.add_argument("run", metavar="RUN", help="run folder (from eyesky run)")
    p.add_argument(
        "--flight", metavar="FLIGHT", help="flight folder (default: the one in RUN/summary.json)"
    )
    p.add_argument("--out", metavar="FILE", help="video to write (default: RUN/overlay.mp4)")
    p.add_argument("--video", metavar="FILE", dest="out", action=Deprecated, new="--out")
    p.add_argument(
        "--codec",
        default="h264",
        choices=("h264", "mp4v"),
        help="h264: plays in web browsers (PyAV's FFmpeg); mp4v: OpenCV's MPEG-4 Part 2 "
        "(default: h264, mp4v with a warning where H.264 cannot be written)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from eyesky.cli.progress import frame_bar
    from eyesky.viz.overlay import render_overlay

    with frame_bar("overlay", disable=getattr(args, "quiet", False)) as bar:
        path = render_overlay(
            args.run, flight_dir=args.flight, out_path=args.out, progress=bar, codec=args.codec
        )
    print(f"wrote {path}")
    return 0
