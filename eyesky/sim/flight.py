"""``simulate_flight``: one complete flight folder (FORMATS.md) with its ground truth.

Writes ``flight.yaml``, ``frames/000001.jpg …``, ``telemetry.tlog``, ``detections.txt``
and ``gt/``: ``gt.txt``, ``objects_3d.csv``, ``camera.tum`` (true world_T_cam at video
time), ``scene.json`` (terrain parameters — :meth:`eyesky.sim.terrain.Terrain.from_dict`
rebuilds ``height``/``normal`` — occluders, objects, sensor truths) and
``objects_ground.csv`` (``frame,id,nx,ny,nz,range_m``: the true ground normal under each
ground-truth object and its distance to the camera centre).  With ``faults``
(:mod:`eyesky.sim.faults`) the flight has those sensor faults, and ``gt/faults.json`` their
windows; without, no ``faults.json`` is written and every byte is the clean flight's.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from eyesky.records import Boxes, Camera, Trajectory
from eyesky.sim.actors import PEDESTRIAN, Layout, make_layout
from eyesky.sim.drone import DronePath, make_drone_path
from eyesky.sim.faults import (
    Fault,
    FrameFaults,
    TelemetryFaults,
    apply_to_detections,
    clock_offset,
    faults_json,
    hover_and_yaw,
    textureless_ground,
)
from eyesky.sim.render import BoxShape, GroundModel, PersonShape, Renderer
from eyesky.sim.scenes import SceneParams, get_scene
from eyesky.sim.sensors import simulate_detections, write_telemetry
from eyesky.sim.texture import detail_tile, make_ground_texture

logger = logging.getLogger(__name__)
Array = NDArray[np.float64]

T0_UNIX = 1.7e9
JPEG_QUALITY = 90
MAX_TEXTURE_PX = 6000


@dataclass(frozen=True)
class SimulatedFlight:
    """What :func:`simulate_flight` wrote.  Paths are absolute; ``timings`` [s] per stage."""

    root: Path
    manifest: Path
    frames_dir: Path
    telemetry: Path
    detections: Path
    gt_dir: Path
    scene: str
    seed: int
    frames: int
    width: int
    height: int
    fps: float
    first_frame_time: float
    n_objects: int
    n_gt_boxes: int
    n_detections: int
    timings: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class _World:
    """Everything drawn before rendering (shared by the tests)."""

    scene: SceneParams
    camera: Camera
    drone: DronePath
    frame_times: Array
    layout: Layout
    sun: Array


def sun_vector(scene: SceneParams) -> Array:
    """Unit ENU vector towards the sun (azimuth clockwise from north, elevation)."""
    az, el = np.radians(scene.sun_azimuth_deg), np.radians(scene.sun_elevation_deg)
    return np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])


def build_world(
    scene: str | SceneParams,
    seed: int,
    frames: int,
    width: int,
    height: int,
    fps: float,
    faults: Sequence[Fault] = (),
) -> tuple[_World, list[np.random.Generator]]:
    """Draw the drone path and the layout; returns the world and the remaining rng streams.

    ``faults``: a ``pure_rotation`` among them changes the drone's motion before the layout
    is placed around it (:func:`eyesky.sim.faults.hover_and_yaw`)."""
    sp = get_scene(scene) if isinstance(scene, str) else scene
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    if width < 16 or height < 16:
        raise ValueError(f"image size must be at least 16×16, got {width}×{height}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    r_path, r_layout, r_tex, r_render, r_tel, r_det = np.random.default_rng(seed).spawn(6)
    camera = Camera.from_hfov(width, height, sp.hfov_deg)
    drone = hover_and_yaw(make_drone_path(sp, frames, fps, r_path), faults)
    frame_times = drone.t_video + np.arange(frames) / fps
    layout = make_layout(sp, drone, camera, frame_times, r_layout)
    return _World(sp, camera, drone, frame_times, layout, sun_vector(sp)), [
        r_tex,
        r_render,
        r_tel,
        r_det,
    ]


def make_ground(world: _World, rng: np.random.Generator) -> GroundModel:
    """Height grid and texture over the layout's extent."""
    sp, lay = world.scene, world.layout
    x0, y0, x1, y1 = lay.extent
    # texel size follows the pixel footprint: smaller images get a coarser texture
    res = sp.texture_res_m * max(1.0, 960.0 / world.camera.width)
    res = max(res, max(x1 - x0, y1 - y0) / MAX_TEXTURE_PX)
    nx, ny = int(np.ceil((x1 - x0) / res)) + 1, int(np.ceil((y1 - y0) / res)) + 1
    gres = 0.25
    gx0, gy0 = x0 - 20.0, y0 - 20.0
    gnx, gny = int((x1 - x0 + 40) / gres) + 1, int((y1 - y0 + 40) / gres) + 1
    grid = lay.terrain.grid(gx0, gy0, gres, gnx, gny)
    tex = make_ground_texture(
        sp.style, lay.terrain, x0, y0, res, (ny, nx), lay.features, world.sun, rng
    )
    return GroundModel(grid, gx0, gy0, gres, tex, x0, y0, res, detail_tile(rng), 0.012)


