"""Telemetry reading (.tlog, .bin) and the .tlog writer.

Real data: six ArduCopter dataflash logs whose figures are in ardupilot_erle_flight_logs/
summary.txt, and pymavlink's own test.BIN with its reference decode (mavlogdump output).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from eyesky.errors import TelemetryError
from eyesky.frames import geodetic_to_enu
from eyesky.io.telemetry import (
    ATTITUDE_COLUMNS,
    BARO_COLUMNS,
    GPS_COLUMNS,
    GPS_VELOCITY_COLUMNS,
    ISA_EXPONENT,
    load_telemetry,
    pressure_altitude,
    pressure_at_altitude,
)
from eyesky.io.tlog_writer import TlogWriter

DATA = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data").resolve()
ERLE = DATA / "ardupilot_erle_flight_logs"
FIXTURES = DATA / "px4_pymavlink_log_fixtures"
ERLE_LOGS = [
    "pxf_copter_11-2-2015_112.BIN",
    "pxf_copter_26-11-2014_181.BIN",
    "pxf_copter_31-3-2015_83.BIN",
    "pxf_copter_5-12-2014_218.BIN",
    "pxf_copter_6-11-2014_Loiter_RTL.bin",
    "pxf_copter_7-9-2014_22.BIN",
]
BIGGEST = "pxf_copter_5-12-2014_218.BIN"
T0 = 1_700_000_000.0  # a unix time for synthetic logs [s]


def _data(path: Path) -> Path:
    if not path.exists():
        pytest.fail(f"real test data missing: {path} (CI lays shared/ beside the clone)")
    return path


def _summary_line(name: str) -> dict[str, str]:
    """The figures summary.txt states for one log, as the text it prints them with."""
    text = _data(ERLE / "summary.txt").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith(name + " "))
    pat = (
        r"dur (?P<dur>\S+)s \| BARO n=(?P<n>\d+) \[(?P<lo>[-\d.]+),(?P<hi>[-\d.]+)\] \| "
        r"GPS n=(?P<gn>\d+) maxdist=(?P<maxdist>\d+)m lat0=(?P<lat0>\S+) lon0=(?P<lon0>\S+) "
        r"alt\[(?P<alo>[-\d.]+),(?P<ahi>[-\d.]+)\] \| baro max at t=(?P<tmax>\S+)s"
    )
    m = re.search(pat, line)
    assert m is not None, f"summary.txt line not understood: {line}"
    return m.groupdict()


# --------------------------------------------------------------------------------------
# Real dataflash logs
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ERLE_LOGS)
def test_erle_log_reproduces_summary(name):
    tel = load_telemetry(_data(ERLE / name))
    want = _summary_line(name)
    baro, gps = tel.baro, tel.gps
    assert baro is not None and gps is not None and tel.attitude is not None
    alt = baro.column("alt")
    # summary.txt prints with %.1f / %.0f / %.5f; compare the same text.
    got = {
        "n": str(len(baro)),
        "lo": f"{alt.min():.1f}",
        "hi": f"{alt.max():.1f}",
        "dur": f"{baro.end - baro.start:.0f}",
        "tmax": f"{baro.t[np.argmax(alt)] - baro.start:.0f}",
        "gn": str(len(gps)),
        "lat0": f"{gps.column('lat')[0]:.5f}",
        "lon0": f"{gps.column('lon')[0]:.5f}",
        "maxdist": f"{np.hypot(gps.column('east'), gps.column('north')).max():.0f}",
        "alo": f"{gps.column('alt').min():.1f}",
        "ahi": f"{gps.column('alt').max():.1f}",
    }
    assert got == want
    # Home is the first 3D fix (no HOME_POSITION in dataflash), so ENU starts at zero.
    assert tel.home is not None
    assert (tel.home.lat, tel.home.lon) == (gps.column("lat")[0], gps.column("lon")[0])
    np.testing.assert_allclose(gps.values[0, :3], 0.0, atol=1e-6)
    assert gps.columns == GPS_COLUMNS and baro.columns == BARO_COLUMNS
    # Pressure in hPa, plausible for 0-900 m MSL sites.
    assert 850.0 < baro.column("pressure").min() and baro.column("pressure").max() < 1050.0


def test_erle_attitude_is_radians_wrapped_and_deduplicated():
    from pymavlink import DFReader

    path = _data(ERLE / "pxf_copter_31-3-2015_83.BIN")
    log = DFReader.DFReader_binary(str(path))
    rows = []
    while (m := log.recv_match(type="ATT")) is not None:
        rows.append((m.TimeMS / 1e3, m.Roll, m.Pitch, m.Yaw))
    log.close()
    ref = np.array(rows)
    t_unique, first = np.unique(ref[:, 0], return_index=True)
    assert len(t_unique) < len(ref)  # this log repeats ATT records (743 of them)

    att = load_telemetry(path).attitude
    assert att is not None and att.columns == ATTITUDE_COLUMNS and att.angular == (0, 1, 2)
    np.testing.assert_array_equal(att.t, t_unique)
    expect = np.radians(ref[first, 1:])
    expect = np.angle(np.exp(1j * expect))  # yaw 0..360 deg -> (-pi, pi]
    np.testing.assert_allclose(att.values, expect, atol=1e-12)
    assert att.values[0, 2] == pytest.approx(np.radians(182.11 - 360.0))
    assert np.all(att.values[:, 2] > -np.pi) and np.all(att.values[:, 2] <= np.pi)


def test_erle_gps_uses_boot_clock_not_gps_week_time():
    # In these TimeMS-era logs GPS.TimeMS is the GPS time of week; GPS.T is the boot clock.
    tel = load_telemetry(_data(ERLE / "pxf_copter_5-12-2014_218.BIN"))
    assert tel.gps is not None and tel.baro is not None
    assert tel.gps.start == pytest.approx(72.474)
    assert abs(tel.gps.start - tel.baro.start) < 1.0 and abs(tel.gps.end - tel.baro.end) < 1.0


def test_erle_baro_and_gps_equal_pymavlink_raw_decode():
    """Sample by sample against pymavlink's own decode of a real log (summary.txt only has
    aggregates): BARO TimeMS [ms], Alt [m], Press [Pa]; GPS T (boot clock) [ms], Lat/Lng
    [deg], Alt [m MSL], NSats, HDop; only 3D fixes (Status >= 3)."""
    from pymavlink import DFReader

    path = _data(ERLE / "pxf_copter_31-3-2015_83.BIN")
    log = DFReader.DFReader_binary(str(path))
    baro_rows, gps_rows = [], []
    while (m := log.recv_match(type=["BARO", "GPS"])) is not None:
        if m.get_type() == "BARO":
            baro_rows.append((m.TimeMS, m.Alt, m.Press))
        elif m.Status >= 3:
            gps_rows.append((m.T, m.Lat, m.Lng, m.Alt, m.NSats, m.HDop))
    log.close()
    b, g = np.array(baro_rows), np.array(gps_rows)
    assert len(b) == 787 and len(g) == 377  # this log has no repeated stamps or bad values

    tel = load_telemetry(path)
    assert tel.baro is not None and tel.gps is not None
    np.testing.assert_allclose(tel.baro.t, b[:, 0] / 1000.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tel.baro.column("alt"), b[:, 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tel.baro.column("pressure"), b[:, 2] / 100.0, rtol=0, atol=1e-9)
    # A site ~520 m MSL: about 950-975 hPa, whatever the weather.
    assert 940.0 < tel.baro.column("pressure").mean() < 985.0
    np.testing.assert_allclose(tel.gps.t, g[:, 0] / 1000.0, rtol=0, atol=1e-9)
    for k, col in enumerate(("lat", "lon", "alt", "satellites", "hdop"), start=1):
        np.testing.assert_allclose(tel.gps.column(col), g[:, k], rtol=0, atol=1e-9, err_msg=col)


def _dumped(kind: str) -> list[dict[str, float]]:
    """Rows of one message type from mavlogdump's text output."""
    out = []
    for line in _data(FIXTURES / "pymavlink_test.BIN.py3.dumped").read_text().splitlines():
        m = re.match(r"^\S+ \S+: (\w+) \{(.*)\}$", line)
        if m and m.group(1) == kind:
            out.append({k: float(v) for k, v in (kv.split(" : ") for kv in m.group(2).split(", "))})
    return out


