"""The test-bed scenes (issue 11): a 7° road ramp, a 2-3 m terrace step, a fast-yaw field.

Each is simulated once, small (160×90, a second or two of video), and checked for what it
was made to show, on its written ground truth: the ramp's angle and vehicles at 40-100 m on
both levels, the step's height and people on both sides of it, a yaw rate past 150°/s.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyesky.io.detections import read_ground_truth
from eyesky.io.outputs import attach_world, read_objects_3d, read_tum
from eyesky.sim import SCENES, Terrain, simulate_flight
from eyesky.sim.actors import BUS, CAR, PEDESTRIAN
from eyesky.sim.flight import build_world, make_ground
from eyesky.sim.render import GROUND_ID, Renderer

W, H = 160, 90
FRAMES = {"ramp": 30, "plateau": 30, "fastyaw": 75}  # fastyaw: past its first swing's peak
TESTBEDS = sorted(FRAMES)


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("testbeds")
    return {
        name: simulate_flight(root / name, name, seed=0, frames=n, width=W, height=H).root
        for name, n in FRAMES.items()
    }


def _truth(root: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, Terrain]:
    """Per gt row: category (N,), world ground point (N, 3), true range [m] (N,); the terrain."""
    gt = attach_world(
        read_ground_truth(root / "gt" / "gt.txt"), read_objects_3d(root / "gt" / "objects_3d.csv")
    )
    cam = read_tum(root / "gt" / "camera.tum")
    rng_m = np.linalg.norm(gt.world - cam.world_p_cam[gt.frame - 1], axis=1)
    sj = json.loads((root / "gt" / "scene.json").read_text())
    return gt.category, gt.world, rng_m, Terrain.from_dict(sj["terrain"])


def test_testbeds_are_scenes_and_the_paper_scenes_are_not() -> None:
    assert set(TESTBEDS) <= set(SCENES)
    for name, sp in SCENES.items():
        assert (sp.testbed is not None) == (name in TESTBEDS), name


@pytest.mark.parametrize("name", TESTBEDS)
def test_ground_truth_sits_on_the_true_terrain(flights: dict[str, Path], name: str) -> None:
    root = flights[name]
    cat, world, rng_m, ter = _truth(root)
    assert len(world) > 50
    np.testing.assert_allclose(world[:, 2], ter.height(world[:, 0], world[:, 1]), atol=1e-3)
    assert len(read_tum(root / "gt" / "camera.tum")) == FRAMES[name]
    sj = json.loads((root / "gt" / "scene.json").read_text())
    assert sj["scene"]["testbed"]["kind"] == SCENES[name].testbed.kind  # type: ignore[union-attr]
    # home is flat at z = 0: the take-off ground the level / raised split is measured from
    a = np.linspace(0, 2 * np.pi, 16)
    assert np.all(ter.height(ter.flat_radius * np.cos(a), ter.flat_radius * np.sin(a)) == 0.0)


def test_paper_scene_json_has_no_testbed_key(tmp_path: Path) -> None:
    simulate_flight(tmp_path / "g", "grass", seed=0, frames=2, width=64, height=36)
    assert "testbed" not in json.loads((tmp_path / "g" / "gt" / "scene.json").read_text())["scene"]


def test_ramp_is_seven_degrees_with_vehicles_on_both_levels(flights: dict[str, Path]) -> None:
    cat, world, rng_m, ter = _truth(flights["ramp"])
    (ramp,) = ter.ramps
    assert ter.plateaus == ()
    assert ramp.slope_deg == pytest.approx(7.0, abs=1e-9) and ramp.grade > 0  # uphill
    assert 60.0 <= ramp.length <= 80.0
    # inside the band the true ground normal is 7° off vertical
    u = np.array([np.cos(ramp.azimuth), np.sin(ramp.azimuth)])
    s = np.linspace(ramp.start + ramp.blend, ramp.start + ramp.length - ramp.blend, 20)
    xy = s[:, None] * u
    np.testing.assert_allclose(ter.slope_deg(xy[:, 0], xy[:, 1]), 7.0, atol=1e-3)
    vehicles = np.isin(cat, [CAR, BUS]) & (rng_m >= 40.0) & (rng_m <= 100.0)
    level = np.abs(world[:, 2]) <= 0.3
    assert (vehicles & level).sum() > 30 and (vehicles & ~level).sum() > 30
    assert world[vehicles, 2].max() > 3.0  # well up the ramp
    assert np.median(rng_m[np.isin(cat, [CAR, BUS])]) > 40.0


def test_plateau_step_is_two_to_three_metres_with_people_on_both_levels(
    flights: dict[str, Path],
) -> None:
    cat, world, rng_m, ter = _truth(flights["plateau"])
    (pl,) = ter.plateaus
    (ramp,) = ter.ramps
    assert 2.0 <= pl.height <= 3.0
    assert pl.max_edge_slope_deg > 40.0  # a step, not a hill
    assert 2.0 <= ramp.grade * ramp.length <= 3.0  # the ramp up to the upper level
    # the step: full height on the top, the plaza's level just beyond the edge
    c, s_ = np.cos(pl.yaw), np.sin(pl.yaw)
    top = ter.height(pl.cx, pl.cy)
    out = ter.height(pl.cx + c * (pl.hx + pl.edge), pl.cy + s_ * (pl.hx + pl.edge))
    assert top - out == pytest.approx(pl.height, abs=1e-6)
    people = cat == PEDESTRIAN
    on_top = people & pl.top(world[:, 0], world[:, 1])
    lower = people & (np.abs(world[:, 2]) <= 0.3)
    assert on_top.sum() > 20 and lower.sum() > 20
    np.testing.assert_allclose(world[on_top, 2], pl.height, atol=1e-3)  # 4 decimals
    # nobody stands on the step's edge: they turn back at it
    sdf = pl.sdf(world[people, 0], world[people, 1])
    assert np.all(np.abs(sdf) > pl.edge / 2)
    assert 8.0 < np.median(rng_m) < 30.0  # seen from 12 m


def test_fastyaw_reaches_150_deg_per_second_over_flat_ground(flights: dict[str, Path]) -> None:
    root = flights["fastyaw"]
    cat, world, rng_m, ter = _truth(root)
    assert ter.ramps == () and ter.plateaus == ()
    assert np.all(world[:, 2] == 0.0) and np.all(cat == PEDESTRIAN)
    cam = read_tum(root / "gt" / "camera.tum")
    assert np.median(cam.world_p_cam[:, 2]) == pytest.approx(8.0, abs=0.6)
    R = Rotation.from_matrix(cam.world_R_cam)
    step = (R[:-1].inv() * R[1:]).magnitude()  # [rad] frame to frame
    rate = np.degrees(step / np.diff(cam.t))
    assert rate.max() >= 150.0
    # and it yaws: the camera's viewing direction turns about the vertical
    fwd = cam.world_R_cam[:, :2, 2]
    heading = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
    assert np.degrees(np.ptp(heading)) > 45.0


@pytest.mark.parametrize("name", ["plateau", "ramp"])
def test_rendered_ground_is_the_terrain_and_its_first_hit(name: str) -> None:
    """Every ground pixel's depth lands on the true terrain, and no ray passes below the
    ground before it (the terrace's crest hides what is behind it)."""
    world, (r_tex, r_render, _, _) = build_world(name, 0, 30, 320, 180, 30.0)
    ren = Renderer(world.camera, make_ground(world, r_tex), world.sun, r_render, first_hit=True)
    ter = world.layout.terrain
    cam = world.camera
    checked = 0
    for k in (0, 29):
        R = world.drone.world_R_cam(world.frame_times[k : k + 1])[0]
        o = world.drone.position(world.frame_times[k : k + 1])[0]
        out = ren.render(R, o, [], r_render)
        v, u = np.nonzero(out.ids == GROUND_ID)
        d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(len(u))], 1) @ R.T
        P = o + out.depth[v, u][:, None] * d
        res = P[:, 2] - ter.height(P[:, 0], P[:, 1])
        assert np.abs(res).max() < 0.05 and np.median(np.abs(res)) < 0.005
        pick = np.random.default_rng(k).choice(len(u), 300, replace=False)
        s = np.linspace(0.02, 0.995, 400)
        for i in pick:
            q = o + np.outer(s * out.depth[v[i], u[i]], d[i])
            assert np.all(q[:, 2] - ter.height(q[:, 0], q[:, 1]) > -0.03), (k, u[i], v[i])
        checked += len(pick)
    assert checked == 600