#: a ground-truth box clipped to the image narrower or shorter than this is not written [px]
MIN_BOX_PX = 1.0


def clip_box(
    box: tuple[float, float, float, float], width: int, height: int
) -> tuple[float, float, float, float] | None:
    """An image box (l, t, r, b) [px] clipped to the ``width`` x ``height`` image as (l, t, w,
    h), or None where less than :data:`MIN_BOX_PX` of it is left in either direction (an
    object just past the image's edge: written, it was a box 0.00 px tall that the
    ground-truth reader rightly refuses)."""
    l, t, r, b = box
    cl, ct = max(l, 0.0), max(t, 0.0)
    cr, cb = min(r, width - 1.0), min(b, height - 1.0)
    if cr - cl < MIN_BOX_PX or cb - ct < MIN_BOX_PX:
        return None
    return cl, ct, cr - cl, cb - ct


def project_shape(
    shape: BoxShape | PersonShape, world_R_cam: Array, world_p_cam: Array, camera: Camera
) -> Array | None:
    """Unclipped image box (l, t, r, b) [px] of a shape, None when behind the camera."""
    cam_p = (shape.hull() - world_p_cam) @ world_R_cam
    if np.any(cam_p[:, 2] <= 0.05):
        return None
    uv = camera.project(cam_p)
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])


