"""Issue 14: a bad ``flight.yaml`` is one line naming the file and the key, never a traceback."""

from __future__ import annotations

import logging
import time

import pytest
import yaml

from eyesky.errors import EyeskyError
from eyesky.io.flight import load_manifest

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
NAN = float("nan")

BAD = [
    ({"camera": {"fx": 0.0}}, "key 'camera.fx': expected a positive number"),
    ({"camera": {"fx": -500.0}}, "key 'camera.fx': expected a positive number"),
    ({"camera": {"fx": NAN}}, "key 'camera.fx': expected a positive number"),
    ({"camera": {"fx": 500.0, "fy": -500.0}}, "key 'camera.fy': expected a positive number"),
    ({"camera": {"fy": 500.0}}, "key 'camera.fy': given without fx"),
    ({"camera": {"fx": 500.0, "cx": float("inf")}}, "key 'camera.cx': expected a finite"),
    ({"camera": {"distortion": [0.1, NAN, 0, 0, 0]}}, "key 'camera.distortion[1]'"),
    ({"mount": {"pitch_deg": NAN}}, "key 'mount.pitch_deg': expected degrees in [-360, 360]"),
    ({"mount": {"pitch_deg": 720.0}}, "key 'mount.pitch_deg': expected degrees in [-360, 360]"),
    ({"mount": {"yaw_deg": -400.0}}, "key 'mount.yaw_deg'"),
    ({"mount": {"roll_deg": float("inf")}}, "key 'mount.roll_deg'"),
    ({"baro": {"reference": -5.0}}, "key 'baro.reference': expected 'first' or a pressure"),
    ({"baro": {"reference": NAN}}, "key 'baro.reference'"),
    ({"baro": {"reference": 101325.0}}, "pressure in hPa (100 to 1200)"),
    ({"first_frame_time": 10**400}, "key 'first_frame_time': expected a number"),
]


def _write(tmp_path, manifest):
    (tmp_path / "flight.yaml").write_text(yaml.safe_dump(manifest))
    return tmp_path


@pytest.mark.parametrize("change, message", BAD, ids=[m for _, m in BAD])
def test_bad_manifest_value_is_one_line(tmp_path, change, message):
    with pytest.raises(EyeskyError) as e:
        load_manifest(_write(tmp_path, {**GOOD, **change}))
    msg = str(e.value)
    assert message in msg and "flight.yaml" in msg and "\n" not in msg


@pytest.mark.parametrize("pitch", [-90.0, -45.0, 0.0, 315.0])
def test_downward_pitch_is_quiet(tmp_path, caplog, pitch):
    with caplog.at_level(logging.WARNING):
        load_manifest(_write(tmp_path, {**GOOD, "mount": {"pitch_deg": pitch}}))
    assert "above the horizon" not in caplog.text


@pytest.mark.parametrize("pitch", [45.0, 10.0, -315.0])
def test_upward_pitch_is_warned_about(tmp_path, caplog, pitch):
    with caplog.at_level(logging.WARNING):
        m = load_manifest(_write(tmp_path, {**GOOD, "mount": {"pitch_deg": pitch}}))
    assert m.mount.pitch_deg == pitch
    assert "above the horizon" in caplog.text and "flight.yaml" in caplog.text


def test_a_plausible_reference_pressure_loads(tmp_path):
    m = load_manifest(_write(tmp_path, {**GOOD, "baro": {"reference": 950}}))
    assert m.baro.reference == 950.0


def test_non_utf8_manifest(tmp_path):
    (tmp_path / "flight.yaml").write_bytes(b"video: frames/\nfps: 30\n# caf\xe9\n")
    with pytest.raises(EyeskyError, match="line 3: not UTF-8 text") as e:
        load_manifest(tmp_path)
    assert "flight.yaml" in str(e.value)


def test_alias_bomb_manifest_is_refused_in_well_under_a_second(tmp_path):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 10) + "]" for k in range(1, 9)]
    lines.append("video: *a8")
    (tmp_path / "flight.yaml").write_text("\n".join(lines) + "\n")
    tic = time.perf_counter()
    with pytest.raises(EyeskyError, match="alias bomb") as e:
        load_manifest(tmp_path)
    assert time.perf_counter() - tic < 1.0 and len(str(e.value)) < 300


def test_a_huge_value_in_the_wrong_place_is_cut_in_the_message(tmp_path):
    (tmp_path / "flight.yaml").write_text(
        yaml.safe_dump({**GOOD, "video": [list(range(50))] * 100})
    )
    with pytest.raises(EyeskyError, match="key 'video': expected a string") as e:
        load_manifest(tmp_path)
    assert len(str(e.value)) < 300