def test_pymavlink_test_bin_matches_reference_decode():
    tel = load_telemetry(_data(FIXTURES / "pymavlink_test.BIN"))
    assert tel.baro is not None and tel.gps is not None and tel.attitude is not None

    baro = _dumped("BARO")
    assert len(baro) == len(tel.baro) == 8
    np.testing.assert_allclose(tel.baro.t, [r["TimeUS"] / 1e6 for r in baro], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tel.baro.column("alt"), [r["Alt"] for r in baro], atol=1e-9)
    np.testing.assert_allclose(
        tel.baro.column("pressure"), [r["Press"] / 100.0 for r in baro], atol=1e-9
    )

    gps = [r for r in _dumped("GPS") if r["Status"] >= 3]
    assert len(gps) == len(tel.gps) == 5
    np.testing.assert_allclose(tel.gps.t, [r["TimeUS"] / 1e6 for r in gps], atol=1e-9)
    for col, key in [("lat", "Lat"), ("lon", "Lng"), ("alt", "Alt")]:
        np.testing.assert_allclose(tel.gps.column(col), [r[key] for r in gps], atol=1e-9)
    np.testing.assert_allclose(tel.gps.column("satellites"), [r["NSats"] for r in gps])
    np.testing.assert_allclose(tel.gps.column("hdop"), [r["HDop"] for r in gps], atol=1e-9)
    assert tel.home is not None and tel.home.lat == pytest.approx(-35.3626277, abs=1e-9)

    att = _dumped("ATT")
    assert len(att) == len(tel.attitude) == 24
    np.testing.assert_allclose(tel.attitude.t, [r["TimeUS"] / 1e6 for r in att], atol=1e-9)
    deg = np.array([[r["Roll"], r["Pitch"], r["Yaw"]] for r in att])
    np.testing.assert_allclose(
        tel.attitude.values, np.angle(np.exp(1j * np.radians(deg))), atol=1e-9
    )


