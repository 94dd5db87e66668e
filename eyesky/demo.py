"""The built-in demo: simulate a default flight, run eyesky on it, score it against the truth."""

from __future__ import annotations

import time
from pathlib import Path

from eyesky.config import load_config


def run_demo(
    out_dir: str | Path,
    scene: str = "campus",
    seed: int = 0,
    frames: int = 300,
    quiet: bool = False,
) -> tuple[str, dict[str, Path]]:
    """Simulate ``scene`` into ``out_dir/flight``, run into ``out_dir/run``, evaluate.

    Returns the markdown report (also written to ``out_dir/report.md``) and the paths.
    """
    from eyesky.cli.progress import frame_bar
    from eyesky.evaluation.run import evaluate_run
    from eyesky.pipeline import run_flight
    from eyesky.sim import simulate_flight

    out = Path(out_dir)
    flight, run = out / "flight", out / "run"
    t0 = time.perf_counter()
    with frame_bar(f"simulate {scene}", disable=quiet) as bar:
        simulate_flight(
            flight, scene=scene, seed=seed, frames=frames, progress=lambda d, n: bar(d, n, {})
        )
    t1 = time.perf_counter()
    config = load_config()
    with frame_bar("run", disable=quiet) as bar:
        result = run_flight(flight, run, config, progress=bar)
    t2 = time.perf_counter()
    report = evaluate_run(run, flight)
    t3 = time.perf_counter()
    what = (
        {"tnt": "TNT", "iou": "IoU"}[config.tracker.method]
        + " tracker, "
        + ("VO + ground planes + " if config.frontend.vo.enabled else "")
        + ("joint estimator" if config.localizer.method == "joint" else "flat ground")
    )
    text = report.to_markdown(f"demo ({scene}, seed {seed}, {what})")
    text += (
        f"\nsimulate {t1 - t0:.1f} s, run {t2 - t1:.1f} s ({result.fps:.0f} frames/s), "
        f"eval {t3 - t2:.1f} s\n"
    )
    (out / "report.md").write_text(text, encoding="utf-8")
    return text, {"flight": flight, "run": run, "report": out / "report.md"}
