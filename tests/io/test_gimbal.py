"""Gimbal angles that change in flight, read per frame from the log: MAVLink ``MOUNT_STATUS``
and ``GIMBAL_DEVICE_ATTITUDE_STATUS`` in a .tlog, dataflash ``MNT`` / ``GIMB`` in a .bin.

No real log in ../shared/data has them (the six ArduCopter 3.3 logs and pymavlink's test.BIN
define no MNT/GIMB, pymavlink's only the Solo gimbal's GMB1-3 formats with no messages; the
PX4 ULog has no gimbal topic), so the logs here are written by pymavlink (.tlog) and by a
dataflash packer below (.bin) that pymavlink's DFReader reads back."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from eyesky.frames import world_R_cam
from eyesky.io.flight import GIMBAL_MAX_GAP_S, frame_telemetry, load_flight
from eyesky.io.importers import ImportOptions, import_flight
from eyesky.io.telemetry import load_telemetry
from eyesky.io.tlog_writer import TlogWriter, pressure_at_altitude

T0 = 1_700_000_000.0
FPS = 10.0
N_FRAMES = 40  # 4 s of video from T0 + 1
ROLL, PITCH, YAW = 0.04, -0.03, 0.5  # the vehicle [rad]


def _video(path: Path, n: int = N_FRAMES) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (64, 48))
    for k in range(n):
        w.write(np.full((48, 64, 3), 5 * k % 255, np.uint8))
    w.release()
    return path


def _elevation(R: np.ndarray) -> float:
    """Angle of the optical axis above the horizon [rad] (negative: looking down)."""
    return math.asin(float(R[2, 2]))


def _heading(R: np.ndarray) -> float:
    """NED yaw of the optical axis [rad] (0 north, pi/2 east)."""
    e, n = R[0, 2], R[1, 2]
    return math.atan2(e, n)


def _tlog(path: Path, gimbal) -> Path:
    """6 s of a hovering vehicle with the gimbal messages ``gimbal(w, t, i)`` writes."""
    with TlogWriter(path) as w:
        for i in range(61):
            t = T0 + 0.1 * i
            w.baro(t, pressure_at_altitude(30.0, 1013.25))
            w.attitude(t, ROLL, PITCH, YAW)
            w.gps(t, 47.0, 8.0, 530.0, 30.0)
            gimbal(w, t, i)
    return path


def _flight(tmp_path: Path, log: Path, first: float, **mount) -> tuple:
    opts = ImportOptions(first_frame_time=first, hfov_deg=80, **mount)
    import_flight(log.suffix[1:], _video(tmp_path / "v.mp4"), log, tmp_path / "f", opts)
    flight = load_flight(tmp_path / "f")
    tel = frame_telemetry(flight, N_FRAMES, FPS)
    return flight, tel


def test_mount_status_pitch_change_mid_flight_turns_the_camera(tmp_path):
    """MOUNT_STATUS pitch -30 deg, then -80 deg from log second 3: the frames after the change
    look 50 deg further down; the frames before are as the first angles say, not as the
    manifest's mount (-45)."""

    def gimbal(w, t, i):
        w.mount_status(t, -30.0 if i < 30 else -80.0, 0.0, 20.0)

    log = _tlog(tmp_path / "g.tlog", gimbal)
    tel_log = load_telemetry(log)
    assert tel_log.gimbal is not None and len(tel_log.gimbal) == 61
    _, tel = _flight(tmp_path, log, T0 + 1.0, mount_pitch_deg=-45.0)
    before, after = 10, 30  # log time T0 + 2.0 and T0 + 4.0
    for i, pitch in ((before, -30.0), (after, -80.0)):
        R = tel.state(i).world_R_cam
        want = world_R_cam(ROLL, PITCH, YAW, 0.0, math.radians(pitch), math.radians(20.0))
        np.testing.assert_allclose(R, want, atol=1e-6)
        assert _elevation(R) == pytest.approx(math.radians(pitch), abs=1e-6)
        assert _heading(R) == pytest.approx(YAW + math.radians(20.0), abs=1e-6)
    # Interpolated across the step (samples 0.1 s apart): strictly between the two.
    mid = _elevation(tel.state(19).world_R_cam)  # log time T0 + 2.9 .. 3.0
    assert math.radians(-80.0) <= mid <= math.radians(-30.0)


