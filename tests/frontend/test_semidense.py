"""Semi-dense ground depth over the whole image: a known slope from a rendered pair, the
object boxes masked out, and a simulated flat field that stays flat."""

from __future__ import annotations

import math

import numpy as np

from eyesky.frontend.config import DepthConfig, GroundConfig, SemiDenseConfig
from eyesky.frontend.depth import patch_depths
from eyesky.frontend.ground import GroundEstimator, region_cell
from eyesky.records import Boxes
from eyesky.sim.flight import build_world, make_ground
from eyesky.sim.render import Renderer
from tests.frontend.test_ground import CAM, N_WORLD, P0, _camera_pose, _render


def _sd(**kw: object) -> SemiDenseConfig:
    return SemiDenseConfig(enabled=True, **kw)  # type: ignore[arg-type]


def test_semidense_recovers_a_known_slope_from_a_rendered_pair():
    """Two views 1.2 m apart at 10 m over an 8° slope, no boxes at all (the per-box patches
    see nothing): the semi-dense grid alone gives the plane, normal ≤ 1.5°, height ≤ 0.2 m."""
    T0 = _camera_pose(30.0, 8.0, 10.0)
    T1 = _camera_pose(30.2, 9.2, 10.05)
    sd = _sd(every=1, offsets=(1,), grid=(12, 16), observe_all=True)
    cfg = GroundConfig(
        cell_m=100.0, min_points=20, depth=DepthConfig(min_measurements=1), semidense=sd
    )
    ge = GroundEstimator(CAM, cfg)
    assert ge.observe(_render(T0), T0, Boxes.empty())[0] == ()
    obs, _ = ge.observe(_render(T1), T1, Boxes.empty())
    assert len(obs) == 1
    g = obs[0]
    cam_n_true = T1[:3, :3].T @ N_WORLD
    err_deg = math.degrees(math.acos(min(1.0, float(g.cam_n @ cam_n_true))))
    assert err_deg <= 1.5
    assert abs(g.height - float(N_WORLD @ (T1[:3, 3] - P0))) <= 0.2
    assert np.all(np.linalg.eigvalsh(g.covariance) > 0)
    # Not the flat guess: the 8° slope is seen.
    assert math.degrees(math.acos(float(g.cam_n @ (T1[:3, :3].T @ [0, 0, 1.0])))) > 6.0
    # Without the semi-dense grid and without boxes there is nothing to fit.
    plain = GroundEstimator(CAM, GroundConfig(cell_m=100.0, min_points=20))
    plain.observe(_render(T0), T0, Boxes.empty())
    assert plain.observe(_render(T1), T1, Boxes.empty())[0] == ()


def test_the_band_bounds_contain_the_true_depth_and_search_within_them():
    """Each grid pixel's search segment brackets where its ray meets the ground, and the
    depths found lie inside it, close to the truth."""
    T0 = _camera_pose(30.0, 8.0, 10.0)
    T1 = _camera_pose(30.2, 9.2, 10.05)
    ge = GroundEstimator(CAM, GroundConfig(semidense=_sd(grid=(8, 10), height_band_m=6.0)))
    uv, lo, hi = ge.semidense_pixels(T1, Boxes.empty())
    assert len(uv) == 80 and np.all(lo < hi)
    d = CAM.rays(uv) @ T1[:3, :3].T
    t_true = -(N_WORLD @ (T1[:3, 3] - P0)) / (d @ N_WORLD)
    assert np.all((1.0 / t_true > lo) & (1.0 / t_true < hi))
    others = [(_render(T0), np.linalg.inv(T0) @ T1)]
    res = patch_depths(
        _render(T1),
        others,
        CAM,
        uv,
        None,
        DepthConfig(min_measurements=1, converge_ratio=10.0),
        (lo, hi),
    )
    rays = CAM.rays(uv)
    t = res.depth / rays[:, 2]
    ok = np.isfinite(t)
    assert ok.sum() >= 50
    assert np.all((1.0 / t[ok] >= lo[ok] - 1e-12) & (1.0 / t[ok] <= hi[ok] + 1e-12))
    assert np.median(np.abs(t[ok] - t_true[ok]) / t_true[ok]) < 0.01


