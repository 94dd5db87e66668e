"""The frontend stage (``eyesky.frontend.stage.Frontend``): the checks it makes on the VO."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from eyesky.config import PipelineConfig
from eyesky.frontend.stage import SCALE_CHECK_FRAMES, Frontend
from eyesky.io.flight import frame_telemetry, load_flight
from eyesky.io.video import open_frames
from eyesky.records import VelocityFix
from eyesky.sim import simulate_flight

FRAMES = 60


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("stage")
    simulate_flight(root, scene="grass", seed=1, frames=FRAMES, width=480, height=270)
    return root


def _run(flight: Path, speed_factor: float) -> Frontend:
    """The frontend over the flight, its GPS velocities times ``speed_factor``."""
    fl = load_flight(flight)
    frames = open_frames(fl.root / fl.manifest.video, fps=fl.manifest.fps)
    tel = frame_telemetry(fl, len(frames), frames.fps)
    vel = tuple(
        tuple(VelocityFix(f.time, f.world_v * speed_factor) for f in fixes)
        for fixes in tel.gps_velocity
    )
    tel = dataclasses.replace(tel, gps_velocity=vel)
    fe = Frontend(fl.camera, PipelineConfig().frontend, tel)
    steps = []
    for k in range(1, len(frames) + 1):
        ctx = fe.track(k, frames.read(k))
        if ctx.vo is not None:
            steps.append(float(np.linalg.norm(ctx.vo.prev_T_cur[:3, 3])))
    fe.steps = steps  # type: ignore[attr-defined]
    return fe


def test_a_new_map_is_rescaled_to_the_gps_speed(flight: Path) -> None:
    """The barometric start is right on this flight (within 5 %): nothing changes; with GPS
    saying the drone flies 30 % faster, the map is scaled up by that after its first
    frames, and the VO's later steps are 30 % longer."""
    same = _run(flight, 1.0)
    assert same.rescaled == []
    fast = _run(flight, 1.3)
    assert len(fast.rescaled) == 1 and fast.rescaled[0] == pytest.approx(1.3, rel=0.05)
    n = SCALE_CHECK_FRAMES + 2
    ratio = np.median(fast.steps[n:]) / np.median(same.steps[n:])  # type: ignore[attr-defined]
    assert ratio == pytest.approx(1.3, rel=0.05)