def test_mount_from_the_manifest_without_gimbal_messages_or_when_told(tmp_path):
    log = _tlog(tmp_path / "plain.tlog", lambda w, t, i: None)
    assert load_telemetry(log).gimbal is None
    _, tel = _flight(tmp_path, log, T0 + 1.0, mount_pitch_deg=-45.0)
    assert tel.gimbal is None
    assert _elevation(tel.state(5).world_R_cam) == pytest.approx(math.radians(-45.0), abs=1e-6)
    # A log with a gimbal, and flight.yaml's mount.from_log: false: the manifest's mount.
    g = _tlog(tmp_path / "g.tlog", lambda w, t, i: w.mount_status(t, -70.0, 0.0, 0.0))
    (tmp_path / "f2").mkdir()
    _, tel = _flight(tmp_path / "f2", g, T0 + 1.0, mount_pitch_deg=-45.0)
    assert _elevation(tel.state(5).world_R_cam) == pytest.approx(math.radians(-70.0), abs=1e-6)
    manifest = tmp_path / "f2" / "f" / "flight.yaml"
    m = yaml.safe_load(manifest.read_text())
    m["mount"]["from_log"] = False
    manifest.write_text(yaml.safe_dump(m))
    tel = frame_telemetry(load_flight(tmp_path / "f2" / "f"), N_FRAMES, FPS)
    assert tel.gimbal is None
    assert _elevation(tel.state(5).world_R_cam) == pytest.approx(math.radians(-45.0), abs=1e-6)