def test_bin_numeric_baro_reference_recomputes_from_pressure():
    path = _data(FIXTURES / "pymavlink_test.BIN")
    logged = load_telemetry(path).baro
    ref = load_telemetry(path, baro_reference=1013.25).baro
    assert logged is not None and ref is not None
    p = ref.column("pressure")
    np.testing.assert_allclose(ref.column("alt"), pressure_altitude(p, 1013.25))
    assert ref.column("alt").mean() == pytest.approx(620.0, abs=15.0)  # 941 hPa in the ISA
    assert abs(logged.column("alt")).max() < 0.5  # as logged: about the ground calibration


# --------------------------------------------------------------------------------------
# The ISA formulas
# --------------------------------------------------------------------------------------
def test_isa_known_values_and_inverse(rng):
    # ISA table: 1000 m -> 898.76 hPa, 3000 m -> 701.12 hPa (p0 = 1013.25 hPa).
    assert pressure_at_altitude(1000.0, 1013.25) == pytest.approx(898.76, abs=0.02)
    assert pressure_at_altitude(3000.0, 1013.25) == pytest.approx(701.12, abs=0.05)
    assert pressure_altitude(1013.25, 1013.25) == 0.0
    h = rng.uniform(-200.0, 4000.0, 50)
    p_ref = rng.uniform(950.0, 1050.0)
    np.testing.assert_allclose(
        pressure_altitude(pressure_at_altitude(h, p_ref), p_ref), h, atol=1e-7
    )


# --------------------------------------------------------------------------------------
# Round trip through TlogWriter
# --------------------------------------------------------------------------------------
HOME = (47.3977, 8.5456, 488.0)  # lat, lon [deg], alt [m MSL]


