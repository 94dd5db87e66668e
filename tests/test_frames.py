"""The frame conventions of FORMATS.md, checked on cases whose answer is known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from eyesky import frames


def test_rotations_are_proper(rng):
    for _ in range(20):
        r, p, y = rng.uniform(-np.pi, np.pi, 3)
        R = frames.euler_zyx(r, p / 2, y)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(frames.euler_from_matrix(R), (r, p / 2, y), atol=1e-9)


def test_level_camera_looks_along_heading():
    # Zero mount angles: optical axis = body forward; yaw 0 = north; image x = body right = east.
    R = frames.world_R_cam(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, "gimbal")
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 1, 0], atol=1e-12)  # forward = north
    np.testing.assert_allclose(R @ [1, 0, 0], [1, 0, 0], atol=1e-12)  # image x = east
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, -1], atol=1e-12)  # image y = down


def test_yaw_east_and_pitch_down():
    # Yaw +90 deg (east), gimbal pitch -90 deg: nadir camera, image top towards east.
    R = frames.world_R_cam(0.3, -0.2, np.pi / 2, 0.0, -np.pi / 2, 0.0, "gimbal")
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R @ [0, -1, 0], [1, 0, 0], atol=1e-12)  # image up = east


def test_gimbal_ignores_vehicle_roll_pitch_but_fixed_does_not():
    g1 = frames.world_R_cam(0.2, 0.1, 0.5, 0.0, -0.7, 0.0, "gimbal")
    g2 = frames.world_R_cam(0.0, 0.0, 0.5, 0.0, -0.7, 0.0, "gimbal")
    np.testing.assert_allclose(g1, g2)
    f1 = frames.world_R_cam(0.2, 0.1, 0.5, 0.0, -0.7, 0.0, "fixed")
    assert not np.allclose(f1, g1)
    # With a level vehicle the two modes agree.
    np.testing.assert_allclose(frames.world_R_cam(0, 0, 0.5, 0, -0.7, 0, "fixed"), g2, atol=1e-12)
    with pytest.raises(ValueError):
        frames.world_R_cam(0, 0, 0, 0, 0, 0, "wobbly")


def test_geodetic_round_trip():
    home = (42.84585, -2.68855, 520.0)
    enu = np.array([[10.0, -20.0, 3.0], [0.0, 0.0, 0.0], [150.0, 80.0, -2.0]])
    geo = frames.enu_to_geodetic(enu, home)
    back = frames.geodetic_to_enu(geo[:, 0], geo[:, 1], geo[:, 2], home)
    np.testing.assert_allclose(back, enu, atol=1e-6)
    # 1e-4 deg of latitude is about 11.1 m north.
    one = frames.geodetic_to_enu([home[0] + 1e-4], [home[1]], [home[2]], home)[0]
    assert one[1] == pytest.approx(11.1, abs=0.05) and abs(one[0]) < 1e-6
