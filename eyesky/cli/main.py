"""``eyesky`` command line: one small module per subcommand, each parse -> one library call.

Exit status (FORMATS.md): 0 success, 1 a clear eyesky error (one line naming the file and the
problem), 2 bad usage.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from eyesky import __version__
from eyesky.errors import EyeskyError

SUBCOMMANDS = (
    "demo",
    "simulate",
    "run",
    "track",
    "eval",
    "reoptimize",
    "overlay",
    "view",
    "bench",
    "train_trackletnet",
)


def build_parser() -> argparse.ArgumentParser:
    import importlib

    parser = argparse.ArgumentParser(
        prog="eyesky",
        description="Drone video + flight log + detections -> 3D tracks of objects on the ground.",
    )
    parser.add_argument("--version", action="version", version=f"eyesky {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"eyesky.cli.{name}_cmd")
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    # Our messages at the chosen level; the libraries we call (TrackEval, evo, matplotlib)
    # log timings at INFO, which a user does not need: they stay at WARNING.
    logging.basicConfig(level=logging.WARNING, format="eyesky: %(levelname)s: %(message)s")
    logging.getLogger("eyesky").setLevel(level)
    try:
        return int(args.func(args) or 0)
    except EyeskyError as e:
        print(f"eyesky: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("eyesky: interrupted; outputs written so far are kept", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
