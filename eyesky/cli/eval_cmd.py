"""``eyesky eval OUT --flight FLIGHT``: MOT metrics, localisation table, camera ATE."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="score a run against a flight's ground truth")
    p.add_argument("out", help="run output folder")
    p.add_argument("--flight", required=True, help="the flight folder (with gt/)")
    p.add_argument("--report", help="also write the tables to this markdown file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from eyesky.evaluation.run import evaluate_run

    report = evaluate_run(args.out, args.flight)
    text = report.to_markdown(Path(args.out).name)
    print(text)
    if args.report:
        Path(args.report).write_text(text, encoding="utf-8")
    return 0
