"""``eyesky track DETECTIONS --out TRACKS [--format mot|visdrone] [--frames VIDEO_OR_DIR]``:
2D tracking alone (TNT by default; ``tracker.method: iou`` in ``--config`` for the IoU one)."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track", help="2D multi-object tracking of a detection file (MOTChallenge results out)"
    )
    p.add_argument("detections", help="detection file (MOTChallenge or VisDrone-MOT)")
    p.add_argument("--out", required=True, help="tracks file to write")
    p.add_argument("--format", default="mot", choices=("mot", "visdrone"))
    p.add_argument(
        "--frames",
        help="the video or image folder the detections were made on: appearance cues and "
        "image-based camera-motion compensation (optional)",
    )
    p.add_argument("--fps", type=float, help="frame rate (default: the video's, else 30)")
    p.add_argument("--config", help="YAML overriding configs/default.yaml (tracker, tnt keys)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from eyesky.config import load_config
    from eyesky.errors import EyeskyError
    from eyesky.io.detections import read_detections, write_tracks

    out = Path(args.out)
    if out.is_dir():
        raise EyeskyError(out, "--out is a folder; give the tracks file to write (e.g. tracks.txt)")
    if not out.parent.is_dir():
        raise EyeskyError(out, f"--out: the folder {out.parent} does not exist")
    if args.fps is not None and not args.fps > 0:
        raise EyeskyError("--fps", f"expected a positive frame rate, got {args.fps}")
    config = load_config(args.config)
    dets = read_detections(args.detections, args.format, allow_empty=True)
    if config.tracker.method == "iou":
        from eyesky.tracking.iou import track_detections

        tracks = track_detections(dets, config.tracker)
    else:
        from eyesky.tracking.tnt import tnt_track

        frames = None
        fps = args.fps
        if args.frames:
            from eyesky.io.video import open_frames

            frames = open_frames(args.frames, fps=args.fps)
            fps = fps or frames.fps
        cfg = dataclasses.replace(config.tnt, fps=fps or 30.0)
        tracks = tnt_track(dets, frames, cfg)
    try:
        write_tracks(out, tracks, no_world="-1")
    except OSError as e:
        raise EyeskyError(out, f"cannot write the tracks ({e.strerror})") from None
    print(f"wrote {args.out}: {len(set(tracks.id.tolist()))} tracks, {len(tracks)} boxes")
    return 0
