"""The oracle frontend: observations made from the truth carry exactly the noise they claim."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eyesky.io.outputs import read_measurements, read_tum
from eyesky.pipeline import run_flight
from eyesky.records import FrameMeasurements
from eyesky.sim import Terrain, simulate_flight
from eyesky.sim.oracle import OracleNoise, add_oracle_observations, cell_plane


@pytest.fixture(scope="module")
def flight_and_measurements(tmp_path_factory):
    root = tmp_path_factory.mktemp("oracle")
    simulate_flight(root / "f", scene="basketball", seed=2, frames=40, width=480, height=270)
    run_flight(root / "f", root / "r")
    meas = [
        FrameMeasurements.from_json(d) for d in read_measurements(root / "r" / "measurements.jsonl")
    ]
    return root / "f", meas


def test_vo_is_the_true_motion_plus_the_stated_noise(flight_and_measurements):
    flight, meas = flight_and_measurements
    noise = OracleNoise(vo_rot=0.001, vo_trans=0.01, vo_trans_rel=0.0)
    out = add_oracle_observations(flight, meas, np.random.default_rng(0), noise)
    cams = read_tum(flight / "gt" / "camera.tum")
    T = np.tile(np.eye(4), (len(cams), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = cams.world_R_cam, cams.world_p_cam
    assert out[0].vo is None and all(m.vo is not None for m in out[1:])
    err = np.array(
        [
            (np.linalg.inv(T[m.frame - 2]) @ T[m.frame - 1])[:3, 3] - m.vo.prev_T_cur[:3, 3]
            for m in out[1:]
        ]
    )
    assert 0.005 < err.std() < 0.02  # the 1 cm it claims
    np.testing.assert_allclose(out[1].vo.covariance, np.diag([1e-6] * 3 + [1e-4] * 3))


def test_ground_observations_match_the_terrain_cells(flight_and_measurements):
    flight, meas = flight_and_measurements
    noise = OracleNoise(plane_normal=1e-6, plane_height=1e-6, ground_every=5)
    out = add_oracle_observations(flight, meas, np.random.default_rng(0), noise)
    terrain = Terrain.from_dict(json.loads((flight / "gt" / "scene.json").read_text())["terrain"])
    cams = read_tum(flight / "gt" / "camera.tum")
    seen = 0
    for m in out:
        if (m.frame - 1) % 5:
            assert m.ground == ()
            continue
        R, c = cams.world_R_cam[m.frame - 1], cams.world_p_cam[m.frame - 1]
        regions = {o.region for o in m.tracks}
        assert {g.region for g in m.ground} == regions
        for g in m.ground:
            n_w = R @ g.cam_n
            point = c - g.height * n_w  # the foot of the camera on the observed plane
            assert abs(n_w[2]) > 0.95
            # A least-squares plane of the terrain: the plane passes near the terrain there.
            seen += 1
            assert abs(point[2] - terrain.height(point[0], point[1])) < 3.0
    assert seen > 0


def test_cell_plane_of_a_flat_cell_is_level():
    n, p = cell_plane(Terrain(), 2, -3, 10.0)
    np.testing.assert_allclose(n, [0, 0, 1], atol=1e-12)
    assert p[2] == pytest.approx(0.0) and p[0] == pytest.approx(25.0)
