"""The frontend stage (``eyesky.frontend.stage.Frontend``): a copy that only measures, fed
the tracking one's updates, and the checks it makes on the VO."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from eyesky.config import PipelineConfig
from eyesky.frontend.stage import SCALE_CHECK_FRAMES, Frontend
from eyesky.io.flight import frame_telemetry, load_flight
from eyesky.io.outputs import clean_json
from eyesky.io.video import open_frames
from eyesky.records import Boxes, FrameMeasurements, VelocityFix
from eyesky.sim import simulate_flight

FRAMES = 60


@pytest.fixture(scope="module")
def grass(tmp_path_factory):
    root = tmp_path_factory.mktemp("stage")
    simulate_flight(root / "grass", scene="grass", seed=3, frames=70, width=480, height=270)
    return root / "grass"


def _record(m: FrameMeasurements) -> str:
    """``measurements.jsonl``'s line for the frame, every number to the bit."""
    return json.dumps(clean_json(m.to_json()), default=repr)


def test_a_copy_fed_updates_measures_as_the_frontend_that_tracks(grass, rng):
    """What ``eyesky run --workers 2`` relies on: the run's frontend never sees an image, yet
    measures each frame (regions by ray casting onto the fitted planes), counts lost frames
    and reports the frames' faults as the frontend in the worker does at that frame."""
    flight = load_flight(grass)
    frames = open_frames(flight.root / flight.manifest.video, fps=flight.manifest.fps)
    tel = frame_telemetry(flight, len(frames), frames.fps)
    cfg = PipelineConfig().frontend
    tracking, copy = Frontend(flight.camera, cfg, tel), Frontend(flight.camera, cfg, tel)
    dets = flight.detections.by_frame()
    planes_seen = 0
    for k in range(1, len(frames) + 1):
        image = frames.read(k)
        boxes = dets.get(k, Boxes.empty())
        ctx = tracking.ground(tracking.track(k, image), image, boxes)
        copy.apply(tracking.update())
        # boxes anywhere in the image, not only the detections the planes were fitted under
        ltwh = np.c_[rng.uniform(0, 440, (40, 2)), rng.uniform(8, 40, (40, 2))]
        probe = Boxes.from_arrays(frame=np.full(40, k), ltwh=ltwh)
        for b in (boxes, probe):
            assert _record(copy.measure(ctx, b)) == _record(tracking.measure(ctx, b))
            assert np.array_equal(copy.regions(ctx.vo_pose, b), tracking.regions(ctx.vo_pose, b))
        assert copy.lost == tracking.lost and copy.faults() == tracking.faults()
        assert tracking.ground_estimator is not None and copy.ground_estimator is not None
        planes = dict(tracking.ground_estimator.world_planes)
        assert planes.keys() == copy.ground_estimator.world_planes.keys()
        planes_seen = len(planes)
    assert planes_seen >= 1  # the planes were there to be cast onto (measured: 2)
    # an update holds only what changed: nothing when nothing was tracked
    empty = tracking.update()
    assert empty.planes == {} and all(f == () for f in empty.flags.values())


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


def test_a_stalled_cameras_copies_measure_nothing(grass):
    """Frames 30-39 repeat frame 29's image (a camera stall; the drone flies on).  The VO
    passes over the copies and tracks the first new image against frame 29, on a motion
    prior over the whole stall, so it is not lost; that step spans the stall, so it is not
    given as a step between frames.  The copies add nothing to the ground's window, and
    their tracks' boxes are not footpoints."""
    flight = load_flight(grass)
    frames = open_frames(flight.root / flight.manifest.video, fps=flight.manifest.fps)
    tel = frame_telemetry(flight, len(frames), frames.fps)
    fe = Frontend(flight.camera, PipelineConfig().frontend, tel)
    dets = flight.detections.by_frame()
    stall = range(30, 40)
    ctxs, window = {}, {}
    for k in range(1, len(frames) + 1):
        image = frames.read(29 if k in stall else k)
        boxes = dets.get(k, Boxes.empty())
        ctx = fe.ground(fe.track(k, image), image, boxes)
        ctxs[k] = ctx
        assert fe.ground_estimator is not None
        window[k] = len(fe.ground_estimator._frames)
        m = fe.measure(ctx, boxes)
        assert all(o.interpolated == (k in stall) for o in m.tracks)
    assert all(ctxs[k].frozen == (k in stall) for k in ctxs)
    assert ctxs[29].vo is not None and fe.lost == 0
    for k in (*stall, 40):
        assert ctxs[k].vo is None  # no step between the stall's frames is known
    assert all(ctxs[k].vo_pose is not None for k in range(40, 71))  # never lost
    assert all(ctxs[k].vo is not None for k in range(41, 71))
    assert window[39] == window[29]  # the copies never entered the ground's window
    assert len(dets.get(35, Boxes.empty())) > 0  # there were boxes to keep out
    assert fe.faults()[0].kind == "frozen"
