"""The open3d map: scene building, PLY export, headless PNG rendering, the missing-libusb error.

Headless rendering must work here (open3d-cpu 0.20's legacy Visualizer over Mesa EGL): a
failure is a test failure with the reason, never a skip.
"""

from __future__ import annotations

import argparse
import builtins
import json
import logging
import math

import cv2
import numpy as np
import pytest

from eyesky.errors import DependencyError, EyeskyError
from eyesky.viz.colours import CAMERA_RGB, GROUND_RGB, track_colour
from eyesky.viz.map3d import (
    EGL_HINT,
    LIBUSB_HINT,
    build_map,
    export_ply,
    fit_view,
    render_png,
    sample_points,
)


def _near(colours: np.ndarray, rgb: tuple[float, float, float], tol: float) -> int:
    """How many rows of ``colours`` (RGB in [0, 1]) are within ``tol`` of ``rgb``."""
    return int((np.abs(colours - np.asarray(rgb)).max(axis=1) <= tol).sum())


def _cli(argv: list[str]) -> int:
    from eyesky.cli import view_cmd

    parser = argparse.ArgumentParser()
    view_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_scene_holds_ground_camera_tracks_and_labels(synth):
    scene = build_map(synth.run)
    assert set(scene.geometries) == {
        "ground",
        "ground_grid",
        "camera_path",
        "frustums",
        "tracks",
        "track_points",
        "uncertainty",
    }
    assert scene.track_ids == (3, 8)
    assert [lab.text for lab in scene.labels] == ["3", "8"]
    assert scene.labels[0].rgb == track_colour(3)
    # Track 8 has no σ: only track 3's ellipsoids are drawn (one per estimate, 6 frames).
    assert scene.info["ellipsoids"] == 6 and scene.info["ground_planes"] == 1
    # Frustums point along the optical axis: north and 45° down in the synthetic flight.
    f = np.asarray(scene.geometries["frustums"].points)[:5]
    axis = f[1:].mean(axis=0) - f[0]
    assert np.allclose(axis / np.linalg.norm(axis), [0.0, math.sqrt(0.5), -math.sqrt(0.5)])
    # The ground covers every object and the camera path below it, at up = 0.
    v = np.asarray(scene.geometries["ground"].vertices)
    assert np.allclose(v[:, 2], 0.0)
    assert v[:, 0].min() < -4 and v[:, 0].max() > 6 and v[:, 1].min() < 2 and v[:, 1].max() > 31


def test_ply_holds_every_sampled_point_and_the_colours(synth, tmp_path):
    import open3d as o3d

    scene = build_map(synth.run)
    path = tmp_path / "m" / "map.ply"
    n = export_ply(scene, path)
    p, c = sample_points(scene)
    assert n == len(p) == len(c) > 1000
    pc = o3d.io.read_point_cloud(str(path))
    assert len(pc.points) == n
    assert np.allclose(np.asarray(pc.points), p, atol=1e-4)
    colours = np.asarray(pc.colors)
    for rgb in (track_colour(3), track_colour(8), CAMERA_RGB, GROUND_RGB):
        assert _near(colours, rgb, 1.5 / 255) > 10, rgb
    assert sample_points(scene)[0].shape == p.shape  # deterministic


def test_png_renders_headless_with_the_track_colours(synth, tmp_path):
    scene = build_map(synth.run)
    path = tmp_path / "map.png"
    try:
        render_png(scene, path, width=640, height=360)
    except DependencyError as e:  # a failure with its reason, not a skip
        pytest.fail(f"headless rendering does not work here: {e}")
    img = cv2.imread(str(path))
    assert img is not None and img.shape == (360, 640, 3)
    rgb = img[:, :, ::-1].reshape(-1, 3) / 255.0
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50, "a blank picture"
    assert _near(rgb, (1.0, 1.0, 1.0), 0.01) > 0.05 * len(rgb)  # the background
    assert _near(rgb, (1.0, 1.0, 1.0), 0.01) < 0.95 * len(rgb)
    for tid in (3, 8):  # lines and points are unlit: their colour comes through unchanged
        assert _near(rgb, track_colour(tid), 8 / 255) >= 10, f"track {tid} not in the picture"
    assert _near(rgb, CAMERA_RGB, 12 / 255) >= 10


