"""Sensor faults survived (issue 14): each fault against the same flight clean, in one run.

``python -m benchmarks.faults [--kinds ...] [--seeds 0] [--frames 480] [--work DIR]``
simulates each seed's flight clean and once per fault kind with that fault (starting at
``--start`` s of video time, the kind's duration and magnitude below; the clock offset lasts
the whole flight), runs ``eyesky run`` (the full system: VO, ground planes, TNT, the joint
estimator, :func:`eyesky.pipeline.run_flight`) on each and scores it against the truth.

Per kind the table gives the mean absolute 3D object error [m] of the faulty flight, with
the clean flight's over the same frames in brackets, in three windows of video time:
``before`` the fault, ``during`` it, and the ``after`` 2 s (:data:`AFTER_S`) that follow.
``back``: the after-window's error within the clean one's + 10 % (:data:`BACK_TOLERANCE`);
with several seeds, the cells are means over the seeds and ``back`` counts the seeds back.
``reported``: the seeds whose ``summary.json`` ``faults`` name the fault
(:data:`EXPECTED`) overlapping its window.  The clock offset covers the whole flight: its
``during`` is the whole video.

Every flight and run stays under ``--work`` (a flight already there is reused, a run is
redone unless ``--resume`` and complete); ``faults.json`` there holds every row.  The default
(one seed, every kind, 480 frames at 480x270) takes about 15 minutes on one free core.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eyesky.config import PipelineConfig, load_config
from eyesky.evaluation.run import evaluate_run
from eyesky.pipeline import run_flight
from eyesky.sim import simulate_flight
from eyesky.sim.faults import FAULT_KINDS, Fault

#: [s] the window after the fault in which the error must be back
AFTER_S = 2.0
#: back: the after-window's error at most the clean one's times (1 + this)
BACK_TOLERANCE = 0.10

#: Each kind's duration [s] and magnitude (None: the kind's default) as the issue names them.
FAULTS: dict[str, tuple[float, float | None]] = {
    "baro_dropout": (5.0, None),
    "baro_step": (3.0, 50.0),
    "gps_glitch": (2.0, 100.0),
    "gps_loss": (10.0, None),
    "yaw_bias": (5.0, 10.0),
    "blur": (1.0, None),
    "whiteout": (1.0, None),
    "dropped_frames": (1.0, None),  # 30 frames at 30 fps
    "clock_offset": (0.0, 0.5),
    "pure_rotation": (3.0, None),
    "textureless": (2.0, None),
    "false_positives": (2.0, None),
    "no_detections": (2.0, None),
}

#: The (sensor, kind) in summary.json's faults that reports each simulated fault.
EXPECTED: dict[str, tuple[str, str]] = {
    "baro_dropout": ("baro", "dropout"),
    "baro_step": ("baro", "step"),
    "gps_glitch": ("gps", "jump"),
    "gps_loss": ("gps", "dropout"),
    "yaw_bias": ("attitude", "step"),
    "blur": ("camera", "low_detail"),
    "whiteout": ("camera", "overexposed"),
    "dropped_frames": ("camera", "frozen"),
    "clock_offset": ("telemetry", "clock_offset"),
    "pure_rotation": ("camera", "no_baseline"),
    "textureless": ("camera", "low_detail"),
    "false_positives": ("detections", "burst"),
    "no_detections": ("detections", "missing"),
}
WINDOWS = ("before", "during", "after")


@dataclass(frozen=True)
class Row:
    """One faulty flight against its clean twin: mean absolute 3D error [m] per window
    (NaN: nothing estimated there), whether the fault was reported, and the seconds taken."""

    kind: str
    seed: int
    faulty: dict[str, float]
    clean: dict[str, float]
    reported: bool
    seconds: float

    @property
    def back(self) -> bool:
        f, c = self.faulty["after"], self.clean["after"]
        return bool(math.isfinite(f) and f <= c * (1.0 + BACK_TOLERANCE))


def windows(kind: str, start_s: float, fps: float, n_frames: int) -> dict[str, tuple[float, float]]:
    """The before / during / after windows [s of video time, half open] of a fault."""
    end_video = n_frames / fps
    if kind == "clock_offset":
        nan = (math.nan, math.nan)
        return {"before": nan, "during": (0.0, end_video), "after": nan}
    end = start_s + FAULTS[kind][0]
    return {"before": (0.0, start_s), "during": (start_s, end), "after": (end, end + AFTER_S)}


def window_errors(
    run: Path, flight: Path, spans: dict[str, tuple[float, float]]
) -> dict[str, float]:
    """Mean absolute 3D error [m] of the run's matched objects in each window (by the frame's
    video time ``(k - 1) / fps``)."""
    r = evaluate_run(run, flight)
    if r.localization is None:
        return dict.fromkeys(spans, math.nan)
    loc = r.localization
    fps = _fps(flight)
    t = (loc.frame - 1) / fps
    e = loc.error_m
    out = {}
    for name, (a, b) in spans.items():
        m = (t >= a - 1e-9) & (t < b - 1e-9) & np.isfinite(e)
        out[name] = float(np.mean(e[m])) if m.any() else math.nan
    return out


def _fps(flight: Path) -> float:
    from eyesky.io.flight import load_manifest

    fps = load_manifest(flight).fps
    return float(fps) if fps is not None else 30.0


def reported(run: Path, kind: str, span: tuple[float, float], slack_s: float = 1.0) -> bool:
    """Whether the run's summary.json names the fault (``EXPECTED``) overlapping ``span``."""
    sensor, what = EXPECTED[kind]
    faults = json.loads((run / "summary.json").read_text(encoding="utf-8"))["faults"]
    a, b = span
    return any(
        f["sensor"] == sensor
        and f["kind"] == what
        and f["start_s"] <= b + slack_s
        and f["end_s"] >= a - slack_s
        for f in faults
    )


