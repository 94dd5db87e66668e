"""``eyesky import dji|ulog|tlog|bin VIDEO LOG --out FLIGHT``: a flight folder from a real
drone's video and log (FORMATS.md "Importing a flight")."""

from __future__ import annotations

import argparse
from pathlib import Path

#: eyesky.io.detections.FORMATS, spelled out: the parser is built without importing numpy.
DETECTION_FORMATS = ("mot", "visdrone", "yolo", "coco", "supervision")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import",
        help="write a flight folder from a drone's video and its DJI SRT, PX4 ULog or "
        "ArduPilot .tlog/.bin log",
    )
    p.add_argument("kind", choices=("dji", "ulog", "tlog", "bin"), help="the log's format")
    p.add_argument(
        "video", metavar="VIDEO", help="the video file, or a folder of images (then give --fps)"
    )
    p.add_argument(
        "log", metavar="LOG", help="the log: DJI .SRT, PX4 .ulg, MAVLink .tlog or dataflash .bin"
    )
    p.add_argument(
        "--out", metavar="FLIGHT", required=True, help="flight folder to write (created)"
    )
    p.add_argument(
        "--detections",
        metavar="PATH",
        help="a detection file, or a folder of YOLO labels, to check and copy in (default: an "
        "empty one)",
    )
    p.add_argument(
        "--detections-format",
        default="mot",
        choices=DETECTION_FORMATS,
        help="its format: MOTChallenge, VisDrone-MOT, YOLO txt folder (ultralytics save_txt), "
        "COCO json, supervision CSVSink/JSONSink (default: mot)",
    )
    p.add_argument(
        "--detections-classes",
        metavar="TABLE",
        help="yolo/coco/supervision class ids: coco, visdrone, none (keep all, unknown) or a "
        "names file (data.yaml, classes.txt) (default: the file's own names, else coco)",
    )
    p.add_argument(
        "--intrinsics",
        metavar="FILE",
        help="OpenCV calibration YAML/XML, ROS camera_info YAML or COLMAP cameras.txt "
        "(default: --hfov)",
    )
    p.add_argument(
        "--hfov",
        metavar="DEG",
        type=float,
        help="horizontal field of view [deg] without --intrinsics (default: 84, with a warning)",
    )
    p.add_argument("--fps", type=float, help="frame rate of an image folder (default: the video's)")
    p.add_argument(
        "--first-frame-time",
        metavar="S",
        type=float,
        help="log time of frame 1 on the log's clock [s] (ULog, .bin: since boot; .tlog: "
        "unix); default: the first camera trigger (not for dji: the SRT gives frame times)",
    )
    p.add_argument(
        "--mount",
        default="gimbal",
        choices=("gimbal", "fixed"),
        help="camera mount mode (where the log does not give the camera's own angles)",
    )
    p.add_argument(
        "--mount-pitch", metavar="DEG", type=float, default=-90.0, help="mount pitch; -90 is down"
    )
    p.add_argument("--mount-yaw", metavar="DEG", type=float, default=0.0, help="mount yaw")
    p.add_argument("--mount-roll", metavar="DEG", type=float, default=0.0, help="mount roll")
    p.add_argument(
        "--ground-alt",
        metavar="M",
        type=float,
        help="MSL altitude of the take-off ground [m] (DJI SRTs with absolute altitude only, "
        "or none)",
    )
    p.add_argument("--link", action="store_true", help="symlink the video instead of copying it")
    p.add_argument("--force", action="store_true", help="replace a flight already in --out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from eyesky.io.importers import ImportOptions, import_flight

    opts = ImportOptions(
        detections=Path(args.detections) if args.detections else None,
        detections_format=args.detections_format,
        detections_classes=args.detections_classes,
        intrinsics=Path(args.intrinsics) if args.intrinsics else None,
        hfov_deg=args.hfov,
        fps=args.fps,
        first_frame_time=args.first_frame_time,
        mount_mode=args.mount,
        mount_pitch_deg=args.mount_pitch,
        mount_yaw_deg=args.mount_yaw,
        mount_roll_deg=args.mount_roll,
        ground_alt=args.ground_alt,
        link=args.link,
        force=args.force,
    )
    r = import_flight(args.kind, args.video, args.log, args.out, opts)
    print(
        f"wrote {r.flight}: {r.frames} frames at {r.fps:g} fps, frame 1 at log time "
        f"{r.first_frame_time:.3f} s ({r.sync})"
    )
    return 0