def simulate_flight(
    out_dir: str | Path,
    scene: str | SceneParams = "campus",
    seed: int = 0,
    frames: int = 300,
    width: int = 960,
    height: int = 540,
    fps: float = 30.0,
    progress: Callable[[int, int], None] | None = None,
    faults: Sequence[Fault] = (),
) -> SimulatedFlight:
    """Simulate one flight of ``scene`` (a built-in name or its parameters) into ``out_dir``
    (created; existing files replaced).

    Deterministic for a given (scene, seed, frames, width, height, fps, faults).
    ``progress``: called as ``progress(n_done, n_total)`` after each rendered frame.
    ``faults``: sensor faults on the same flight (:mod:`eyesky.sim.faults`).
    """
    timings: dict[str, float] = {}
    tic = time.perf_counter()
    faults = tuple(faults)
    world, (r_tex, r_render, r_tel, r_det) = build_world(
        scene, seed, frames, width, height, fps, faults
    )
    sp, camera, drone, lay = world.scene, world.camera, world.drone, world.layout
    timings["layout"] = time.perf_counter() - tic

    tic = time.perf_counter()
    ground = make_ground(world, r_tex)
    # only the test beds have terrace steps a ray can pass over (the paper scenes keep bytes)
    renderer = Renderer(camera, ground, world.sun, r_render, first_hit=sp.testbed is not None)
    frame_faults = FrameFaults(faults, frames, fps, width)
    bare_ground = (
        textureless_ground(ground) if any(f.kind == "textureless" for f in faults) else None
    )
    timings["texture"] = time.perf_counter() - tic

    root = Path(out_dir).resolve()
    frames_dir = root / "frames"
    gt_dir = root / "gt"
    frames_dir.mkdir(parents=True, exist_ok=True)
    gt_dir.mkdir(parents=True, exist_ok=True)
    for old in frames_dir.glob("*.jpg"):
        old.unlink()

    Rs = drone.world_R_cam(world.frame_times)
    Os = drone.position(world.frame_times)
    persistent = _persistent_fp_points(world, r_det)
    t_render = t_write = t_gt = 0.0
    gt_rows: list[tuple[int, int, float, float, float, float, int, float]] = []
    gt_world: list[Array] = []
    ground_rows: list[str] = []
    pfp: list[tuple[int, Array]] = []
    actor_p = {a.id: a.world_p(lay.terrain) for a in lay.actors}
    image: NDArray[np.uint8] | None = None
    for k in range(frames):
        t1 = time.perf_counter()
        shapes = lay.shapes(k)
        bare = bare_ground is not None and frame_faults.textureless(k)
        renderer.ground = bare_ground if bare and bare_ground is not None else ground
        out = renderer.render(Rs[k], Os[k], shapes, r_render)
        t2 = time.perf_counter()
        if image is None or not frame_faults.frozen(k):  # a dropped frame repeats the last
            image = frame_faults.apply(k, out.image)
        cv2.imwrite(
            str(frames_dir / f"{k + 1:06d}.jpg"),
            image,
            [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY],
        )
        t3 = time.perf_counter()
        counts = np.bincount(out.ids[out.ids > 0].ravel(), minlength=1)
        by_id = dict(shapes)
        for a in lay.actors:
            vis_px = int(counts[a.id]) if a.id < len(counts) else 0
            if vis_px == 0:
                continue
            box = project_shape(by_id[a.id], Rs[k], Os[k], camera)
            if box is None:
                continue
            clipped = clip_box(box, width, height)
            if clipped is None:
                continue
            l, t, r, b = box
            cl, ct, cw, ch = clipped
            cr, cb = cl + cw, ct + ch
            frac = (cr - cl) * (cb - ct) / max((r - l) * (b - t), 1e-9)
            full = out.full_px.get(a.id, 0) / max(frac, 1e-9)
            vis = float(np.clip(vis_px / max(full, 1.0), 0.0, 1.0))
            gt_rows.append((k + 1, a.id, cl, ct, cr - cl, cb - ct, a.category, vis))
            p = actor_p[a.id][k]
            gt_world.append(p)
            n = lay.terrain.normal(p[0], p[1])
            rng_m = float(np.linalg.norm(_centre(by_id[a.id], a.size) - Os[k]))
            ground_rows.append(f"{k + 1},{a.id},{n[0]:.6f},{n[1]:.6f},{n[2]:.6f},{rng_m:.3f}\n")
        for _, wp in persistent:
            box = _fp_box(wp, Rs[k], Os[k], camera, out.depth, out.ids)
            if box is not None:
                pfp.append((k + 1, box))
        t4 = time.perf_counter()
        t_render += t2 - t1
        t_write += t3 - t2
        t_gt += t4 - t3
        if progress is not None:
            progress(k + 1, frames)
    timings["render"] = t_render
    timings["jpeg"] = t_write
    timings["ground_truth"] = t_gt

    tic = time.perf_counter()
    from eyesky.io.detections import write_detections, write_ground_truth
    from eyesky.io.outputs import write_objects_3d, write_tum

    g = np.array(gt_rows, float).reshape(-1, 8)
    gt = Boxes.from_arrays(
        frame=g[:, 0],
        id=g[:, 1],
        ltwh=g[:, 2:6],
        category=g[:, 6],
        visibility=g[:, 7],
        world=np.array(gt_world).reshape(-1, 3),
    )
    write_ground_truth(gt_dir / "gt.txt", gt)
    write_objects_3d(gt_dir / "objects_3d.csv", gt)
    with open(gt_dir / "objects_ground.csv", "w", encoding="utf-8") as f:
        f.write("frame,id,nx,ny,nz,range_m\n")
        f.writelines(ground_rows)
    video_t = np.arange(frames) / fps
    write_tum(gt_dir / "camera.tum", Trajectory.from_matrices(video_t, Rs, Os))
    dets = simulate_detections(gt, camera, pfp, r_det, frames)
    dets = apply_to_detections(dets, faults, frames, fps, camera, seed)
    write_detections(root / "detections.txt", dets, format="visdrone")
    timings["detections"] = time.perf_counter() - tic

    tic = time.perf_counter()
    t0_unix = T0_UNIX + seed
    p_ref = float(
        1013.25 * (1 - sp.home[2] / 44330.77) ** (1 / 0.190263)
        + r_tel.uniform(*sp.ground_pressure_offset_hpa)
    )
    tel = write_telemetry(
        root / "telemetry.tlog",
        drone,
        t0_unix,
        world.frame_times,
        sp.home,
        p_ref,
        r_tel,
        faults=TelemetryFaults(faults, drone.t_video) if faults else None,
    )
    timings["telemetry"] = time.perf_counter() - tic

    first_frame_time = t0_unix + float(world.frame_times[0]) + clock_offset(faults)
    manifest = {
        "video": "frames/",
        "fps": float(fps),
        "telemetry": "telemetry.tlog",
        "first_frame_time": round(first_frame_time, 6),
        "detections": {"path": "detections.txt", "format": "visdrone"},
        "camera": {
            "width": int(width),
            "height": int(height),
            "fx": float(camera.fx),
            "fy": float(camera.fy),
            "cx": float(camera.cx),
            "cy": float(camera.cy),
        },
        "mount": {
            "mode": "gimbal",
            "roll_deg": float(np.degrees(drone.mount[0])),
            "pitch_deg": float(np.degrees(drone.mount[1])),
            "yaw_deg": float(np.degrees(drone.mount[2])),
        },
        "baro": {"reference": "first"},
    }
    with open(root / "flight.yaml", "w", encoding="utf-8") as f:
        f.write(f"# eyesky simulated flight: scene {sp.name}, seed {seed}\n")
        yaml.safe_dump(manifest, f, sort_keys=False)
    scene_json = {
        "scene": _scene_dict(sp),
        "seed": seed,
        "frames": frames,
        "terrain": lay.terrain.to_dict(),
        "occluders": [s.to_dict() for s in lay.statics],
        "objects": [
            {
                "id": a.id,
                "category": a.category,
                "role": a.role,
                "size": list(a.size),
                "colours_bgr": a.colours.tolist(),
            }
            for a in lay.actors
        ],  # fmt: skip
        "hide": lay.hide,
        "features": {
            "roads": [list(map(list, r[:2])) + [r[2]] for r in lay.features.roads],
            "court": lay.features.court,
        },
        "sun_enu": world.sun.tolist(),
        "texture": {
            "x0": ground.tex_x0,
            "y0": ground.tex_y0,
            "res": ground.tex_res,
            "shape": list(ground.texture.shape[:2]),
        },  # fmt: skip
        "telemetry_truth": {
            "t0_unix": t0_unix,
            "takeoff_time": t0_unix + drone.t_takeoff,
            "yaw_bias_rad": tel.yaw_bias_rad,
            "p_ref_hpa": tel.p_ref_hpa,
            "home": list(tel.home),
            "gimbal_jitter_in_log": False,
        },
        "persistent_false_positives": [wp.tolist() for _, wp in persistent],
    }
    (gt_dir / "scene.json").write_text(json.dumps(_jsonable(scene_json), indent=1))
    faults_path = gt_dir / "faults.json"
    if faults:
        faults_path.write_text(json.dumps(faults_json(faults, frames, fps), indent=1))
    elif faults_path.exists():  # a clean flight written over a faulty one
        faults_path.unlink()
    timings["write"] = time.perf_counter() - tic
    logger.info("simulated %s seed %d: %d frames, timings %s", sp.name, seed, frames, timings)
    return SimulatedFlight(
        root=root,
        manifest=root / "flight.yaml",
        frames_dir=frames_dir,
        telemetry=root / "telemetry.tlog",
        detections=root / "detections.txt",
        gt_dir=gt_dir,
        scene=sp.name,
        seed=seed,
        frames=frames,
        width=width,
        height=height,
        fps=fps,
        first_frame_time=first_frame_time,
        n_objects=len(lay.actors),
        n_gt_boxes=len(gt),
        n_detections=len(dets),
        timings=timings,
    )


