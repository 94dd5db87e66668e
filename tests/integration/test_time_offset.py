"""Frames and log share one clock: a noise-free log read at the frames' times gives the true
camera, and reading it a little earlier or later does not (issue 14, "the +-1 s clock").

The simulator's flight is drawn, its log written without noise (no barometer drift, no GPS
error, no attitude noise or yaw bias), and the log read back through the same path a run
takes (``load_telemetry`` -> ``frame_telemetry`` -> ``FrameTelemetry.state``) at the
manifest's ``first_frame_time``, and at that time shifted.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eyesky.io.flight import Flight, Manifest, MountSpec, frame_telemetry
from eyesky.io.telemetry import load_telemetry
from eyesky.records import Boxes
from eyesky.sim.flight import T0_UNIX, build_world
from eyesky.sim.sensors import TelemetryNoise, write_telemetry

FRAMES, FPS = 240, 30.0
NO_NOISE = TelemetryNoise(
    baro_white_m=0.0,
    baro_drift_m_per_min=0.0,
    att_white_rad=0.0,
    yaw_bias_rad=(0.0, 0.0),
    gps_h_m=0.0,
    gps_v_m=0.0,
    gps_vel_mps=0.0,
)


@pytest.fixture(scope="module")
def noise_free(tmp_path_factory: pytest.TempPathFactory):
    world, (_, _, r_tel, _) = build_world("grass", 0, FRAMES, 320, 180, FPS)
    root = tmp_path_factory.mktemp("time_offset")
    p_ref = 1013.25
    write_telemetry(
        root / "telemetry.tlog",
        world.drone,
        T0_UNIX,
        world.frame_times,
        world.scene.home,
        p_ref,
        r_tel,
        NO_NOISE,
    )
    # as simulate_flight writes it: the log time of frame 1
    first_frame_time = T0_UNIX + float(world.frame_times[0])
    telemetry = load_telemetry(root / "telemetry.tlog", baro_reference=p_ref)
    return world, root, telemetry, first_frame_time


def _camera_error(noise_free, shift_s: float) -> tuple[float, float]:
    """Max position error [m] and max attitude error [rad] over the frames, log read with
    ``first_frame_time + shift_s``."""
    world, root, telemetry, first = noise_free
    mount = world.drone.mount
    manifest = Manifest(
        "frames/",
        "telemetry.tlog",
        first + shift_s,
        fps=FPS,
        mount=MountSpec("gimbal", *np.degrees(mount)),
    )
    flight = Flight(Path(root), manifest, world.camera, telemetry, Boxes.empty())
    tel = frame_telemetry(flight, FRAMES, FPS)
    est = np.array([tel.state(i).world_p_cam for i in range(FRAMES)])
    truth = world.drone.position(world.frame_times)
    att = world.drone.attitude(world.frame_times)
    d_att = np.angle(np.exp(1j * (tel.attitude - att)))
    return float(np.max(np.linalg.norm(est - truth, axis=1))), float(np.max(np.abs(d_att)))


def test_noise_free_log_gives_the_true_camera_at_the_logged_offset(noise_free) -> None:
    pos, att = _camera_error(noise_free, 0.0)
    # linear interpolation of 5 Hz GPS and 25 Hz baro over a smooth path: millimetres
    assert pos < 0.01, pos
    assert att < np.radians(0.05), np.degrees(att)


def test_the_camera_error_is_lowest_at_the_logged_offset(noise_free) -> None:
    shifts = (-1.0, -0.5, -0.1, 0.0, 0.1, 0.5, 1.0)
    errors = [_camera_error(noise_free, s)[0] for s in shifts]
    assert int(np.argmin(errors)) == shifts.index(0.0), dict(zip(shifts, errors, strict=True))
    # a tenth of a second off is already centimetres to decimetres at drone speeds
    assert min(errors[2], errors[4]) > 5 * errors[3]
