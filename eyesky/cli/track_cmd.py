"""``eyesky track DETECTIONS --out TRACKS [--format mot|visdrone] [--video VIDEO_OR_DIR]
[--width W --height H] [--fps F] [--force]``: 2D tracking alone (TNT by default;
``tracker.method: iou`` in ``--config`` for the IoU one); an existing TRACKS file is replaced
only with ``--force``."""

from __future__ import annotations

import argparse

from eyesky.cli._args import Deprecated


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track", help="2D multi-object tracking of a detection file (MOTChallenge results out)"
    )
    p.add_argument(
        "detections", metavar="DETECTIONS", help="detection file (MOTChallenge or VisDrone-MOT)"
    )
    p.add_argument("--out", metavar="TRACKS", required=True, help="tracks file to write")
    p.add_argument(
        "--format",
        default="mot",
        choices=("mot", "visdrone", "yolo", "coco", "supervision"),
        help="the detections' format (yolo: a folder of label files, needs the image size) "
        "(default: mot)",
    )
    p.add_argument(
        "--classes",
        metavar="TABLE",
        help="yolo/coco/supervision class ids: coco, visdrone, none or a names file "
        "(default: the file's own names, else coco)",
    )
    p.add_argument(
        "--video",
        metavar="VIDEO_OR_DIR",
        help="the video or image folder the detections were made on: appearance cues and "
        "image-based camera-motion compensation (default: none, boxes alone)",
    )
    p.add_argument(
        "--frames", metavar="VIDEO_OR_DIR", dest="video", action=Deprecated, new="--video"
    )
    p.add_argument(
        "--width",
        metavar="W",
        type=int,
        help="image width [px] the detections were made on, with --height: boxes off the "
        "image are warned about (default: the video's; without --video unchecked)",
    )
    p.add_argument("--height", metavar="H", type=int, help="image height [px], with --width")
    p.add_argument("--fps", type=float, help="frame rate (default: the video's, else 30 frames/s)")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="YAML overriding configs/default.yaml (tracker, tnt keys; default: none)",
    )
    p.add_argument("--force", action="store_true", help="replace a tracks file already at --out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from eyesky.config import load_config
    from eyesky.errors import EyeskyError
    from eyesky.io.checks import boxes_off_image, detections_beyond_video
    from eyesky.io.detections import read_detection_file, write_tracks

    out = Path(args.out)
    if out.is_dir():
        raise EyeskyError(out, "--out is a folder; give the tracks file to write (e.g. tracks.txt)")
    if not out.parent.is_dir():
        raise EyeskyError(out, f"--out: the folder {out.parent} does not exist")
    if out.exists() and not args.force:
        raise EyeskyError(out, "exists already; --force replaces it, or give another --out file")
    if args.fps is not None and not args.fps > 0:
        raise EyeskyError("--fps", f"expected a positive frame rate, got {args.fps}")
    if (args.width is None) != (args.height is None):
        raise EyeskyError("--width/--height", "give both, or neither")
    for name in ("width", "height"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise EyeskyError(f"--{name}", f"expected a positive number of pixels, got {v}")
    config = load_config(args.config)
    frames = None
    size = None if args.width is None else (args.width, args.height)
    if args.video:
        from eyesky.io.video import open_frames

        frames = open_frames(args.video, fps=args.fps)
        if size is not None and size != (frames.width, frames.height):
            raise EyeskyError(
                args.video,
                f"the video is {frames.width}x{frames.height} but --width/--height say "
                f"{size[0]}x{size[1]}",
            )
        size = (frames.width, frames.height)
    from eyesky.io.flight import CLASS_TABLES, frame_names_of

    classes = args.classes
    if classes is not None and args.format in ("mot", "visdrone"):
        raise EyeskyError("--classes", f"is for yolo, coco and supervision, not {args.format}")
    dets = read_detection_file(
        args.detections,
        args.format,
        allow_empty=True,
        image_size=size,
        frame_names=frame_names_of(frames) if frames is not None else None,
        classes=classes if classes in (None, *CLASS_TABLES) else Path(classes),
    ).boxes
    if frames is not None:
        if detections_beyond_video(dets, len(frames), args.detections):
            dets = dets.select(dets.frame <= len(frames))
    if size is not None:
        boxes_off_image(dets, size[0], size[1], args.detections)
    if config.tracker.method == "iou":
        from eyesky.tracking.iou import track_detections

        tracks = track_detections(dets, config.tracker)
    else:
        from eyesky.tracking.tnt import tnt_track

        fps = args.fps or (frames.fps if frames is not None else None)
        cfg = dataclasses.replace(config.tnt, fps=fps or 30.0)
        tracks = tnt_track(dets, frames, cfg)
    try:
        write_tracks(out, tracks, no_world="-1")
    except OSError as e:
        raise EyeskyError(out, f"cannot write the tracks ({e.strerror})") from None
    print(f"wrote {args.out}: {len(set(tracks.id.tolist()))} tracks, {len(tracks)} boxes")
    return 0
