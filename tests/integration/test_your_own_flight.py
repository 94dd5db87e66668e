"""The README's "Your own flight" commands, as typed, on real logs: a DJI Phantom 4 RTK SRT
(with a video made to match its 55 one-second blocks and one detection per frame at the
image centre), a PX4 ULog and a .tlog; then the GeoJSON export is parsed and each point is
checked against where the SRT's camera pose puts the centre of the image on the ground."""

from __future__ import annotations

import json
import math
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pymap3d
import pytest

from eyesky.cli.main import main
from eyesky.io.flight import load_flight
from eyesky.io.importers import read_srt
from eyesky.io.tlog_writer import TlogWriter, pressure_at_altitude

sys.path.insert(0, str(Path(__file__).parent))
from readme import readme_commands  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
W, H, FPS, HFOV = 160, 96, 1.0, 84.0


def commands() -> list[list[str]]:
    return readme_commands("your-own-flight")


def write_video(path: Path, n: int) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (W, H))
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.integers(0, 255, (H, W * 3, 3)).astype(np.uint8), (5, 5), 0)
    for k in range(n):
        w.write(np.ascontiguousarray(texture[:, k : k + W]))
    w.release()


@pytest.fixture
def workdir(tmp_path, shared_data, monkeypatch):
    srt = shared_data / "dji_srt_samples" / "p4_rtk.SRT"
    n = len(read_srt(srt))
    shutil.copy(srt, tmp_path / "DJI_0001.SRT")
    write_video(tmp_path / "DJI_0001.MP4", n)
    # One detection per frame, its bottom centre at the principal point ((W-1)/2, (H-1)/2).
    cx, cy = (W - 1) / 2, (H - 1) / 2
    (tmp_path / "detections.txt").write_text(
        "".join(f"{k},-1,{cx - 4:.1f},{cy - 8:.1f},8,8,0.9,-1,-1,-1\n" for k in range(1, n + 1))
    )
    shutil.copy(
        shared_data / "px4_pymavlink_log_fixtures" / "pyulog_sample_log_small.ulg",
        tmp_path / "log.ulg",
    )
    write_video(tmp_path / "video.mp4", 8)
    t0 = 1_700_000_000.0
    with TlogWriter(tmp_path / "flight.tlog") as w:
        for i in range(60):
            t = t0 + 0.1 * i
            w.baro(t, pressure_at_altitude(30.0, 1013.25))
            w.attitude(t, 0.0, 0.0, 1.0)
            w.gps(t, 47.0, 8.0, 530.0, 30.0)
            if i == 20:
                w.camera_trigger(t, 1)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def expected_ground_points(srt: Path) -> dict[int, tuple[float, float]]:
    """Frame -> (lat, lon) where the optical axis meets the take-off ground (z = 0)."""
    blocks = read_srt(srt).blocks
    home = blocks[0].home
    out = {}
    for k, b in enumerate(blocks, start=1):
        e, n, _ = pymap3d.geodetic2enu(b.lat, b.lon, 0.0, home[0], home[1], 0.0)
        pitch, _, yaw = (math.radians(v) for v in b.gimbal)
        d = b.rel_alt / math.tan(-pitch)  # horizontal reach of the optical axis [m]
        ge, gn = e + d * math.sin(yaw), n + d * math.cos(yaw)
        lat, lon, _ = pymap3d.enu2geodetic(ge, gn, 0.0, home[0], home[1], home[2])
        out[k] = (float(lat), float(lon), d)
    return out


def test_your_own_flight(workdir, capsys):
    cmds = commands()
    assert [c[:2] for c in cmds] == [
        ["import", "dji"],
        ["run", "my_flight"],
        ["export", "my_run"],
        ["export", "my_run"],
        ["import", "ulog"],
        ["import", "tlog"],
    ]
    for argv in cmds:
        assert main(["-q", *argv]) == 0, argv
    out = capsys.readouterr().out
    assert "wrote my_flight: 55 frames" in out and "(SRT video times)" in out
    assert "(first camera trigger)" in out

    doc = json.loads(Path("my_run/objects_wgs84.geojson").read_text())
    assert doc["eyesky"]["height_datum"] == "MSL"
    points = [f for f in doc["features"] if f["properties"]["kind"] == "point"]
    tracks = [f for f in doc["features"] if f["properties"]["kind"] == "track"]
    assert len(tracks) == 1 and tracks[0]["geometry"]["type"] == "LineString"
    assert len(points) >= 45  # the one object, in (nearly) every frame
    want = expected_ground_points(workdir / "DJI_0001.SRT")
    errors = []
    for p in points:
        lat, lon, reach = want[p["properties"]["frame"]]
        got_lon, got_lat = p["geometry"]["coordinates"]
        e, n, _ = pymap3d.geodetic2enu(got_lat, got_lon, 0.0, lat, lon, 0.0)
        errors.append(math.hypot(e, n) / reach)
    # The optical axis reaches ~190 m out at 24 deg down. Measured: median 0.32 % of that
    # reach (0.6 m), worst 1.5 % (55 points).
    assert np.median(errors) < 0.01 and max(errors) < 0.04, (np.median(errors), max(errors))

    ev = ET.fromstring(Path("my_run/objects_wgs84.cot").read_text().splitlines()[0])
    assert ev.get("time").startswith("2021-06-01T14:00:00")
    assert float(ev.find("point").get("hae")) != 9999999.0

    px4 = load_flight("px4_flight")
    assert len(px4.telemetry.baro) == 120 and px4.telemetry.home.lat == pytest.approx(
        63.417, abs=1e-3
    )
    apm = load_flight("apm_flight")
    assert apm.manifest.first_frame_time == pytest.approx(1_700_000_002.0, abs=1e-5)
