"""``eyesky reoptimize OUT [--out OUT2] [--config FILE]``: batch re-optimisation of a run."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reoptimize", help="re-solve a recorded run offline from its measurements")
    p.add_argument("run", help="run output folder (with measurements.jsonl)")
    p.add_argument("--out", help="new run folder (default: RUN_reopt)")
    p.add_argument("--config", help="YAML overriding configs/default.yaml (estimator keys)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from eyesky.config import load_config
    from eyesky.reoptimize import reoptimize

    out = args.out or f"{args.run.rstrip('/')}_reopt"
    result = reoptimize(args.run, out, load_config(args.config))
    print(
        f"wrote {result.out_dir}: {result.frames_done} frames, {result.tracks} tracks, "
        f"solved in {result.timings_s['solve']:.1f} s"
    )
    return 0