def _flight(work: Path, args: argparse.Namespace, seed: int, kind: str | None) -> Path:
    name = f"{args.scene}{seed}_{kind or 'clean'}"
    flight = work / name
    if not (flight / "flight.yaml").is_file():
        faults = []
        if kind is not None:
            duration, magnitude = FAULTS[kind]
            start = 0.0 if kind == "clock_offset" else args.start
            faults = [Fault(kind, start, duration, magnitude)]  # type: ignore[arg-type]
        w, h = args.size
        simulate_flight(
            flight,
            scene=args.scene,
            seed=seed,
            frames=args.frames,
            width=w,
            height=h,
            faults=faults,
        )
    return flight


def _run(flight: Path, config: PipelineConfig, resume: bool = False) -> Path:
    out = flight.with_name(flight.name + "_run")
    summary = out / "summary.json"
    if resume and summary.is_file():
        if json.loads(summary.read_text(encoding="utf-8")).get("status") == "complete":
            return out
    run_flight(flight, out, config)
    return out


def _cell(f: float, c: float) -> str:
    if not math.isfinite(f) and not math.isfinite(c):
        return "–"
    fs = f"{f:.2f}" if math.isfinite(f) else "–"
    cs = f"{c:.2f}" if math.isfinite(c) else "–"
    return f"{fs} ({cs})"


def table(rows: list[Row], kinds: list[str]) -> str:
    """The markdown table: per kind, the means over its seeds."""
    lines = [
        "| fault | before | during | 2 s after | after / clean | back | reported |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind in kinds:
        rs = [r for r in rows if r.kind == kind]
        if not rs:
            continue
        cells = []
        for w in WINDOWS:
            f = _nanmean([r.faulty[w] for r in rs])
            c = _nanmean([r.clean[w] for r in rs])
            cells.append(_cell(f, c))
        fa, ca = _nanmean([r.faulty["after"] for r in rs]), _nanmean([r.clean["after"] for r in rs])
        ratio = f"{fa / ca - 1.0:+.1%}" if math.isfinite(fa) and ca > 0 else "–"
        back = "–" if kind == "clock_offset" else f"{sum(r.back for r in rs)}/{len(rs)}"
        rep = f"{sum(r.reported for r in rs)}/{len(rs)}"
        duration, magnitude = FAULTS[kind]
        label = kind + (f" {magnitude:g}" if magnitude is not None else "")
        label += f" {duration:g} s" if kind != "clock_offset" else " (whole flight)"
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {ratio} | {back} | {rep} |")
    return "\n".join(lines)


def _nanmean(x: list[float]) -> float:
    a = np.asarray(x, float)
    return float(np.mean(a[np.isfinite(a)])) if np.isfinite(a).any() else math.nan


def main(argv: list[str] | None = None) -> list[Row]:
    ap = argparse.ArgumentParser(prog="benchmarks.faults", description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", nargs="+", default=list(FAULTS), choices=list(FAULTS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--frames", type=int, default=480, help="frames per flight (30 fps)")
    ap.add_argument("--scene", default="grass")
    ap.add_argument("--start", type=float, default=4.0, help="fault start [s of video]")
    ap.add_argument("--size", nargs=2, type=int, default=[480, 270], help="image width height")
    ap.add_argument("--config", type=Path, default=None, help="pipeline config (default: defaults)")
    ap.add_argument("--work", type=Path, default=Path("faults_work"))
    ap.add_argument(
        "--resume", action="store_true", help="keep the runs already complete under --work"
    )
    args = ap.parse_args(argv)
    for kind in args.kinds:
        if kind != "clock_offset" and args.start + FAULTS[kind][0] + AFTER_S > args.frames / 30.0:
            ap.error(f"{kind}: the fault and the {AFTER_S:g} s after it end after the video")
    assert set(FAULTS) == set(FAULT_KINDS)
    config = load_config(args.config)
    args.work.mkdir(parents=True, exist_ok=True)
    rows: list[Row] = []
    for seed in args.seeds:
        tic = time.perf_counter()
        clean_flight = _flight(args.work, args, seed, None)
        clean_run = _run(clean_flight, config, args.resume)
        print(f"seed {seed} clean ({time.perf_counter() - tic:.0f} s)", flush=True)
        fps = _fps(clean_flight)
        for kind in args.kinds:
            tic = time.perf_counter()
            flight = _flight(args.work, args, seed, kind)
            run = _run(flight, config, args.resume)
            spans = windows(kind, args.start, fps, args.frames)
            row = Row(
                kind,
                seed,
                window_errors(run, flight, spans),
                window_errors(clean_run, clean_flight, spans),
                reported(run, kind, spans["during"]),
                time.perf_counter() - tic,
            )
            rows.append(row)
            cells = " ".join(f"{w} {_cell(row.faulty[w], row.clean[w])}" for w in WINDOWS)
            print(
                f"seed {seed} {kind}: {cells} back {row.back} reported {row.reported} "
                f"({row.seconds:.0f} s)",
                flush=True,
            )
    print(
        f"\n{args.scene}, seeds {args.seeds}, {args.frames} frames at {args.size[0]}x"
        f"{args.size[1]}, faults from {args.start:g} s; mean absolute 3D error [m], faulty "
        f"(clean) in the same frames; back: after within clean +{BACK_TOLERANCE:.0%}\n"
    )
    print(table(rows, args.kinds))
    payload: list[dict[str, Any]] = [{**asdict(r), "back": r.back} for r in rows]
    (args.work / "faults.json").write_text(json.dumps(payload, indent=1), encoding="utf-8")
    return rows


if __name__ == "__main__":
    main()
