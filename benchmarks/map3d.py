"""The open3d map: build, PNG rendering and PLY export times, against a bare open3d render.

    .venv/bin/python -m benchmarks.map3d [--run DIR] [--frames 300] [--tracks 20] [--repeat 2]

Moved here from a wall-clock assert in ``tests/viz/test_map3d.py`` (a 640×360 render of the
test's tiny run had to take under 60 s), which a loaded machine could fail for no fault of the
code.

The run folder is ``--run`` (any ``eyesky run`` output), else a synthetic one written with
:class:`eyesky.io.outputs.RunWriter`: ``--frames`` frames at 30 fps, the camera flying north at
30 m, ``--tracks`` objects walking on flat ground, each with a σ (so every estimate draws an
ellipsoid), and no ground.json (the map draws flat ground; its "not found" warning is
expected).  Timed, the best of ``--repeat``: :func:`~eyesky.viz.map3d.build_map`,
:func:`~eyesky.viz.map3d.render_png` at 640×360 and 1280×720, and
:func:`~eyesky.viz.map3d.export_ply`.  The **baseline**, in the same run: open3d's legacy
Visualizer opening a hidden window of the same size, drawing one small mesh and reading the
picture back — the fixed cost of a headless frame; the ratio is what the scene adds to it.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks._timing import best
from eyesky.io.outputs import ObjectEstimate, RunWriter
from eyesky.records import Boxes
from eyesky.viz.map3d import build_map, export_ply, render_png

OLD_LIMIT_S = 60.0  # the test's former bound for a 640x360 render


def write_synthetic_run(out: Path, frames: int, tracks: int, seed: int = 0) -> Path:
    """A run folder: camera north at 30 m looking 45° down, ``tracks`` walkers.

    No ``ground.json`` (the map then draws the flat ground at up = 0) and no ``summary.json``:
    the map reads neither's details, and leaving them out keeps this benchmark off their
    schemas.
    """
    rng = np.random.default_rng(seed)
    fps = 30.0
    body_R_opt = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    ned_R_body = Rotation.from_euler("y", -45.0, degrees=True).as_matrix()
    enu_R_ned = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    q = Rotation.from_matrix(enu_R_ned @ ned_R_body @ body_R_opt).as_quat()
    p0 = np.column_stack([rng.uniform(-20, 20, tracks), rng.uniform(20, 60, tracks)])
    v = rng.normal(0.0, 1.0, (tracks, 2))
    with RunWriter(out) as w:
        for k in range(1, frames + 1):
            t = (k - 1) / fps
            cam = np.array([0.0, 3.0 * t, 30.0])
            world = np.column_stack([p0 + v * t + [0.0, 3.0 * t], np.zeros(tracks)])
            ids = np.arange(1, tracks + 1)
            boxes = Boxes.from_arrays(
                frame=np.full(tracks, k),
                id=ids,
                ltwh=np.tile([100.0, 100.0, 20.0, 40.0], (tracks, 1)),
                score=np.full(tracks, 0.9),
                world=world,
            )
            objects = [
                ObjectEstimate(
                    k,
                    t,
                    int(i),
                    "pedestrian",
                    world[j],
                    np.array([0.4, 0.6, 0.1]),
                    float(np.linalg.norm(world[j] - cam)),
                )
                for j, i in enumerate(ids)
            ]
            w.frame(boxes, objects, (t, cam, q), None)
    return out


def bare_render(path: Path, width: int, height: int) -> None:
    """open3d's hidden-window render of one small mesh, read back and written as a PNG."""
    import cv2
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        vis = o3d.visualization.Visualizer()
        if not vis.create_window(width=width, height=height, visible=False):
            raise SystemExit("open3d cannot open an offscreen window here")
        try:
            vis.add_geometry(o3d.geometry.TriangleMesh.create_box())
            vis.poll_events()
            vis.update_renderer()
            buf = np.asarray(vis.capture_screen_float_buffer(do_render=True))
        finally:
            vis.destroy_window()
    cv2.imwrite(str(path), (np.clip(buf, 0, 1) * 255).astype(np.uint8)[:, :, ::-1])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.map3d")
    ap.add_argument("--run", type=Path, help="an eyesky run folder (default: a synthetic one)")
    ap.add_argument("--frames", type=int, default=300, help="synthetic run: frames")
    ap.add_argument("--tracks", type=int, default=20, help="synthetic run: objects")
    ap.add_argument("--repeat", type=int, default=2, help="runs per timing (best is kept)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        run = args.run or write_synthetic_run(tmp_dir / "run", args.frames, args.tracks)
        what = (
            str(run) if args.run else f"synthetic run, {args.frames} frames, {args.tracks} tracks"
        )
        scene = build_map(run)
        print(f"# open3d map of {what}: {scene.info}\n")
        t_build = best(lambda: build_map(run), args.repeat)
        t_ply = best(lambda: export_ply(scene, tmp_dir / "map.ply"), args.repeat)
        print(f"build_map {t_build:.3f} s, export_ply {t_ply:.3f} s\n")
        bare_render(tmp_dir / "b.png", 64, 64)  # the first EGL context costs ~1 s: not timed
        print("| render | eyesky render_png [s] | bare open3d frame [s] | ratio |")
        print("|---|---|---|---|")
        for w, h in ((640, 360), (1280, 720)):
            ours = best(lambda w=w, h=h: render_png(scene, tmp_dir / "m.png", w, h), args.repeat)
            base = best(lambda w=w, h=h: bare_render(tmp_dir / "b.png", w, h), args.repeat)
            print(f"| {w}x{h} | {ours:.3f} | {base:.3f} | {ours / base:.2f} |", flush=True)
    print(
        f"\nThe unit test's former bound: {OLD_LIMIT_S:g} s for a 640x360 render of a 6-frame run."
    )


if __name__ == "__main__":
    main()