def test_view_fits_every_focus_point_inside_the_picture(synth):
    scene = build_map(synth.run)
    for w, h in ((1280, 720), (400, 800)):
        v = scene.view(w, h)
        T = v.cam_T_world()
        pc = scene.focus @ T[:3, :3].T + T[:3, 3]
        assert (pc[:, 2] > 0).all()
        f = (h / 2) / math.tan(math.radians(v.vfov_deg) / 2)
        u = f * pc[:, 0] / pc[:, 2] + w / 2
        vv = f * pc[:, 1] / pc[:, 2] + h / 2
        assert (u > 0).all() and (u < w).all() and (vv > 0).all() and (vv < h).all()
        # ... and fills it: the extent spans at least 60% of one side.
        assert max(np.ptp(u) / w, np.ptp(vv) / h) > 0.6
        assert v.eye[2] > scene.bounds[1, 2]  # from above
    single = fit_view(np.zeros((1, 3)), np.array([0.0, -1.0, 1.0]), 16 / 9)
    assert np.isfinite(single.eye).all() and single.eye[2] > 0


def test_local_planes_with_missing_fields(synth, caplog):
    planes = [
        {
            "centre": [0.0, 10.0],
            "normal": [0.1, 0.0, 1.0],
            "height": 2.0,
            "covariance": [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]],
            "region": {"east": [-10, 10], "north": [0, 20]},
        },
        {"centre": [5.0, 30.0, 1.0], "region": [[0, 25], [10, 25], [10, 35]]},
        {"normal": [1.0, 0.0, 0.0], "height": 0.0},  # a wall: skipped
        {"height": -1.0, "region": "somewhere"},  # unreadable region: default extent
        "not a plane",
    ]
    (synth.run / "ground.json").write_text(json.dumps({"model": "local", "planes": planes}))
    with caplog.at_level(logging.WARNING):
        scene = build_map(synth.run)
    assert "plane 2 is too steep" in caplog.text and "plane 4 is not an object" in caplog.text
    assert scene.info["ground_planes"] == 3
    v = np.asarray(scene.geometries["ground"].vertices).reshape(3, 4, 3)
    n = np.array([0.1, 0.0, 1.0])
    assert np.allclose((v[0] - [0.0, 10.0, 2.0]) @ n, 0.0)  # the first plane's equation
    assert np.allclose(v[0][:, :2].min(axis=0), [-10, 0]) and np.allclose(v[1][:, 2], 1.0)
    assert np.allclose(v[1][:, :2].min(axis=0), [0, 25]) and np.allclose(v[2][:, 2], -1.0)


def test_missing_ground_is_flat_and_missing_objects_an_error(synth, caplog):
    (synth.run / "ground.json").unlink()
    with caplog.at_level(logging.WARNING):
        scene = build_map(synth.run)
    assert "ground.json not found" in caplog.text
    assert np.allclose(np.asarray(scene.geometries["ground"].vertices)[:, 2], 0.0)
    (synth.run / "objects.csv").unlink()
    with pytest.raises(EyeskyError, match=r"objects.csv: objects.csv not found"):
        build_map(synth.run)
    with pytest.raises(EyeskyError, match="run folder not found"):
        build_map(synth.run / "nowhere")


@pytest.mark.parametrize(
    ("error", "message"),
    [
        (OSError("libusb-1.0.so.0: cannot open shared object file"), LIBUSB_HINT),
        (ImportError("No module named 'open3d'"), "open3d cannot be imported (No module"),
    ],
)
def test_open3d_import_failure_is_a_dependency_error(synth, monkeypatch, error, message):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "open3d" or name.startswith("open3d."):
            raise error
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(DependencyError) as e:
        build_map(synth.run)
    assert str(e.value).startswith(message)
    assert "\n" not in str(e.value)
    if message == LIBUSB_HINT:
        assert str(e.value) == (
            "open3d needs the system library libusb-1.0-0: apt-get install libusb-1.0-0"
        )
    assert "libegl" in EGL_HINT  # the hint for a failed offscreen context names packages


def test_view_cli_without_display_renders_png_and_ply(synth, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert _cli(["view", str(synth.run), "--width", "320", "--height", "180"]) == 0
    out = capsys.readouterr().out
    assert f"wrote {synth.run / 'map.ply'}" in out and "no display" in out
    assert cv2.imread(str(synth.run / "map.png")).shape == (180, 320, 3)
    png, ply = tmp_path / "p" / "a.png", tmp_path / "b.ply"
    assert _cli(["view", str(synth.run), "--png", str(png), "--ply", str(ply)]) == 0
    assert png.is_file() and ply.is_file()
    with pytest.raises(SystemExit):
        _cli(["view", str(synth.run), "--width", "4"])