def _q(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return (w, x, y, z)


@pytest.mark.parametrize(
    "flags, earth",
    [(64, True), (16, True), (32, False), (0, False), (16 | 32, False)],
)
def test_gimbal_device_attitude_status_yaw_frames(tmp_path, flags, earth):
    """The quaternion's yaw is the camera's heading (earth frame: YAW_IN_EARTH_FRAME, or
    YAW_LOCK without a frame flag) or relative to the vehicle's (YAW_IN_VEHICLE_FRAME, none)."""
    g_roll, g_pitch, g_yaw = 0.02, math.radians(-60.0), 1.2

    def gimbal(w, t, i):
        w.gimbal_attitude(t, _q(g_roll, g_pitch, g_yaw), flags)

    log = _tlog(tmp_path / "g.tlog", gimbal)
    _, tel = _flight(tmp_path, log, T0 + 1.0)
    R = tel.state(12).world_R_cam
    heading = g_yaw if earth else YAW + g_yaw
    want = world_R_cam(0.0, 0.0, heading, g_roll, g_pitch, 0.0, "gimbal")
    np.testing.assert_allclose(R, want, atol=1e-5)
    # Preferred over MOUNT_STATUS where a log has both.
    both = _tlog(
        tmp_path / "both.tlog",
        lambda w, t, i: (gimbal(w, t, i), w.mount_status(t, 10.0, 0.0, 0.0)),
    )
    np.testing.assert_allclose(
        load_telemetry(both).gimbal.values, load_telemetry(log).gimbal.values, atol=1e-9
    )


def test_gimbal_gap_falls_back_to_the_manifest(tmp_path):
    """Frames in a gap of the gimbal's samples longer than GIMBAL_MAX_GAP_S take the mount."""

    def gimbal(w, t, i):
        if i <= 15 or i >= 15 + 10 * GIMBAL_MAX_GAP_S + 5:
            w.mount_status(t, -20.0, 0.0, 0.0)

    _, tel = _flight(tmp_path, _tlog(tmp_path / "g.tlog", gimbal), T0 + 1.0)
    assert np.all(np.isfinite(tel.gimbal[:5])) and np.all(np.isnan(tel.gimbal[10:20]))
    assert _elevation(tel.state(2).world_R_cam) == pytest.approx(math.radians(-20), abs=1e-6)
    assert _elevation(tel.state(15).world_R_cam) == pytest.approx(math.radians(-90), abs=1e-6)


# --- .bin ------------------------------------------------------------------------------

_STRUCT = {"Q": "Q", "B": "B", "f": "f", "I": "I"}


class _DataflashWriter:
    """The smallest dataflash log DFReader reads: FMT messages, then messages of them."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.fmts: dict[str, tuple[int, str]] = {}

    def define(self, name: str, fmt: str, columns: str) -> None:
        mtype = 0x81 + len(self.fmts)
        length = 3 + struct.calcsize("<" + "".join(_STRUCT[c] for c in fmt))
        body = struct.pack(
            "<BB4s16s64s", mtype, length, name.encode(), fmt.encode(), columns.encode()
        )
        self.buf += bytes([0xA3, 0x95, 0x80]) + body
        self.fmts[name] = (mtype, fmt)

    def write(self, name: str, *values: float) -> None:
        mtype, fmt = self.fmts[name]
        self.buf += bytes([0xA3, 0x95, mtype])
        self.buf += struct.pack("<" + "".join(_STRUCT[c] for c in fmt), *values)


def _bin(path: Path, gimbal_name: str, columns: str, row) -> Path:
    """6 s from boot second 10 of a hovering vehicle (ATT in degrees) with ``row(i)``."""
    w = _DataflashWriter()
    w.define("ATT", "Qffffff", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw")
    ncols = len(columns.split(","))
    w.define(gimbal_name, "QB" + "f" * (ncols - 2), columns)
    deg = [math.degrees(v) for v in (ROLL, PITCH, YAW)]
    for i in range(61):
        us = round((10.0 + 0.1 * i) * 1e6)
        w.write("ATT", us, 0.0, deg[0], 0.0, deg[1], 0.0, deg[2])
        w.write(gimbal_name, us, *row(i))
    path.write_bytes(bytes(w.buf))
    return path


MNT_COLUMNS = "TimeUS,I,DesRoll,Roll,DesPitch,Pitch,DesYawB,YawB,DesYawE,YawE"


def test_dataflash_mnt_pitch_change_mid_flight(tmp_path):
    """ArduPilot 4.3+ MNT: Roll, Pitch, YawB (relative to the heading) per frame; a second
    mount (I = 1) is ignored."""

    def row(i):
        p = -25.0 if i < 30 else -85.0
        return (0, 0.0, 1.0, p, p, 15.0, 15.0, 0.0, 0.0)

    log = _bin(tmp_path / "m.bin", "MNT", MNT_COLUMNS, row)
    g = load_telemetry(log).gimbal
    assert g is not None and len(g) == 61
    _, tel = _flight(tmp_path, log, 11.0, mount_pitch_deg=-45.0)
    for i, pitch in ((10, -25.0), (30, -85.0)):
        want = world_R_cam(
            ROLL, PITCH, YAW, math.radians(1.0), math.radians(pitch), math.radians(15.0)
        )
        np.testing.assert_allclose(tel.state(i).world_R_cam, want, atol=1e-5)


def test_dataflash_earth_frame_yaw_and_gimb(tmp_path):
    """A MNT with only an earth-frame yaw, and a GIMB with MNT's field names: the camera's
    heading is the logged one whatever the vehicle's."""
    log = _bin(
        tmp_path / "e.bin",
        "MNT",
        "TimeUS,I,Roll,Pitch,YawE",
        lambda i: (0, 0.0, -50.0, 100.0),
    )
    _, tel = _flight(tmp_path, log, 11.0)
    R = tel.state(5).world_R_cam
    assert _heading(R) == pytest.approx(math.radians(100.0), abs=1e-5)
    assert _elevation(R) == pytest.approx(math.radians(-50.0), abs=1e-5)
    gimb = _bin(tmp_path / "gimb.bin", "GIMB", "TimeUS,I,Roll,Pitch,Yaw", lambda i: (0, 0, -35, 0))
    assert np.degrees(load_telemetry(gimb).gimbal.values[0]) == pytest.approx([0, -35, 0])


def test_real_logs_have_no_gimbal_messages(shared_data):
    """What the shared logs hold: no gimbal angles (they keep the manifest's one mount)."""
    logs = sorted((shared_data / "ardupilot_erle_flight_logs").glob("*.[Bb][Ii][Nn]"))
    logs.append(shared_data / "px4_pymavlink_log_fixtures" / "pymavlink_test.BIN")
    assert len(logs) == 7
    for log in logs:
        assert load_telemetry(log).gimbal is None, log.name
