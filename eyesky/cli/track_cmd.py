"""``eyesky track DETECTIONS --out TRACKS [--format mot|visdrone]``: 2D tracking alone."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track", help="2D multi-object tracking of a detection file (MOTChallenge results out)"
    )
    p.add_argument("detections", help="detection file (MOTChallenge or VisDrone-MOT)")
    p.add_argument("--out", required=True, help="tracks file to write")
    p.add_argument("--format", default="mot", choices=("mot", "visdrone"))
    p.add_argument("--config", help="YAML overriding configs/default.yaml (tracker keys)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from eyesky.config import load_config
    from eyesky.io.detections import read_detections, write_tracks
    from eyesky.tracking.iou import track_detections

    config = load_config(args.config)
    dets = read_detections(args.detections, args.format, allow_empty=True)
    tracks = track_detections(dets, config.tracker)
    write_tracks(args.out, tracks, no_world="-1")
    print(f"wrote {args.out}: {len(set(tracks.id.tolist()))} tracks, {len(tracks)} boxes")
    return 0
