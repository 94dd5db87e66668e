from __future__ import annotations

import math

import numpy as np
import pytest

from eyesky.config import LocalizerConfig
from eyesky.frontend.flatground import backproject_flat
from eyesky.io.flight import camera_state
from eyesky.records import Camera, Mount


def test_backprojection_recovers_ground_points(rng):
    cam = Camera.from_hfov(960, 540, 80.0)
    mount = Mount("gimbal", 0.0, math.radians(-40), 0.0)
    state = camera_state(np.array([0.05, -0.02, 0.7]), 25.0, np.array([3.0, -4.0]), mount)
    pts = np.c_[
        rng.uniform(-30, 30, (40, 2)) + [3 + 30 * np.sin(0.7), -4 + 30 * np.cos(0.7)], np.zeros(40)
    ]
    cam_p = (pts - state.world_p_cam) @ state.world_R_cam  # world -> optical
    assert np.all(cam_p[:, 2] > 0)
    uv = cam.project(cam_p)
    world, rng_m = backproject_flat(cam, state, uv, LocalizerConfig())
    np.testing.assert_allclose(world, pts, atol=1e-6)
    np.testing.assert_allclose(rng_m, np.linalg.norm(pts - state.world_p_cam, axis=1))


def test_above_horizon_and_invalid_state_give_nan():
    cam = Camera.from_hfov(640, 480, 90.0)
    level = camera_state(np.zeros(3), 10.0, None, Mount("gimbal", 0.0, 0.0, 0.0))
    world, _ = backproject_flat(
        cam, level, np.array([[319.5, 0.0], [319.5, 479.0]]), LocalizerConfig()
    )
    assert np.isnan(world[0]).all() and np.isfinite(world[1]).all()
    assert world[1][2] == pytest.approx(0.0)
    bad = camera_state(np.array([np.nan] * 3), 10.0, None, Mount("gimbal", 0, -1.0, 0))
    assert not bad.valid
    assert np.isnan(
        backproject_flat(cam, bad, np.array([[1.0, 470.0]]), LocalizerConfig())[0]
    ).all()