def _flight(path: Path, rng: np.random.Generator, *, home: bool = True, fix_type: int = 3):
    """A 20 s synthetic flight at 50 Hz (baro, attitude), 5 Hz GPS, 2 Hz triggers."""
    n = 1000
    t = T0 + np.arange(n) * 0.02
    h = np.linspace(0.0, 30.0, n)  # climb [m]
    p_ref = 1009.0
    yaw = np.angle(np.exp(1j * (2.9 + np.arange(n) * 0.004)))  # crosses +pi -> -pi
    roll, pitch = rng.normal(0.0, 0.05, n), rng.normal(0.0, 0.05, n)
    lat = HOME[0] + np.cumsum(rng.normal(0.0, 2e-6, n))
    lon = HOME[1] + np.cumsum(rng.normal(0.0, 2e-6, n))
    gps_idx = np.arange(0, n, 10)
    with TlogWriter(path) as w:
        w.heartbeat(t[0])
        if home:
            w.home(t[0], *HOME)
        for i in range(n):
            w.baro(t[i], float(pressure_at_altitude(h[i], p_ref)), temp_c=21.5)
            w.attitude(t[i], roll[i], pitch[i], yaw[i])
            if i % 10 == 0:
                w.gps(
                    t[i] + 0.004,
                    lat[i],
                    lon[i],
                    HOME[2] + h[i],
                    h[i],
                    fix_type=fix_type,
                    satellites=9,
                    hdop=1.25,
                )
            if i % 25 == 0:
                w.camera_trigger(t[i] + 0.008, i // 25)
    return dict(
        t=t, h=h, p_ref=p_ref, yaw=yaw, roll=roll, pitch=pitch, lat=lat, lon=lon, gps_idx=gps_idx
    )


def test_tlog_round_trip_values(tmp_path, rng):
    path = tmp_path / "telemetry.tlog"
    f = _flight(path, rng)
    tel = load_telemetry(path)
    assert tel.source == path
    baro, att, gps = tel.baro, tel.attitude, tel.gps
    assert baro is not None and att is not None and gps is not None

    # Record stamps: unix microseconds, low two bits cleared (4 us resolution).
    np.testing.assert_allclose(baro.t, f["t"], atol=5e-6)
    # press_abs is a float32 in hPa: ~0.5 mm of altitude resolution near 1000 hPa.
    np.testing.assert_allclose(baro.column("alt"), f["h"], atol=3e-3)
    np.testing.assert_allclose(
        baro.column("pressure"), pressure_at_altitude(f["h"], f["p_ref"]), rtol=1e-6
    )
    assert baro.column("alt")[0] == 0.0  # "first": z = 0 at the first sample

    np.testing.assert_allclose(att.column("roll"), f["roll"], atol=1e-6)
    np.testing.assert_allclose(att.column("pitch"), f["pitch"], atol=1e-6)
    np.testing.assert_allclose(
        np.angle(np.exp(1j * (att.column("yaw") - f["yaw"]))), 0.0, atol=1e-6
    )

    gi = f["gps_idx"]
    assert len(gps) == len(gi)
    np.testing.assert_allclose(gps.t, f["t"][gi] + 0.004, atol=5e-6)
    np.testing.assert_allclose(gps.column("lat"), f["lat"][gi], atol=1e-7)
    np.testing.assert_allclose(gps.column("lon"), f["lon"][gi], atol=1e-7)
    np.testing.assert_allclose(gps.column("alt"), HOME[2] + f["h"][gi], atol=1e-3)
    # GPS_RAW_INT is preferred: it carries satellites and HDOP.
    assert np.all(gps.column("satellites") == 9)
    np.testing.assert_allclose(gps.column("hdop"), 1.25)

    assert tel.home is not None
    np.testing.assert_allclose(tel.home.as_tuple(), HOME, atol=1e-7)
    enu = geodetic_to_enu(gps.column("lat"), gps.column("lon"), gps.column("alt"), HOME)
    np.testing.assert_allclose(gps.values[:, :3], enu, atol=1e-9)
    # 1e-6 deg of latitude is 0.111 m; up is the climb.
    north_expect = (f["lat"][gi] - HOME[0]) * 111_200.0
    assert np.all(abs(gps.column("north") - north_expect) <= 0.05 + 0.002 * abs(north_expect))
    np.testing.assert_allclose(gps.column("up"), f["h"][gi], atol=2e-3)

    np.testing.assert_allclose(tel.camera_triggers, f["t"][::25] + 0.008, atol=5e-6)
    assert tel.start == pytest.approx(T0, abs=1e-5)
    assert tel.duration == pytest.approx(f["t"][-1] - T0, abs=1e-5)  # the last baro sample


def test_tlog_interpolation_and_yaw_wrap(tmp_path, rng):
    path = tmp_path / "telemetry.tlog"
    f = _flight(path, rng)
    tel = load_telemetry(path)
    att, baro = tel.attitude, tel.baro
    assert att is not None and baro is not None
    yaw = att.column("yaw")
    assert np.all(yaw > -np.pi) and np.all(yaw <= np.pi)
    k = int(np.flatnonzero(np.diff(yaw) < -np.pi)[0])  # the +pi -> -pi step
    mid = 0.5 * (att.t[k] + att.t[k + 1])
    y = att.at([mid])[0, 2]
    # Interpolated on the circle: near +-pi, not near 0 as a naive average would give.
    truth = 2.9 + (k + 0.5) * 0.004
    assert abs(np.angle(np.exp(1j * (y - truth)))) < 1e-5
    # Baro interpolates linearly between samples; NaN outside the log.
    q = 0.5 * (baro.t[100] + baro.t[101])
    assert baro.at(q)[0, 0] == pytest.approx(0.5 * (f["h"][100] + f["h"][101]), abs=3e-3)
    assert np.all(np.isnan(baro.at([baro.start - 1.0, baro.end + 1.0])))


def test_tlog_numeric_baro_reference(tmp_path, rng):
    path = tmp_path / "telemetry.tlog"
    f = _flight(path, rng)
    baro = load_telemetry(path, baro_reference=1013.25).baro
    assert baro is not None
    offset = pressure_altitude(f["p_ref"], 1013.25)  # the flight's 1009 hPa ground sits ~35 m up
    assert 30.0 < offset < 40.0
    # ISA: h_a = offset + (p_b/p_a)^0.190263 * h_b for references p_a, p_b.
    scale = (f["p_ref"] / 1013.25) ** ISA_EXPONENT
    np.testing.assert_allclose(baro.column("alt"), offset + scale * f["h"], atol=3e-3)
    with pytest.raises(ValueError, match="baro_reference"):
        load_telemetry(path, baro_reference="sea level")
    with pytest.raises(ValueError, match="baro_reference"):
        load_telemetry(path, baro_reference=-5.0)


def test_tlog_home_defaults_to_first_fix_and_no_fix_falls_back(tmp_path, rng):
    path = tmp_path / "nohome.tlog"
    f = _flight(path, rng, home=False)
    tel = load_telemetry(path)
    assert tel.home is not None and tel.gps is not None
    assert tel.home.lat == pytest.approx(f["lat"][0], abs=1e-7)
    np.testing.assert_allclose(tel.gps.values[0, :3], 0.0, atol=1e-9)

    # No 3D fix in GPS_RAW_INT: the filtered GLOBAL_POSITION_INT is used, without sats/HDOP.
    path2 = tmp_path / "nofix.tlog"
    _flight(path2, rng, fix_type=2)
    tel2 = load_telemetry(path2)
    assert tel2.gps is not None and len(tel2.gps) == 100
    assert np.all(np.isnan(tel2.gps.column("satellites")))
    assert np.all(np.isnan(tel2.gps.column("hdop")))


def test_tlog_missing_kinds_are_none(tmp_path):
    path = tmp_path / "baro_only.tlog"
    with TlogWriter(path) as w:
        w.heartbeat(T0)
        for i in range(20):
            w.baro(T0 + 0.1 * i, 1000.0 - 0.01 * i)
    tel = load_telemetry(path)
    assert tel.attitude is None and tel.gps is None and tel.home is None
    assert tel.baro is not None and len(tel.baro) == 20 and len(tel.camera_triggers) == 0

    path2 = tmp_path / "heartbeats.tlog"
    with TlogWriter(path2) as w:
        for i in range(20):
            w.heartbeat(T0 + i)
    with pytest.raises(TelemetryError, match="no usable"):
        load_telemetry(path2)


def test_tlog_duplicates_unsorted_and_foreign_sources(tmp_path):
    a, b, c = tmp_path / "a.tlog", tmp_path / "b.tlog", tmp_path / "c.tlog"
    with TlogWriter(a) as w:  # the vehicle, second half of the flight
        for i in range(50, 100):
            w.baro(T0 + 0.1 * i, 1000.0 - 0.01 * i)
            w.baro(T0 + 0.1 * i, 900.0)  # a repeated stamp: the first sample is kept
    with TlogWriter(b) as w:  # the vehicle, first half
        for i in range(50):
            w.baro(T0 + 0.1 * i, 1000.0 - 0.01 * i)
    with TlogWriter(c, system_id=7, component_id=154) as w:  # another system, fewer frames
        for i in range(30):
            w.baro(T0 + 0.1 * i + 0.05, 500.0)
    path = tmp_path / "joined.tlog"
    path.write_bytes(a.read_bytes() + c.read_bytes() + b.read_bytes())
    baro = load_telemetry(path).baro
    assert baro is not None and len(baro) == 100
    assert np.all(np.diff(baro.t) > 0)
    np.testing.assert_allclose(baro.column("pressure"), 1000.0 - 0.01 * np.arange(100), atol=1e-4)


def test_writer_rejects_time_going_backwards_and_bad_values(tmp_path):
    with TlogWriter(tmp_path / "x.tlog") as w:
        w.baro(T0 + 1.0, 1000.0)
        w.attitude(T0 + 1.0, 0.0, 0.0, 0.0)  # equal stamps are fine
        with pytest.raises(ValueError, match="nondecreasing"):
            w.attitude(T0 + 0.5, 0.0, 0.0, 0.0)
        with pytest.raises(ValueError, match="press_hpa"):
            w.baro(T0 + 2.0, -1.0)
        with pytest.raises(ValueError, match="lat_deg"):
            w.gps(T0 + 2.0, 91.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="closed"):
        w.baro(T0 + 3.0, 1000.0)


def test_writer_frames_are_mavlink2_with_boot_time(tmp_path):
    from pymavlink import mavutil

    path = tmp_path / "x.tlog"
    with TlogWriter(path, system_id=3, component_id=1) as w:
        w.heartbeat(T0 + 10.0)
        w.attitude(T0 + 12.5, 0.1, 0.2, 0.3)
    raw = path.read_bytes()
    assert raw[8] == 0xFD  # MAVLink 2 start marker after the 8-byte stamp
    assert int.from_bytes(raw[:8], "big") == int((T0 + 10.0) * 1e6) & ~3
    log = mavutil.mavlogfile(str(path))
    m = log.recv_match(type="ATTITUDE")
    log.close()
    assert m is not None and m.get_srcSystem() == 3 and m.time_boot_ms == 2500
    assert m._timestamp == pytest.approx(T0 + 12.5, abs=5e-6)


def test_tlog_decoded_independently_by_pymavlink(tmp_path):
    """The writer's frames decoded by pymavlink alone, in MAVLink's units, and the reader's
    output against those raw fields converted here by hand: a unit error made the same way
    in writer and reader (which the round trip above cannot see) fails here.

    GPS_RAW_INT: lat/lon [degE7], alt [mm MSL], eph [cm, HDOP x 100]; SCALED_PRESSURE:
    press_abs [hPa], temperature [cdegC].
    """
    from pymavlink import mavutil

    path = tmp_path / "flight.tlog"
    fixes = [  # lat, lon [deg], alt [m MSL]
        (47.3977123, 8.5456789, 488.123),
        (47.3987123, 8.5456789, 498.123),  # 0.001 deg north, 10 m up
        (47.3977123, 8.5466789, 488.123),  # 0.001 deg east
    ]
    press = [1013.25, 898.76, 954.61]  # [hPa]: the US standard atmosphere at 0, 1000, 500 m
    temps = [21.5, -3.25, 8.0]  # [degC]
    with TlogWriter(path) as w:
        w.heartbeat(T0)
        for i in range(3):
            w.baro(T0 + i, press[i], temp_c=temps[i])
            w.gps(T0 + i + 0.5, *fixes[i], fixes[i][2] - 488.123, satellites=9, hdop=1.25)

    conn = mavutil.mavlink_connection(str(path))
    raw_gps, raw_baro = [], []
    while (m := conn.recv_match(type=["GPS_RAW_INT", "SCALED_PRESSURE"])) is not None:
        (raw_gps if m.get_type() == "GPS_RAW_INT" else raw_baro).append(m)
    conn.close()

    # What is on the wire, by the MAVLink definitions.
    assert [m.lat for m in raw_gps] == [473977123, 473987123, 473977123]
    assert [m.lon for m in raw_gps] == [85456789, 85456789, 85466789]
    assert [m.alt for m in raw_gps] == [488123, 498123, 488123]
    assert [(m.fix_type, m.satellites_visible, m.eph) for m in raw_gps] == [(3, 9, 125)] * 3
    assert [m.temperature for m in raw_baro] == [2150, -325, 800]
    np.testing.assert_allclose([m.press_abs for m in raw_baro], press, rtol=1e-7)  # float32
    np.testing.assert_allclose([m._timestamp for m in raw_baro], T0 + np.arange(3), atol=5e-6)

    tel = load_telemetry(path, baro_reference=1013.25)
    gps, baro = tel.gps, tel.baro
    assert gps is not None and baro is not None
    np.testing.assert_allclose(gps.t, [m._timestamp for m in raw_gps], rtol=0, atol=1e-9)
    np.testing.assert_allclose(gps.column("lat"), [m.lat / 1e7 for m in raw_gps], atol=1e-12)
    np.testing.assert_allclose(gps.column("lon"), [m.lon / 1e7 for m in raw_gps], atol=1e-12)
    np.testing.assert_allclose(gps.column("alt"), [m.alt / 1000 for m in raw_gps], atol=1e-9)
    np.testing.assert_allclose(gps.column("hdop"), [m.eph / 100 for m in raw_gps])
    # ENU about the first fix: a degree of latitude is 111132.954 - 559.822 cos 2phi
    # + 1.175 cos 4phi metres, of longitude 111412.84 cos phi - 93.5 cos 3phi + 0.118 cos 5phi.
    phi = np.radians(47.3977123)
    m_lat = 111132.954 - 559.822 * np.cos(2 * phi) + 1.175 * np.cos(4 * phi)
    m_lon = 111412.84 * np.cos(phi) - 93.5 * np.cos(3 * phi) + 0.118 * np.cos(5 * phi)
    enu = np.array([[0.0, 0.0, 0.0], [0.0, 0.001 * m_lat, 10.0], [0.001 * m_lon, 0.0, 0.0]])
    np.testing.assert_allclose(gps.values[:, :3], enu, atol=0.02)  # curvature: ~1 mm

    np.testing.assert_allclose(baro.t, [m._timestamp for m in raw_baro], rtol=0, atol=1e-9)
    np.testing.assert_allclose(baro.column("pressure"), [m.press_abs for m in raw_baro])
    by_hand = [44330.77 * (1.0 - (m.press_abs / 1013.25) ** 0.190263) for m in raw_baro]
    np.testing.assert_allclose(baro.column("alt"), by_hand, rtol=0, atol=1e-6)
    np.testing.assert_allclose(baro.column("alt"), [0.0, 1000.0, 500.0], atol=0.5)


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------
def _expect_error(path: Path, match: str) -> None:
    with pytest.raises(TelemetryError, match=match) as e:
        load_telemetry(path)
    assert str(path) in str(e.value)
    assert "\n" not in str(e.value)


def test_missing_empty_and_wrong_extension(tmp_path):
    _expect_error(tmp_path / "nope.tlog", "no such file")
    (tmp_path / "empty.tlog").write_bytes(b"")
    _expect_error(tmp_path / "empty.tlog", "empty")
    (tmp_path / "empty.bin").write_bytes(b"")
    _expect_error(tmp_path / "empty.bin", "empty")
    (tmp_path / "log.ulg").write_bytes(b"ULog\x01\x12")
    _expect_error(tmp_path / "log.ulg", "extension")
    _expect_error(tmp_path, "not a file")


@pytest.mark.parametrize("ext", [".tlog", ".bin", ".BIN"])
@pytest.mark.parametrize("size", [7, 300, 200_000])
def test_random_bytes_are_an_error(tmp_path, rng, ext, size):
    path = tmp_path / f"random{ext}"
    path.write_bytes(rng.bytes(size))
    _expect_error(path, "no usable")


def test_text_file_and_wrong_format_are_errors(tmp_path):
    (tmp_path / "notes.tlog").write_text("this is not a log\n" * 50)
    _expect_error(tmp_path / "notes.tlog", "no usable")
    tlog = tmp_path / "real.tlog"
    with TlogWriter(tlog) as w:
        w.baro(T0, 1000.0)
    (tmp_path / "real_tlog.bin").write_bytes(tlog.read_bytes())
    _expect_error(tmp_path / "real_tlog.bin", "no usable")


def test_truncated_real_logs(tmp_path):
    full = _data(ERLE / BIGGEST).read_bytes()
    head = tmp_path / "head.BIN"
    head.write_bytes(full[:1000])  # only format definitions survive
    _expect_error(head, "no usable")
    half = tmp_path / "half.BIN"
    half.write_bytes(full[: len(full) // 2])
    tel = load_telemetry(half)
    assert tel.baro is not None and 1000 < len(tel.baro) < 3350

    tlog = tmp_path / "t.tlog"
    with TlogWriter(tlog) as w:
        for i in range(10):
            w.baro(T0 + i, 1000.0)
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(tlog.read_bytes()[:20])  # inside the first frame
    _expect_error(cut, "no usable")


def test_corrupt_bytes_mid_file_are_skipped(tmp_path, rng, capfd):
    full = bytearray(_data(ERLE / BIGGEST).read_bytes())
    # 200 bursts of 50 random bytes: some land on message type bytes, which stop
    # pymavlink's index; the header scan after it recovers the rest.
    for _ in range(200):
        i = int(rng.integers(5000, len(full) - 100))
        full[i : i + 50] = rng.bytes(50)
    path = tmp_path / "corrupt.BIN"
    path.write_bytes(bytes(full))
    tel = load_telemetry(path)
    assert tel.baro is not None and tel.gps is not None and tel.attitude is not None
    assert len(tel.baro) > 0.95 * 3350 and len(tel.gps) > 0.95 * 1816
    assert -1.0 < tel.baro.column("alt").min() and tel.baro.column("alt").max() < 16.0
    out = capfd.readouterr()
    assert "bad header" not in out.out + out.err  # pymavlink's per-byte complaints are hidden

    tlog = tmp_path / "t.tlog"
    _flight(tlog, rng)
    raw = bytearray(tlog.read_bytes())
    for _ in range(50):
        i = int(rng.integers(0, len(raw) - 20))
        raw[i : i + 20] = rng.bytes(20)
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(bytes(raw))
    tel2 = load_telemetry(bad)
    assert tel2.baro is not None and len(tel2.baro) > 800
    assert np.all(np.diff(tel2.baro.t) > 0)


# --------------------------------------------------------------------------------------
# GPS velocity
# --------------------------------------------------------------------------------------
def test_bin_gps_velocity_matches_reference_decode():
    tel = load_telemetry(_data(FIXTURES / "pymavlink_test.BIN"))
    gps = [r for r in _dumped("GPS") if r["Status"] >= 3]
    v = tel.gps_velocity
    assert v is not None and v.columns == GPS_VELOCITY_COLUMNS and len(v) == len(gps)
    np.testing.assert_allclose(v.t, [r["TimeUS"] / 1e6 for r in gps], atol=1e-9)
    # Spd over ground [m/s] along GCrs [deg clockwise from north]; VZ [m/s] is down.
    crs = np.radians([r["GCrs"] for r in gps])
    spd = np.array([r["Spd"] for r in gps])
    np.testing.assert_allclose(v.column("east"), spd * np.sin(crs), atol=1e-6)
    np.testing.assert_allclose(v.column("north"), spd * np.cos(crs), atol=1e-6)
    np.testing.assert_allclose(v.column("up"), [-r["VZ"] for r in gps], atol=1e-6)
    np.testing.assert_allclose(np.hypot(v.column("east"), v.column("north")), spd, atol=1e-6)


def _velocity_flight(path: Path, rng: np.random.Generator, raw_only: bool = False):
    """5 Hz fixes with known NED velocities [m/s]; ``raw_only``: GPS_RAW_INT alone."""
    n = 40
    t = T0 + np.arange(n) * 0.2
    vel_ned = rng.uniform(-8.0, 8.0, (n, 3))
    with TlogWriter(path) as w:
        w.home(t[0], *HOME)
        for i in range(n):
            w.gps(t[i], HOME[0], HOME[1] + 1e-6 * i, HOME[2], 0.0, vel_ned=tuple(vel_ned[i]))
    if raw_only:  # drop the GLOBAL_POSITION_INT frames (msgid 33) by rewriting the records
        from pymavlink import mavutil

        keep = bytearray()
        conn = mavutil.mavlogfile(str(path))
        while (m := conn.recv_msg()) is not None:
            if m.get_type() != "GLOBAL_POSITION_INT":
                keep += int(m._timestamp * 1e6).to_bytes(8, "big") + m.get_msgbuf()
        conn.close()
        path.write_bytes(bytes(keep))
    return t, vel_ned


def test_tlog_gps_velocity_units_against_pymavlink_decode(tmp_path, rng):
    from pymavlink import mavutil

    path = tmp_path / "telemetry.tlog"
    t, vel_ned = _velocity_flight(path, rng)
    v = load_telemetry(path).gps_velocity
    assert v is not None and v.columns == GPS_VELOCITY_COLUMNS and len(v) == len(t)
    np.testing.assert_allclose(v.t, t, atol=5e-6)
    # Independently: pymavlink's own decode of GLOBAL_POSITION_INT, vx/vy/vz in cm/s NED.
    conn = mavutil.mavlogfile(str(path))
    raw = []
    while (m := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        raw.append((m.vx, m.vy, m.vz))
    conn.close()
    raw_ned = np.array(raw, float) / 100.0
    np.testing.assert_allclose(raw_ned, vel_ned, atol=0.006)  # cm/s integers
    np.testing.assert_allclose(v.values, raw_ned[:, [1, 0, 2]] * [1.0, 1.0, -1.0], atol=1e-12)


def test_tlog_gps_velocity_from_gps_raw_int_is_horizontal(tmp_path, rng):
    path = tmp_path / "telemetry.tlog"
    t, vel_ned = _velocity_flight(path, rng, raw_only=True)
    tel = load_telemetry(path)
    v = tel.gps_velocity
    assert tel.gps is not None and v is not None and len(v) == len(t)
    # vel [cm/s] and cog [cdeg]: course resolution 0.01° at up to ~11 m/s.
    np.testing.assert_allclose(v.column("east"), vel_ned[:, 1], atol=0.01)
    np.testing.assert_allclose(v.column("north"), vel_ned[:, 0], atol=0.01)
    assert np.all(np.isnan(v.column("up")))