def test_object_boxes_are_masked_out_of_the_grid():
    """No grid pixel lies in a box grown by ``box_margin``; the grid elsewhere stays."""
    T1 = _camera_pose(30.2, 9.2, 10.05)
    boxes = Boxes.from_arrays(frame=[1, 1], ltwh=[[100, 200, 120, 100], [400, 300, 80, 120]])
    ge = GroundEstimator(CAM, GroundConfig(semidense=_sd(grid=(20, 30), box_margin=0.25)))
    all_uv, _, _ = ge.semidense_pixels(T1, Boxes.empty())
    uv, _, _ = ge.semidense_pixels(T1, boxes)
    for l, t, w, h in boxes.ltwh:
        gx, gy = 0.25 * w, 0.25 * h
        inside = (
            (uv[:, 0] >= l - gx)
            & (uv[:, 0] <= l + w + gx)
            & (uv[:, 1] >= t - gy)
            & (uv[:, 1] <= t + h + gy)
        )
        assert not inside.any()
        near = (
            (all_uv[:, 0] >= l - gx)
            & (all_uv[:, 0] <= l + w + gx)
            & (all_uv[:, 1] >= t - gy)
            & (all_uv[:, 1] <= t + h + gy)
        )
        assert near.sum() > 10  # the mask did remove pixels there
    assert len(uv) > 0.7 * len(all_uv)


def test_a_simulated_flat_field_stays_flat():
    """The simulator's flat meadow (fastyaw's, rendered without people), true poses, 61
    frames: every cell's plane passes within 0.5 m of the true ground over its cell."""
    frames = 61
    world, (r_tex, r_render, _, _) = build_world("fastyaw", 0, frames, 320, 180, 30.0)
    ren = Renderer(world.camera, make_ground(world, r_tex), world.sun, r_render)
    assert world.layout.terrain.ramps == () and world.layout.terrain.plateaus == ()
    sd = _sd(every=10, offsets=(10, 20, 30), observe_all=True)
    cfg = GroundConfig(semidense=sd)
    ge = GroundEstimator(world.camera, cfg)
    t = world.frame_times
    Rs, Os = world.drone.world_R_cam(t), world.drone.position(t)
    checked = 0
    cells: set[int] = set()
    for k in range(frames):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rs[k], Os[k]
        out = ren.render(Rs[k], Os[k], [], r_render)
        obs, _ = ge.observe(out.image, T, Boxes.empty())
        for g in obs:
            world_n = Rs[k] @ g.cam_n
            ix, iy = region_cell(g.region)
            cm = cfg.cell_m
            corners = np.array(
                [
                    [ix * cm, iy * cm],
                    [ix * cm + cm, iy * cm],
                    [ix * cm, iy * cm + cm],
                    [ix * cm + cm, iy * cm + cm],
                ]
            )
            # The plane n·(p − c) = −h through the camera c: its height at each corner.
            c = Os[k]
            z = c[2] - (g.height + world_n[:2] @ (corners - c[:2]).T) / world_n[2]
            assert np.abs(z).max() <= 0.5, (k, g.region, z)
            checked += 1
            cells.add(g.region)
    assert checked >= 4, (checked, cells)


def test_cells_short_of_points_are_fitted_with_their_neighbours():
    """6 m cells over the rendered 8° slope hold 12-20 semi-dense points each, short of the
    30 a plane needs: alone no cell gets a plane; with ``neighbours: 1`` (a 3-cell local
    plane) every cell with points does, each within 1° of the slope."""
    T0 = _camera_pose(30.0, 8.0, 10.0)
    T1 = _camera_pose(30.2, 9.2, 10.05)

    def planes(neighbours: int):
        sd = _sd(
            every=1, offsets=(1,), grid=(12, 16), observe_all=True, min_points=30,
            neighbours=neighbours,
        )  # fmt: skip
        cfg = GroundConfig(
            cell_m=6.0, min_points=20, depth=DepthConfig(min_measurements=1), semidense=sd
        )
        ge = GroundEstimator(CAM, cfg)
        ge.observe(_render(T0), T0, Boxes.empty())
        return ge.observe(_render(T1), T1, Boxes.empty())[0], ge

    alone, ge = planes(0)
    assert alone == () and max(sum(len(p) for _, p in v) for v in ge._sd_points.values()) < 30
    together, ge = planes(1)
    assert len(together) >= 10 and {g.region for g in together} <= set(ge._sd_points)
    cam_n_true = T1[:3, :3].T @ N_WORLD
    for g in together:
        assert math.degrees(math.acos(min(1.0, float(g.cam_n @ cam_n_true)))) <= 1.0
