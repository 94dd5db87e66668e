"""``eyesky train-detector DATA... --out W [--size small|paper] [--steps N] [--seed S]
[--resume]``: train the RetinaNet on VisDrone-DET folders and simulated flights
(:mod:`eyesky.detect.train`); same data and seed, same weights."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    from eyesky.detect.config import TrainConfig

    d = TrainConfig()
    p = sub.add_parser(
        "train-detector",
        help="train the detector on VisDrone-DET folders and/or simulated flights",
    )
    p.add_argument(
        "data",
        nargs="+",
        help="VisDrone-DET folders (images/ + annotations/), flight folders with gt/gt.txt "
        "(eyesky simulate, eyesky detector-data), or folders holding them",
    )
    p.add_argument("--out", required=True, help="weights file to write (.pt); W.ckpt beside it")
    p.add_argument(
        "--size",
        choices=("small", "paper"),
        default=d.size,
        help="network size: small trains on a CPU, paper is the paper-like one",
    )
    p.add_argument("--steps", type=int, default=d.steps, help="optimiser steps")
    p.add_argument("--batch", type=int, default=d.batch, help="crops per step")
    p.add_argument("--crop", type=int, default=d.crop, help="crop side [px]")
    p.add_argument("--lr", type=float, default=d.lr, help="peak learning rate")
    p.add_argument("--seed", type=int, default=d.seed, help="seed for data order and weights")
    p.add_argument(
        "--flight-every", type=int, default=d.flight_every, help="use every N-th flight frame"
    )
    p.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads")
    p.add_argument(
        "--resume", action="store_true", help="continue from W.ckpt (written every 100 steps)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from eyesky.cli.progress import frame_bar
    from eyesky.detect.train import TrainConfig, checkpoint_path, train_detector

    if args.steps < 1 or args.batch < 1 or args.crop < 64 or args.crop % 32 or args.threads < 1:
        raise SystemExit(
            "eyesky train-detector: error: --steps, --batch, --threads >= 1; --crop a multiple "
            "of 32, >= 64"
        )
    cfg = TrainConfig(
        size=args.size,
        steps=args.steps,
        batch=args.batch,
        crop=args.crop,
        lr=args.lr,
        seed=args.seed,
        flight_every=args.flight_every,
        threads=args.threads,
    )
    with frame_bar("train", disable=args.quiet, unit="step") as bar:

        def progress(done: int, total: int, info: dict[str, float]) -> None:
            bar(done, total, {"loss": f"{info['loss']:.3f}"})

        res = train_detector(args.data, args.out, cfg, resume=args.resume, progress=progress)
    last = sum(res.losses[-50:]) / max(len(res.losses[-50:]), 1)
    print(
        f"wrote {args.out}: {res.model.spec.name} RetinaNet, {res.steps} steps on {res.images} "
        f"images, loss {last:.3f} (mean of the last 50 steps), {res.seconds:.0f} s; "
        f"checkpoint {checkpoint_path(Path(args.out))}"
    )
    return 0
