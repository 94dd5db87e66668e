"""``eyesky reoptimize``: batch re-optimisation of a recorded run from its measurements alone.

A run folder's ``measurements.jsonl`` holds every measurement the graph is built from and its
``summary.json`` the camera intrinsics and home, so no video is needed: the whole flight is
solved at once (Levenberg–Marquardt, :func:`eyesky.backend.estimator.batch_estimate`),
optionally with other estimator settings, into a new run folder.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np

from eyesky import __version__
from eyesky.backend.estimator import batch_estimate
from eyesky.config import PipelineConfig, to_dict
from eyesky.errors import EyeskyError
from eyesky.io.outputs import (
    RunResult,
    RunWriter,
    ground_map,
    read_frame_measurements,
    read_summary,
)
from eyesky.records import GeoPoint

logger = logging.getLogger(__name__)


def reoptimize(
    run_dir: str | Path, out_dir: str | Path, config: PipelineConfig | None = None
) -> RunResult:
    """Re-solve the run in ``run_dir`` offline and write a new run folder ``out_dir``."""
    config = config or PipelineConfig()
    run = Path(run_dir)
    out = Path(out_dir)
    if run.resolve() == out.resolve():
        raise EyeskyError(out, "the output folder must differ from the run being re-optimised")
    tic = time.perf_counter()
    source = read_summary(run / "summary.json")
    home = GeoPoint(*source.telemetry.home) if source.telemetry and source.telemetry.home else None
    frames = read_frame_measurements(run / "measurements.jsonl")
    if not frames:
        raise EyeskyError(run / "measurements.jsonl", "holds no measurements")
    t_load = time.perf_counter() - tic
    finals = batch_estimate(source.camera, frames, config.estimator)
    t_solve = time.perf_counter() - tic - t_load
    times = np.array([f.time for f in frames])
    tracks = {o.id for f in finals for o in f.objects}
    with RunWriter(out) as writer:
        for m, fe in zip(frames, finals, strict=True):
            writer.measurement(m)
            writer.estimate(fe, home)
        loc, cell_m = config.localizer, config.frontend.ground.cell_m
        writer.ground(ground_map(writer.ground_planes, times, cell_m, loc.ground_height))
        total = time.perf_counter() - tic
        minutes = (times[-1] - times[0]) / 60.0 if len(times) > 1 else 0.0
        writer.summary(
            dataclasses.replace(
                source,
                eyesky_version=__version__,
                status="complete",
                error=None,
                source_run=str(run.resolve()),
                mode="reoptimize (batch LM)",
                frames_done=len(frames),
                frames_total=len(frames),
                frames_written=writer.last_frame,
                tracks=len(tracks),
                estimator=None,
                timings_s={"load": t_load, "solve": t_solve, "total": total},
                seconds_per_minute_of_flight=total / minutes if minutes > 0 else None,
                config=to_dict(config),
            )
        )
    logger.info("re-optimised %d frames in %.1f s", len(frames), time.perf_counter() - tic)
    return RunResult(
        out,
        len(frames),
        len(frames),
        len(tracks),
        {"load": t_load, "solve": t_solve, "total": total},
    )
