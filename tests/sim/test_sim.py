"""The flight simulator: geometry of the ground truth, rendering, terrain, sensors, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from eyesky.io.detections import read_detections, read_ground_truth
from eyesky.io.outputs import read_tum
from eyesky.records import Camera
from eyesky.sim import SCENES, Terrain, simulate_flight
from eyesky.sim.actors import PEDESTRIAN
from eyesky.sim.flight import MIN_BOX_PX, build_world, clip_box, make_ground
from eyesky.sim.render import PersonShape, Renderer

W, H = 320, 180
# the paper's scenes and the crowd; the test beds (issue 11) have their own tests
PAPER_SCENES = sorted(n for n, sp in SCENES.items() if sp.testbed is None)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sim") / "basketball"
    simulate_flight(root, "basketball", seed=0, frames=30, width=W, height=H)
    return root


def _camera(root: Path) -> Camera:
    m = yaml.safe_load((root / "flight.yaml").read_text())
    c = m["camera"]
    return Camera(c["width"], c["height"], c["fx"], c["fy"], c["cx"], c["cy"])


def _objects_3d(root: Path) -> dict[tuple[int, int], np.ndarray]:
    a = np.genfromtxt(root / "gt" / "objects_3d.csv", delimiter=",", skip_header=1, dtype=None,
                      encoding="utf-8")  # fmt: skip
    return {(int(r[0]), int(r[1])): np.array([r[3], r[4], r[5]], float) for r in a}


def test_flight_folder_is_complete(flight: Path) -> None:
    from eyesky.io.flight import load_flight

    m = yaml.safe_load((flight / "flight.yaml").read_text())
    assert m["video"] == "frames/" and m["fps"] == 30.0 and m["mount"]["mode"] == "gimbal"
    assert m["detections"] == {"path": "detections.txt", "format": "visdrone"}
    assert sorted(p.name for p in (flight / "frames").iterdir())[:2] == ["000001.jpg", "000002.jpg"]
    assert len(list((flight / "frames").glob("*.jpg"))) == 30
    for name in ("gt.txt", "objects_3d.csv", "camera.tum", "scene.json", "objects_ground.csv"):
        assert (flight / "gt" / name).is_file()
    f = load_flight(flight)
    assert f.camera.width == W and len(f.detections) > 0
    assert len(read_tum(flight / "gt" / "camera.tum")) == 30
    img = cv2.imread(str(flight / "frames" / "000001.jpg"))
    assert img.shape == (H, W, 3) and img.std() > 10


def test_footpoint_projects_to_box_bottom_centre(flight: Path) -> None:
    cam = _camera(flight)
    traj = read_tum(flight / "gt" / "camera.tum")
    gt = read_ground_truth(flight / "gt" / "gt.txt")
    pos = _objects_3d(flight)
    a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = 0.25 * np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)
    checked, offsets, du = 0, [], []
    for i in range(len(gt)):
        f, oid = int(gt.frame[i]), int(gt.id[i])
        l, t, w, h = gt.ltwh[i]
        inside = l > 1 and t > 1 and l + w < W - 2 and t + h < H - 2
        if gt.category[i] != PEDESTRIAN or gt.visibility[i] < 0.95 or not inside:
            continue
        R, o = traj.world_R_cam[f - 1], traj.world_p_cam[f - 1]
        p = pos[(f, oid)]
        uv = cam.project(((p - o) @ R)[None])[0]
        foot = cam.project((p + ring - o) @ R)
        bc = gt.bottom_centre[i]
        # the image of a vertical body leans away from the principal point (the camera looks
        # down), so its box centre drifts sideways from the feet by a fraction of its height
        assert abs(bc[0] - uv[0]) < 1.0 + 0.2 * h
        du.append(abs(bc[0] - uv[0]) / h)
        # the box bottom is the near rim of the feet, a fraction of a metre in front
        assert abs(bc[1] - foot[:, 1].max()) < 0.5
        assert -0.5 < bc[1] - uv[1] < 6.0
        offsets.append(bc[1] - uv[1])
        checked += 1
    assert checked > 20
    assert np.median(offsets) < 3.0 and np.median(du) < 0.1


def test_object_colours_inside_gt_boxes(flight: Path) -> None:
    world, (r_tex, r_render, _, _) = build_world("basketball", 0, 30, W, H, 30.0)
    ground = make_ground(world, r_tex)
    renderer = Renderer(world.camera, ground, world.sun, r_render, noise_sigma=0.0)
    k = 10
    R = world.drone.world_R_cam(world.frame_times[k : k + 1])[0]
    o = world.drone.position(world.frame_times[k : k + 1])[0]
    shapes = world.layout.shapes(k)
    out = renderer.render(R, o, shapes, r_render)
    jpeg = cv2.imread(str(flight / "frames" / f"{k + 1:06d}.jpg")).astype(float)
    gt = read_ground_truth(flight / "gt" / "gt.txt").in_frame(k + 1)
    by_id = dict(shapes)
    n = 0
    for a in world.layout.actors:
        mask = out.ids == a.id
        if mask.sum() < 8:
            continue
        row = np.flatnonzero(gt.id == a.id)
        assert len(row) == 1
        l, t, w, h = gt.ltwh[row[0]]
        vv, uu = np.nonzero(mask)
        assert uu.min() >= l - 1 and uu.max() <= l + w + 1
        assert vv.min() >= t - 1 and vv.max() <= t + h + 1
        # the written frame shows the object's own colours where it is visible
        diff = np.abs(jpeg[mask].mean(0) - out.image[mask].astype(float).mean(0))
        assert diff.max() < 30, (a.id, diff)
        if isinstance(by_id[a.id], PersonShape):
            pal = np.vstack([a.colours, [[0.55, 0.68, 0.85]]])
            px = out.image[mask].astype(float) / 255.0 + 1e-3
            cos = (
                (px @ pal.T)
                / np.linalg.norm(px, axis=1)[:, None]
                / (np.linalg.norm(pal, axis=1)[None] + 1e-6)
            )
            assert np.mean(cos.max(1) > 0.97) > 0.9
        n += 1
    assert n >= 5


@pytest.mark.parametrize("name", PAPER_SCENES)
def test_terrain_has_slope_and_raised_area(name: str) -> None:
    world, _ = build_world(name, 3, 60, W, H, 30.0)
    ter = world.layout.terrain
    (ramp,) = ter.ramps
    (pl,) = ter.plateaus
    lo, hi = SCENES[name].ramp_deg
    assert lo >= 5.0 - 1e-9 and hi <= 12.0 + 1e-9
    assert lo - 1e-9 <= ramp.slope_deg <= hi + 1e-9
    # inside the band the ground is a plane of that slope (sample away from the plateau)
    rng = np.random.default_rng(0)
    s = rng.uniform(ramp.start + ramp.blend, ramp.start + ramp.length - ramp.blend, 200)
    q = rng.uniform(-60, 60, 200)
    u = np.array([np.cos(ramp.azimuth), np.sin(ramp.azimuth)])
    xy = s[:, None] * u + q[:, None] * np.array([-u[1], u[0]])
    far = pl.sdf(xy[:, 0], xy[:, 1]) > pl.edge
    assert far.sum() > 20
    np.testing.assert_allclose(ter.slope_deg(xy[far, 0], xy[far, 1]), ramp.slope_deg, atol=1e-3)
    # a raised area with a flat top and smooth edges
    assert pl.height > 0.5
    assert pl.top(pl.cx, pl.cy)
    top = ter.height(pl.cx, pl.cy) - ramp.height(np.array(pl.cx), np.array(pl.cy))
    assert top == pytest.approx(pl.height)
    assert pl.max_edge_slope_deg < 25.0
    # flat at home, z = 0 at the take-off point
    a = np.linspace(0, 2 * np.pi, 32)
    r = ter.flat_radius * np.sqrt(np.linspace(0, 1, 32))
    assert np.all(ter.height(r * np.cos(a), r * np.sin(a)) == 0.0)
    # and the terrain is rebuilt from its description
    again = Terrain.from_dict(json.loads(json.dumps(ter.to_dict())))
    np.testing.assert_array_equal(again.height(xy[:, 0], xy[:, 1]), ter.height(xy[:, 0], xy[:, 1]))


def test_scene_json_rebuilds_terrain_and_normals(flight: Path) -> None:
    sj = json.loads((flight / "gt" / "scene.json").read_text())
    ter = Terrain.from_dict(sj["terrain"])
    pos = _objects_3d(flight)
    nrm = np.genfromtxt(flight / "gt" / "objects_ground.csv", delimiter=",", skip_header=1)
    for f, oid, nx, ny, nz, rng_m in nrm[:200]:
        p = pos[(int(f), int(oid))]
        assert p[2] == pytest.approx(float(ter.height(p[0], p[1])), abs=1e-3)
        np.testing.assert_allclose(ter.normal(p[0], p[1]), [nx, ny, nz], atol=1e-5)
        assert rng_m > 1.0
    kinds = {o["kind"] for o in sj["occluders"]}
    assert {"billboard", "building"} <= kinds


def _layout_key(name: str, seed: int) -> np.ndarray:
    world, _ = build_world(name, seed, 30, W, H, 30.0)
    return np.concatenate([a.xy.ravel() for a in world.layout.actors])


def test_same_seed_same_outputs_different_seed_different_layout(
    flight: Path, tmp_path: Path
) -> None:
    again = tmp_path / "again"
    simulate_flight(again, "basketball", seed=0, frames=30, width=W, height=H)
    for rel in ("gt/gt.txt", "gt/objects_3d.csv", "gt/camera.tum", "detections.txt",
                "telemetry.tlog", "flight.yaml", "frames/000017.jpg", "gt/scene.json"):  # fmt: skip
        assert (flight / rel).read_bytes() == (again / rel).read_bytes(), rel
    a, b = _layout_key("basketball", 0), _layout_key("basketball", 1)
    assert a.shape != b.shape or np.abs(a - b).max() > 1.0
    w0, _ = build_world("campus", 0, 30, W, H, 30.0)
    w1, _ = build_world("campus", 1, 30, W, H, 30.0)
    assert w0.layout.terrain != w1.layout.terrain
    c0 = np.array([s.box.world_p_centre for s in w0.layout.statics])
    c1 = np.array([s.box.world_p_centre for s in w1.layout.statics])
    assert np.abs(c0 - c1).max() > 1.0


def test_an_object_is_hidden_for_one_to_two_seconds_then_reappears() -> None:
    """The hider walks behind the billboard: rendered id buffers at a tiny size."""
    world, (r_tex, r_render, _, _) = build_world("grass", 0, 300, 160, 90, 30.0)
    assert 30 <= world.layout.hide["geometric_hidden_frames"] <= 60
    renderer = Renderer(world.camera, make_ground(world, r_tex), world.sun, r_render)
    hid = world.layout.hide["actor_id"]
    kh = world.layout.hide["frame_index"]
    ks = np.arange(kh - 45, kh + 46)
    Rs = world.drone.world_R_cam(world.frame_times[ks])
    Os = world.drone.position(world.frame_times[ks])
    px = []
    for j, k in enumerate(ks):
        shapes = [s for s in world.layout.shapes(int(k)) if s[0] == hid or s[0] >= 1000]
        px.append(int((renderer.render(Rs[j], Os[j], shapes, r_render).ids == hid).sum()))
    px = np.array(px)
    zero = px == 0
    edges = np.flatnonzero(np.diff(np.r_[0, zero.astype(int), 0]))
    runs = list(zip(edges[::2], edges[1::2] - edges[::2], strict=True))
    start, length = max(runs, key=lambda r: r[1])
    assert 30 <= length <= 60, runs
    assert px[:start].max() > 0 and px[start + length :].max() > 0


def test_true_ranges_populate_all_bins() -> None:
    ranges = []
    for name in PAPER_SCENES:
        world, _ = build_world(name, 0, 300, 960, 540, 30.0)
        ks = np.arange(0, 300, 15)
        Rs = world.drone.world_R_cam(world.frame_times[ks])
        Os = world.drone.position(world.frame_times[ks])
        for a in world.layout.actors:
            P = a.world_p(world.layout.terrain)[ks] + [0, 0, a.size[2] / 2]
            for j in range(len(ks)):
                c = (P[j] - Os[j]) @ Rs[j]
                uv = world.camera.project(c[None])[0]
                if c[2] > 0 and 0 <= uv[0] < 960 and 0 <= uv[1] < 540:
                    ranges.append(np.linalg.norm(P[j] - Os[j]))
        assert 15 <= len(world.layout.actors) <= (45 if name == "crowd" else 30)
    r = np.array(ranges)
    assert (r <= 10).sum() > 10 and ((r > 10) & (r <= 25)).sum() > 50 and (r > 25).sum() > 50


def test_telemetry_matches_truth_within_noise(flight: Path) -> None:
    from eyesky.io.telemetry import load_telemetry

    tel = load_telemetry(flight / "telemetry.tlog")
    world, _ = build_world("basketball", 0, 30, W, H, 30.0)
    sj = json.loads((flight / "gt" / "scene.json").read_text())
    t0 = sj["telemetry_truth"]["t0_unix"]
    # on the ground before take-off: the first baro sample is the zero and stays near it
    takeoff = sj["telemetry_truth"]["takeoff_time"]
    assert tel.baro.start < takeoff - 2.0
    pre = tel.baro.between(tel.baro.start, takeoff - 0.5)
    assert np.abs(pre.column("alt")).max() < 1.0
    # barometer vs true height
    tb = tel.baro.t - t0
    err = tel.baro.column("alt") - world.drone.position(tb)[:, 2]
    assert abs(err.mean()) < 0.5 and err.std() < 0.5
    # attitude: roll/pitch noise, yaw with a constant compass bias of 1-3 deg
    ta = tel.attitude.t - t0
    true = world.drone.attitude(ta)
    d = np.angle(np.exp(1j * (tel.attitude.values - true)))
    assert np.degrees(d[:, :2].std(0)).max() < 0.6
    bias = np.degrees(np.median(d[:, 2]))
    assert 1.0 <= abs(bias) <= 3.0
    assert bias == pytest.approx(np.degrees(sj["telemetry_truth"]["yaw_bias_rad"]), abs=0.1)
    # GPS about the home position
    assert tel.home is not None
    assert (tel.home.lat, tel.home.lon) == pytest.approx(SCENES["basketball"].home[:2], abs=1e-6)
    tg = tel.gps.t - t0
    gps = np.column_stack([tel.gps.column("east"), tel.gps.column("north"), tel.gps.column("up")])
    e = gps - world.drone.position(tg)
    assert np.abs(e[:, :2]).max() < 6.0 and np.abs(e).mean() < 3.0
    # the camera triggers mark the frames
    m = yaml.safe_load((flight / "flight.yaml").read_text())
    assert tel.camera_triggers[0] == pytest.approx(m["first_frame_time"], abs=1e-5)
    assert np.diff(tel.camera_triggers) == pytest.approx(1 / 30.0, abs=1e-5)


def test_detections_have_realistic_faults(flight: Path) -> None:
    det = read_detections(flight / "detections.txt", format="visdrone")
    gt = read_ground_truth(flight / "gt" / "gt.txt")
    assert set(np.unique(det.category)) <= {1, 4, 9}
    assert 0.5 * len(gt) < len(det) < 1.5 * len(gt)
    assert (det.score < 0.2).mean() > 0.03
    assert det.score.max() <= 0.99 and np.median(det.score) > 0.4
    # nothing is detected for boxes less than 15 % visible: count per frame as a bound
    for f, g in list(gt.by_frame().items())[:10]:
        n_vis = int((g.visibility >= 0.15).sum())
        d = det.in_frame(f)
        assert int((d.score >= 0.5).sum()) <= n_vis + 1


def test_ground_truth_boxes_clipped_to_nothing_are_not_written():
    """A person just below the image's bottom edge: 0.002 px of its box was left inside, and
    the flight's gt.txt held a box 0.00 px tall that read_ground_truth refuses (grass seed 1
    with a pure-rotation fault, frame 357).  Such a box is dropped; one inside is kept
    whole, and one over the edge is cut at it."""
    w, h = 480, 270
    assert clip_box((342.7, 268.998, 368.9, 300.0), w, h) is None
    assert clip_box((-30.0, 10.0, 0.5, 40.0), w, h) is None
    assert clip_box((10.0, 20.0, 30.0, 60.0), w, h) == (10.0, 20.0, 20.0, 40.0)
    l, t, bw, bh = clip_box((470.0, 250.0, 490.0, 290.0), w, h)
    assert (l, t) == (470.0, 250.0) and bw == pytest.approx(9.0) and bh == pytest.approx(19.0)
    assert min(bw, bh) >= MIN_BOX_PX