def _scene_dict(sp: SceneParams) -> dict[str, Any]:
    """The scene's parameters for ``scene.json``; ``testbed`` only where there is one, so
    the paper scenes' ``scene.json`` keeps its bytes."""
    d = asdict(sp)
    if sp.testbed is None:
        del d["testbed"]
    return d


def _centre(shape: BoxShape | PersonShape, size: tuple[float, float, float]) -> Array:
    if isinstance(shape, BoxShape):
        return shape.world_p_centre
    return shape.world_p_base + np.array([0.0, 0.0, size[2] / 2])


def _persistent_fp_points(world: _World, rng: np.random.Generator) -> list[tuple[int, Array]]:
    """A few ground spots (in view at mid-video) where the detector keeps seeing a person."""
    k = len(world.frame_times) // 2
    R = world.drone.world_R_cam(world.frame_times[k : k + 1])[0]
    o = world.drone.position(world.frame_times[k : k + 1])[0]
    cam = world.camera
    out = []
    for i in range(3):
        uv = np.array([[rng.uniform(0.1, 0.9) * cam.width, rng.uniform(0.3, 0.9) * cam.height]])
        d = cam.rays(uv)[0] @ R.T
        t = -o[2] / min(d[2], -1e-3)
        p = o + t * d
        p[2] = float(world.layout.terrain.height(p[0], p[1]))
        out.append((i, p))
    return out


def _fp_box(
    world_p: Array,
    R: Array,
    o: Array,
    cam: Camera,
    depth: NDArray[np.float32],
    ids: NDArray[np.int32],
) -> Array | None:
    """The box a person-sized false positive at ground point ``world_p`` would have."""
    c = (world_p - o) @ R
    if c[2] <= 1.0:
        return None
    uv = cam.project(c[None])[0]
    u, v = int(round(uv[0])), int(round(uv[1]))
    if not (0 <= u < cam.width and 0 <= v < cam.height) or ids[v, u] != 0:
        return None
    if abs(float(depth[v, u]) - c[2]) > 0.05 * c[2] + 0.3:
        return None
    w, h = 0.5 * cam.fx / c[2], 1.2 * cam.fy / c[2]
    return np.array([uv[0] - w / 2, uv[1] - h, w, h])


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.floating | np.integer):
        return x.item()
    return x


__all__ = ["PEDESTRIAN", "SimulatedFlight", "simulate_flight", "build_world", "make_ground"]
