from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from eyesky.errors import ConfigError, EyeskyError, FlightError
from eyesky.io.flight import camera_for, load_manifest
from eyesky.io.video import open_frames

GOOD = {
    "video": "frames/",
    "fps": 30.0,
    "telemetry": "telemetry.tlog",
    "first_frame_time": 12.5,
    "detections": {"path": "detections.txt", "format": "visdrone"},
    "camera": {"width": 64, "height": 48, "hfov_deg": 90.0},
    "mount": {"mode": "gimbal", "pitch_deg": -45.0},
    "baro": {"reference": "first"},
}


def _write(tmp_path, manifest):
    (tmp_path / "flight.yaml").write_text(yaml.safe_dump(manifest))
    return tmp_path


def test_manifest_loads_into_dataclasses(tmp_path):
    m = load_manifest(_write(tmp_path, GOOD))
    assert m.fps == 30.0 and m.detections.format == "visdrone" and m.mount.pitch_deg == -45.0
    assert m.baro.reference == "first" and m.camera.hfov_deg == 90.0
    cam = camera_for(m, 64, 48, "x")
    assert cam.fx == pytest.approx(32.0) and cam.cx == pytest.approx(31.5)
    m2 = load_manifest(_write(tmp_path, {**GOOD, "baro": {"reference": 1013.25}}))
    assert m2.baro.reference == pytest.approx(1013.25)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"colour": "red"}, "unknown key 'colour'"),
        ({"mount": {"mode": "gimbal", "tilt": 3}}, "unknown key 'mount.tilt'"),
        ({"fps": "fast"}, "key 'fps': expected a number or null"),
        ({"mount": {"mode": "wobbly"}}, "key 'mount.mode': expected 'gimbal' or 'fixed'"),
        ({"camera": {"width": 64.5}}, "key 'camera.width': expected an integer"),
        ({"baro": {"reference": "last"}}, "key 'baro.reference'"),
        ({"detections": {"path": "d.txt", "format": "kitti"}}, "key 'detections.format'"),
        ({"detections": {"path": "d.txt", "classes": "coco"}}, "key 'detections.classes'"),
        ({"fps": -3.0}, "key 'fps': expected a positive number"),
    ],
)
def test_manifest_errors_name_file_and_key(tmp_path, change, message):
    _write(tmp_path, {**GOOD, **change})
    with pytest.raises(EyeskyError) as e:
        load_manifest(tmp_path)
    assert message in str(e.value) and "flight.yaml" in str(e.value)


def test_manifest_missing_key_and_bad_yaml(tmp_path):
    bad = dict(GOOD)
    del bad["telemetry"]
    _write(tmp_path, bad)
    with pytest.raises(ConfigError, match="missing required key 'telemetry'"):
        load_manifest(tmp_path)
    (tmp_path / "flight.yaml").write_text("video: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_manifest(tmp_path)
    with pytest.raises(FlightError, match="flight folder not found"):
        load_manifest(tmp_path / "nowhere")


def test_camera_size_mismatch(tmp_path):
    m = load_manifest(_write(tmp_path, GOOD))
    with pytest.raises(FlightError, match="64x48 in flight.yaml but the video is 100x48"):
        camera_for(m, 100, 48, tmp_path / "flight.yaml")


def test_image_folder_lazy_with_times(tmp_path, rng):
    d = tmp_path / "frames"
    d.mkdir()
    for k in range(5):
        cv2.imwrite(str(d / f"{k + 1:06d}.png"), rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    src = open_frames(d, fps=10.0)
    assert len(src) == 5 and (src.width, src.height) == (64, 48)
    frames = list(src)
    assert [f.number for f in frames] == [1, 2, 3, 4, 5]
    assert frames[2].time == pytest.approx(0.2)
    (d / "000003.png").write_bytes(b"not a png")
    with pytest.raises(FlightError, match="000003.png: cannot read the image"):
        src.read(3)
    with pytest.raises(FlightError, match="needs fps"):
        open_frames(d)


def test_video_file(shared_data):
    src = open_frames(shared_data / "opencv_samples_debian" / "vtest.avi")
    assert (src.width, src.height, src.fps) == (768, 576, 10.0)
    assert len(src) == 795
    a = src.read(1)
    b = src.read(2)
    assert a.shape == (576, 768, 3) and not np.array_equal(a, b)
    np.testing.assert_array_equal(src.read(1), a)  # seeking back gives the same frame


def test_not_a_video(tmp_path):
    p = tmp_path / "x.mp4"
    p.write_bytes(b"\0" * 100)
    with pytest.raises(FlightError, match="cannot open the video"):
        open_frames(p)
