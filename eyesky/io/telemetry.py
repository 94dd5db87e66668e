"""Read a flight log into :class:`eyesky.records.Telemetry`: MAVLink .tlog or dataflash .bin.

Clocks (FORMATS.md): a .tlog is on the unix clock of its record stamps (``msg._timestamp``,
the time the ground station received each frame); a .bin is on the autopilot's boot clock,
``TimeUS / 1e6`` (``TimeMS / 1e3`` in old logs that have only TimeMS).

What is read
------------
.tlog (pymavlink's mmap log reader, which indexes the file once and then jumps to the wanted
frames; corrupt bytes are skipped by pymavlink's robust parser):

- ``SCALED_PRESSURE``: ``press_abs`` [hPa] -> altitude above the reference pressure by the ISA
  standard atmosphere (:func:`pressure_altitude`).
- ``ATTITUDE``: roll, pitch, yaw [rad], body FRD w.r.t. NED.
- ``GPS_RAW_INT`` (3D fixes only, ``fix_type >= 3``), or where a log has no 3D fix in
  GPS_RAW_INT, ``GLOBAL_POSITION_INT``.  GPS_RAW_INT is preferred because it is the receiver's
  own fix, with a fix type, satellite count and HDOP; GLOBAL_POSITION_INT is the autopilot's
  filtered estimate, has no fix field (a zero lat/lon there means "no position" and is
  dropped) and no satellites/HDOP (NaN in the output).
- GPS velocity: ``GLOBAL_POSITION_INT`` ``vx``/``vy``/``vz`` [cm/s, NED] -> ENU [m/s] (3D, at
  every message); where a log has none, ``GPS_RAW_INT`` ``vel`` [cm/s] and ``cog`` [cdeg from
  north] (horizontal only: "up" is NaN; unknown 65535 values dropped).  Zero lat/lon rows of
  GLOBAL_POSITION_INT carry no velocity either and are dropped.
- ``HOME_POSITION``: the world origin (the last one in the log: home is re-set at arming,
  and an earlier one may predate it).
- ``CAMERA_TRIGGER``: record stamps of the triggers.
- The camera gimbal, where the log has it: ``GIMBAL_DEVICE_ATTITUDE_STATUS`` (the gimbal
  device's quaternion ``q`` (w, x, y, z), Z-Y-X Euler; its yaw in the earth frame where
  ``flags`` has YAW_IN_EARTH_FRAME (64), or, without either frame flag, YAW_LOCK (16); else
  relative to the vehicle's heading), else ArduPilot's ``MOUNT_STATUS`` (``pointing_a/b/c``:
  pitch, roll, yaw [cdeg]; roll and pitch earth-referenced, yaw relative to the heading).

A .tlog may hold frames from several systems (a GCS, a gimbal, a companion computer); each
kind is read from the one (system, component) that sent most of that kind.

.bin (pymavlink's DFReader, which also indexes the file and jumps to the wanted messages):

- ``BARO``: ``Alt`` [m] as logged (relative to the ground pressure the autopilot calibrated
  at arming), ``Press`` [Pa] -> hPa.  Only instance 0 where messages carry an ``I`` field.
- ``ATT``: Roll, Pitch, Yaw in DEGREES in dataflash -> radians, wrapped to (-pi, pi].
- ``GPS``: ``Status >= 3`` is a 3D fix; Lat/Lng [deg] (DFReader scales the 1e7 integers; raw
  integers are rescaled if a reader ever hands them over), Alt [m MSL], NSats, HDop.  Old
  (TimeMS-era) logs stamp GPS with the GPS time of week in ``TimeMS`` and put the boot time
  in ``T``: ``T`` is used there.  Velocity from the same messages: ``Spd`` [m/s] over ground,
  ``GCrs`` [deg from north], ``VZ`` [m/s, down] -> ENU [m/s] ("up" NaN without ``VZ``).
- ``CAM``: camera trigger times, where they carry a boot-clock stamp.
- ``MNT`` (ArduPilot 4.3+; instance 0), else ``GIMB`` where it has the same fields: the
  mount's ``Roll``, ``Pitch`` [deg, earth frame] and yaw [deg]: ``YawB`` (relative to the
  heading), else ``YawE`` (earth frame), else ``Yaw`` (taken as relative); none: 0 (a
  two-axis gimbal turns with the vehicle).

The gimbal's angles become :attr:`~eyesky.records.Telemetry.gimbal`: roll and pitch about the
horizon and yaw relative to the vehicle's heading (FORMATS.md mount mode ``gimbal``); an
earth-frame yaw is made relative with the vehicle's yaw (``ATTITUDE`` / ``ATT``) at the same
time, and dropped where the log has no attitude then.

Every kind is cleaned the same way: non-finite samples and values outside physical ranges
dropped (dataflash has no checksums, so a corrupt payload behind an intact header decodes to
anything; in-range corruption cannot be told from data), sorted by time, repeated stamps
dropped (the first sample kept), since :class:`~eyesky.records.TimeSeries` needs strictly
increasing times.  DFReader stops indexing a .bin at the first corrupt message type byte;
the rest of such a log is recovered by a header scan (:func:`_salvage_tail`).  pymavlink's
per-byte complaints about corrupt data are kept off the console (``sys.stdout``/``stderr``
are redirected while it reads, so this is not thread-safe with respect to console output).

GPS is turned into ENU metres about home (:func:`eyesky.frames.geodetic_to_enu`) here, so
nothing downstream sees degrees for positions.  Home is HOME_POSITION if present, else the
first 3D fix.

Bad input (a missing, empty, unreadable or truncated file with nothing usable in it, an
unknown extension) raises :class:`~eyesky.errors.TelemetryError` naming the file.  A log that
lacks some kinds returns None for them; a log with none of baro, attitude and GPS is an error.
"""

from __future__ import annotations

import contextlib
import functools
import io
import logging
import math
import struct
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from eyesky.errors import TelemetryError
from eyesky.frames import geodetic_to_enu
from eyesky.records import Array, GeoPoint, Telemetry, TimeSeries

logger = logging.getLogger(__name__)

__all__ = [
    "ATTITUDE_COLUMNS",
    "BARO_COLUMNS",
    "GPS_COLUMNS",
    "GPS_VELOCITY_COLUMNS",
    "GIMBAL_COLUMNS",
    "ISA_EXPONENT",
    "ISA_LAPSE_K_PER_M",
    "ISA_SCALE_HEIGHT_M",
    "ISA_T0_K",
    "load_telemetry",
    "pressure_altitude",
    "pressure_at_altitude",
]

BARO_COLUMNS: tuple[str, ...] = ("alt", "pressure")
ATTITUDE_COLUMNS: tuple[str, ...] = ("roll", "pitch", "yaw")
GPS_COLUMNS: tuple[str, ...] = ("east", "north", "up", "lat", "lon", "alt", "satellites", "hdop")
GPS_VELOCITY_COLUMNS: tuple[str, ...] = ("east", "north", "up")
GIMBAL_COLUMNS: tuple[str, ...] = ("roll", "pitch", "yaw")

# --------------------------------------------------------------------------------------
# The ISA standard atmosphere (troposphere), the one place these formulas live.
# --------------------------------------------------------------------------------------
#: Sea-level temperature of the ISA [K].
ISA_T0_K = 288.15
#: Temperature lapse rate of the ISA troposphere [K/m].
ISA_LAPSE_K_PER_M = 0.0065
#: R·L / (g·M) for dry air [-].
ISA_EXPONENT = 0.190263
#: T0 / L [m].
ISA_SCALE_HEIGHT_M = 44330.77


def pressure_altitude(press_hpa: ArrayLike, p_ref_hpa: float) -> Array:
    """Altitude above the reference pressure by the ISA: ``h = 44330.77 (1 - (p/p_ref)^0.190263)``.

    ``press_hpa``: (N,) or scalar pressure [hPa]; ``p_ref_hpa``: the pressure at h = 0 [hPa].
    Returns h [m], the same shape as ``press_hpa`` (a 0-d array for a scalar).
    """
    p = np.asarray(press_hpa, dtype=float)
    return ISA_SCALE_HEIGHT_M * (1.0 - np.power(p / float(p_ref_hpa), ISA_EXPONENT))


def pressure_at_altitude(h_m: ArrayLike, p_ref_hpa: float) -> Array:
    """Inverse of :func:`pressure_altitude`: ``p = p_ref (1 - h/44330.77)^(1/0.190263)`` [hPa].

    ``h_m``: (N,) or scalar altitude above the reference [m]; ``p_ref_hpa`` [hPa].
    """
    h = np.asarray(h_m, dtype=float)
    return float(p_ref_hpa) * np.power(1.0 - h / ISA_SCALE_HEIGHT_M, 1.0 / ISA_EXPONENT)


# --------------------------------------------------------------------------------------
# The reader
# --------------------------------------------------------------------------------------
_TLOG_TYPES = (
    "SCALED_PRESSURE",
    "ATTITUDE",
    "GPS_RAW_INT",
    "GLOBAL_POSITION_INT",
    "HOME_POSITION",
    "CAMERA_TRIGGER",
    "GIMBAL_DEVICE_ATTITUDE_STATUS",
    "MOUNT_STATUS",
)
_BIN_TYPES = ("BARO", "ATT", "GPS", "CAM", "MNT", "GIMB")
#: GIMBAL_DEVICE_FLAGS bits that say which frame the gimbal's yaw is in (MAVLink common).
_YAW_LOCK, _YAW_IN_VEHICLE_FRAME, _YAW_IN_EARTH_FRAME = 16, 32, 64
_Getter = Callable[[str], Any]
_UINT16_UNKNOWN = 65535  # MAVLink's "unknown" for uint16 fields (vel, cog, eph)
BoolArray = NDArray[np.bool_]
#: Physical ranges outside which a sample is corrupt.
_PRESS_RANGE_HPA = (1.0, 1200.0)
_ALT_ABS_MAX_M = 20_000.0  # barometric altitude about the reference
_GPS_ALT_RANGE_M = (-1_000.0, 50_000.0)  # MSL
_VEL_MAX_MPS = 150.0  # faster than any multicopter: a corrupt sample
_T_MAX_S = 1e10  # later than 2286 on the unix clock, or 300 years of boot time
#: GPS clocks further than this from the baro/attitude span cannot be aligned with them [s].
_CLOCK_SLACK_S = 60.0


@dataclass
class _Raw:
    """Samples as read, before cleaning; lists of per-sample tuples."""

    baro_t: list[float] = field(default_factory=list)
    baro_alt: list[float] = field(default_factory=list)  # [m]; empty when computed from pressure
    baro_press: list[float] = field(default_factory=list)  # [hPa]
    att_t: list[float] = field(default_factory=list)
    att: list[tuple[float, float, float]] = field(default_factory=list)  # [rad]
    gps_t: list[float] = field(default_factory=list)
    gps: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    vel_t: list[float] = field(default_factory=list)
    vel: list[tuple[float, float, float]] = field(default_factory=list)  # ENU [m/s]
    home: GeoPoint | None = None
    triggers: list[float] = field(default_factory=list)
    gimbal_t: list[float] = field(default_factory=list)
    gimbal: list[tuple[float, float, float, float]] = field(default_factory=list)  # r, p, y, earth
    gimbal_source: str = ""
    notes: list[str] = field(default_factory=list)


def load_telemetry(path: str | Path, baro_reference: str | float = "first") -> Telemetry:
    """Read a .tlog or .bin flight log (see the module docstring for what is read).

    ``baro_reference``: ``"first"`` puts z = 0 at the first pressure sample (a .tlog), or
    keeps the logged ``BARO.Alt`` (a .bin, whose zero is the autopilot's ground calibration);
    a number is the reference pressure [hPa] and the altitude is recomputed from the pressure
    by :func:`pressure_altitude` for either format.

    Returns times on the log's own clock [s].  Raises :class:`TelemetryError` for a file that
    cannot be read or holds no barometer, attitude or GPS samples, ``ValueError`` for a bad
    ``baro_reference``.
    """
    p_ref = _check_reference(baro_reference)
    p = Path(path)
    if not p.exists():
        raise TelemetryError(p, "no such file")
    if not p.is_file():
        raise TelemetryError(p, "not a file")
    ext = p.suffix.lower()
    if ext not in (".tlog", ".bin"):
        raise TelemetryError(
            p, f"unknown telemetry log extension {p.suffix!r} (expected .tlog or .bin)"
        )
    try:
        size = p.stat().st_size
    except OSError as e:
        raise TelemetryError(p, f"cannot read: {e.strerror or e}") from e
    if size == 0:
        raise TelemetryError(p, "empty file")

    what = "MAVLink .tlog log" if ext == ".tlog" else "dataflash .bin log"
    try:
        raw = _read_tlog(p) if ext == ".tlog" else _read_bin(p)
    except TelemetryError:
        raise
    except OSError as e:
        raise TelemetryError(p, f"cannot read: {e.strerror or e}") from e
    except Exception as e:  # pymavlink raises anything from struct.error to IndexError
        detail = (str(e).splitlines() or [""])[0]
        raise TelemetryError(p, f"cannot parse as a {what} ({type(e).__name__}: {detail})") from e
    return _build(p, raw, p_ref, tlog=ext == ".tlog", what=what)


def _check_reference(baro_reference: str | float) -> float | None:
    """``"first"`` -> None; a positive pressure [hPa] -> float; anything else ValueError."""
    if isinstance(baro_reference, str):
        if baro_reference == "first":
            return None
        raise ValueError(
            f"baro_reference must be 'first' or a pressure in hPa, not {baro_reference!r}"
        )
    if isinstance(baro_reference, bool) or not isinstance(baro_reference, int | float):
        raise ValueError(
            f"baro_reference must be 'first' or a pressure in hPa, not {baro_reference!r}"
        )
    ref = float(baro_reference)
    if not (math.isfinite(ref) and ref > 0.0):
        raise ValueError(f"baro_reference must be a positive pressure in hPa, got {ref}")
    return ref


# -- .tlog ------------------------------------------------------------------------------
def _read_tlog(path: Path) -> _Raw:
    from pymavlink import mavutil

    raw = _Raw()
    sink = _Discard()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        # The mmap reader indexes the file and then jumps to the wanted frames; it gives up
        # on some corrupt or truncated files, which the sequential reader then reads.
        # Both are built directly, not by mavlink_connection(): that would run a path
        # containing "/bin/" as a program and take one containing ":" for a UDP address.
        try:
            rows = _tlog_rows(mavutil.mavmmaplog(str(path)))
        except Exception as e:
            raw.notes.append(
                f"mmap tlog reader failed ({type(e).__name__}: {e}); read sequentially"
            )
            rows = _tlog_rows(mavutil.mavlogfile(str(path), robust_parsing=True))
    for typ in _TLOG_TYPES:
        rows[typ] = _dominant_source(rows[typ], typ, raw)

    for _, t, m in rows["SCALED_PRESSURE"]:
        raw.baro_t.append(t)
        raw.baro_press.append(float(m.press_abs))
    for _, t, m in rows["ATTITUDE"]:
        raw.att_t.append(t)
        raw.att.append((float(m.roll), float(m.pitch), float(m.yaw)))

    for _, t, m in rows["GPS_RAW_INT"]:
        if m.fix_type < 3 or (m.lat == 0 and m.lon == 0):
            continue
        sats = float(m.satellites_visible) if m.satellites_visible != 255 else math.nan
        hdop = m.eph / 100.0 if m.eph != 65535 else math.nan
        raw.gps_t.append(t)
        raw.gps.append((m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, sats, hdop))
    if not raw.gps and rows["GLOBAL_POSITION_INT"]:
        raw.notes.append("GPS from GLOBAL_POSITION_INT (no 3D fix in GPS_RAW_INT)")
        for _, t, m in rows["GLOBAL_POSITION_INT"]:
            if m.lat == 0 and m.lon == 0:
                continue
            raw.gps_t.append(t)
            raw.gps.append((m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, math.nan, math.nan))
    for _, t, m in rows["GLOBAL_POSITION_INT"]:
        if m.lat == 0 and m.lon == 0:
            continue
        raw.vel_t.append(t)
        raw.vel.append((m.vy * 1e-2, m.vx * 1e-2, -m.vz * 1e-2))  # NED cm/s -> ENU m/s
    if not raw.vel:
        for _, t, m in rows["GPS_RAW_INT"]:
            if m.fix_type < 3 or m.vel == _UINT16_UNKNOWN or m.cog == _UINT16_UNKNOWN:
                continue
            speed, course = m.vel * 1e-2, math.radians(m.cog * 1e-2)
            raw.vel_t.append(t)
            raw.vel.append((speed * math.sin(course), speed * math.cos(course), math.nan))

    homes = [
        GeoPoint(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
        for _, _, m in rows["HOME_POSITION"]
        if not (m.latitude == 0 and m.longitude == 0)
    ]
    if homes:
        raw.home = homes[-1]
        if len({h.as_tuple() for h in homes}) > 1:
            raw.notes.append(f"{len(homes)} HOME_POSITION messages disagree; the last is used")
    raw.triggers = [t for _, t, _ in rows["CAMERA_TRIGGER"]]
    if rows["GIMBAL_DEVICE_ATTITUDE_STATUS"]:
        raw.gimbal_source = "GIMBAL_DEVICE_ATTITUDE_STATUS"
        for _, t, m in rows["GIMBAL_DEVICE_ATTITUDE_STATUS"]:
            euler = _euler_of_quaternion(m.q)
            if euler is not None:
                raw.gimbal_t.append(t)
                raw.gimbal.append((*euler, float(_gimbal_yaw_in_earth(int(m.flags)))))
    elif rows["MOUNT_STATUS"]:
        raw.gimbal_source = "MOUNT_STATUS"
        for _, t, m in rows["MOUNT_STATUS"]:
            pitch, roll, yaw = (
                math.radians(v / 100.0) for v in (m.pointing_a, m.pointing_b, m.pointing_c)
            )
            raw.gimbal_t.append(t)
            raw.gimbal.append((roll, pitch, yaw, 0.0))
    logger.debug("%s: tlog messages %s", path, {k: len(v) for k, v in rows.items() if len(v)})
    return raw


_Row = tuple[tuple[int, int], float, Any]


def _gimbal_yaw_in_earth(flags: int) -> bool:
    """GIMBAL_DEVICE_ATTITUDE_STATUS: whether its yaw is in the earth frame (MAVLink: the
    frame flags if either is set, else YAW_LOCK for backwards compatibility)."""
    if flags & _YAW_IN_EARTH_FRAME:
        return True
    if flags & _YAW_IN_VEHICLE_FRAME:
        return False
    return bool(flags & _YAW_LOCK)


def _euler_of_quaternion(q: Sequence[float]) -> tuple[float, float, float] | None:
    """Z-Y-X Euler angles (roll, pitch, yaw) [rad] of a Hamilton quaternion (w, x, y, z);
    None for a non-finite or zero one (a gimbal that does not know its attitude)."""
    from scipy.spatial.transform import Rotation

    from eyesky.frames import euler_from_matrix

    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-6:
        return None
    return euler_from_matrix(Rotation.from_quat([x, y, z, w]).as_matrix())


def _tlog_rows(conn: Any) -> dict[str, list[_Row]]:
    """(source (system, component), record stamp [s], message) per wanted type; closes conn."""
    rows: dict[str, list[_Row]] = {k: [] for k in _TLOG_TYPES}
    try:
        while True:
            m = conn.recv_match(type=list(_TLOG_TYPES))
            if m is None:
                break
            typ = m.get_type()
            if typ in rows:
                rows[typ].append(((m.get_srcSystem(), m.get_srcComponent()), m._timestamp, m))
    finally:
        conn.close()
    return rows


def _dominant_source(rows: list[_Row], typ: str, raw: _Raw) -> list[_Row]:
    """Keep the rows from the (system, component) that sent most of them."""
    if not rows:
        return rows
    counts = Counter(src for src, _, _ in rows)
    if len(counts) == 1:
        return rows
    src, n = counts.most_common(1)[0]
    raw.notes.append(f"{typ} from system {src[0]} component {src[1]} ({n} of {len(rows)})")
    return [r for r in rows if r[0] == src]


# -- .bin -------------------------------------------------------------------------------
def _df_time(get: _Getter, fields: Sequence[str], gps: bool = False) -> tuple[float, bool] | None:
    """A dataflash message's boot-clock time [s], and whether it is a true boot clock."""
    if "TimeUS" in fields:
        return float(get("TimeUS")) / 1e6, True
    if gps and "T" in fields:  # TimeMS-era GPS: TimeMS is the GPS time of week, T is boot ms
        return float(get("T")) / 1e3, True
    if "TimeMS" in fields:
        return float(get("TimeMS")) / 1e3, not gps
    return None


def _df_field(get: _Getter, fields: Sequence[str], name: str) -> float:
    return float(get(name)) if name in fields else math.nan


def _df_sample(typ: str, fields: Sequence[str], get: _Getter, raw: _Raw) -> bool | None:
    """Add one dataflash message to ``raw``.

    Returns None if the message was skipped, else whether its time is on the boot clock.
    """
    if typ in ("BARO", "GPS") and "I" in fields and int(get("I")) != 0:
        return None  # instance 0 only
    if typ == "BARO":
        tt = _df_time(get, fields)
        if tt is None:
            return None
        raw.baro_t.append(tt[0])
        raw.baro_alt.append(float(get("Alt")))
        raw.baro_press.append(_df_field(get, fields, "Press") / 100.0)  # Pa -> hPa
    elif typ == "ATT":
        tt = _df_time(get, fields)
        if tt is None:
            return None
        raw.att_t.append(tt[0])
        raw.att.append(
            (
                math.radians(float(get("Roll"))),
                math.radians(float(get("Pitch"))),
                math.radians(float(get("Yaw"))),
            )
        )
    elif typ == "GPS":
        if int(get("Status")) < 3:
            return None
        tt = _df_time(get, fields, gps=True)
        if tt is None:
            return None
        lat, lon = float(get("Lat")), float(get("Lng"))
        if abs(lat) > 90.0 or abs(lon) > 180.0:  # raw 1e7 integers
            lat, lon = lat * 1e-7, lon * 1e-7
        if lat == 0.0 and lon == 0.0:
            return None
        raw.gps_t.append(tt[0])
        raw.gps.append(
            (
                lat,
                lon,
                float(get("Alt")),
                _df_field(get, fields, "NSats"),
                _df_field(get, fields, "HDop"),
            )
        )
        speed, course = _df_field(get, fields, "Spd"), _df_field(get, fields, "GCrs")
        if math.isfinite(speed) and math.isfinite(course):
            course = math.radians(course)
            raw.vel_t.append(tt[0])
            raw.vel.append(
                (speed * math.sin(course), speed * math.cos(course), -_df_field(get, fields, "VZ"))
            )
    elif typ == "CAM":
        tt = _df_time(get, fields)
        if tt is None:  # old CAM messages carry only the GPS time
            return None
        raw.triggers.append(tt[0])
    elif typ in ("MNT", "GIMB"):
        if "I" in fields and int(get("I")) != 0:
            return None  # the first mount only
        if "Roll" not in fields or "Pitch" not in fields:
            return None  # not a layout with the mount's angles
        if raw.gimbal_source not in ("", typ):
            return None  # MNT and GIMB both: the first kind met
        tt = _df_time(get, fields)
        if tt is None:
            return None
        raw.gimbal_source = typ
        yaw, earth = 0.0, False
        for name, is_earth in (("YawB", False), ("YawE", True), ("Yaw", False)):
            if name in fields:
                yaw, earth = float(get(name)), is_earth
                break
        raw.gimbal_t.append(tt[0])
        raw.gimbal.append(
            (
                math.radians(float(get("Roll"))),
                math.radians(float(get("Pitch"))),
                math.radians(yaw),
                float(earth),
            )
        )
    else:
        return None
    return tt[1]


class _Discard(io.TextIOBase):
    """A text sink counting the lines pymavlink prints ("bad header ..." per skipped byte)."""

    def __init__(self) -> None:
        self.lines = 0

    def write(self, s: str) -> int:
        self.lines += s.count("\n")
        return len(s)


def _quiet_dfreader(DFReader: Any) -> Any:
    """DFReader_binary with pymavlink's Python indexer instead of its Cython one.

    The Cython indexer printf()s to the process's stdout for every skipped byte, out of reach
    of :func:`contextlib.redirect_stdout`; the Python one prints through ``sys.stderr`` and is
    as fast on these log sizes (30 ms for a 2 MB log).
    """

    class _Reader(DFReader.DFReader_binary):  # type: ignore[misc,name-defined]
        def init_arrays_fast(self, progress_callback: Any = None) -> None:
            self.init_arrays(progress_callback)

    return _Reader


def _read_bin(path: Path) -> _Raw:
    from pymavlink import DFReader

    raw = _Raw()
    counts: Counter[str] = Counter()
    boot_clock = True
    sink = _Discard()
    # DFReader prints a line per skipped byte of a corrupt log; keep them off the console.
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        log = _quiet_dfreader(DFReader)(str(path), zero_time_base=False)
        try:
            while True:
                m = log.recv_match(type=list(_BIN_TYPES))
                if m is None:
                    break
                typ = m.get_type()
                counts[typ] += 1
                ok = _df_sample(typ, m.get_fieldnames(), functools.partial(getattr, m), raw)
                if ok is not None and typ == "GPS":
                    boot_clock &= ok
            salvaged = _salvage_tail(log, raw)
        finally:
            log.close()
    if sink.lines:
        raw.notes.append(f"pymavlink skipped corrupt bytes ({sink.lines} lines of complaints)")
    if salvaged:
        logger.warning(
            "%s: the log index stopped early at a corrupt message; %d messages after it "
            "recovered by a header scan",
            path,
            salvaged,
        )

    if raw.gps and not boot_clock:
        # Very old logs stamp GPS only with the GPS time of week: usable only if it happens to
        # lie on the boot clock's span, which it does not in practice.
        span = raw.baro_t + raw.att_t
        if span and (
            min(raw.gps_t) > max(span) + _CLOCK_SLACK_S
            or max(raw.gps_t) < min(span) - _CLOCK_SLACK_S
        ):
            logger.warning("%s: GPS has no boot-clock stamp; GPS dropped", path)
            raw.notes.append("GPS dropped: stamped with GPS time, not the boot clock")
            raw.gps_t, raw.gps = [], []
            raw.vel_t, raw.vel = [], []
    logger.debug("%s: dataflash messages %s", path, dict(counts))
    return raw


#: Bytes of trailing garbage DFReader itself tolerates at the end of a log.
_DF_TAIL_SLACK = 528


def _salvage_tail(log: Any, raw: _Raw) -> int:
    """Recover the wanted messages DFReader's index missed after a corrupt message.

    DFReader stops indexing at the first header whose type byte is unknown (meant for the
    garbage at the end of a log), so one flipped type byte mid-flight hides the rest of
    the log.  Past the index's end, scan for ``A3 95 <type>`` headers of the wanted types,
    keep those followed by another header (or the end of the file), and decode them with
    the log's own FMT definitions.  Returns the number of messages recovered.
    """
    formats = log.formats
    data = log.data_map
    n = log.data_len
    end = 0
    for mtype, offs in enumerate(log.offsets):
        if offs and mtype in formats:
            end = max(end, offs[-1] + formats[mtype].len)
    if n - end <= _DF_TAIL_SLACK:
        return 0
    head = bytes([log.HEAD1, log.HEAD2])
    found: list[tuple[int, str, dict[str, Any]]] = []
    for fmt in formats.values():
        if fmt.name not in _BIN_TYPES or fmt.len < 3:
            continue
        unpack = struct.Struct(fmt.msg_struct).unpack_from
        if struct.calcsize(fmt.msg_struct) != fmt.len - 3:
            continue
        pat = head + bytes([fmt.type])
        i = data.find(pat, end)
        while i != -1:
            j = i + fmt.len
            if j <= n and (j == n or data[j : j + 2] == head):
                values = unpack(data, i + 3)
                row = {
                    c: (v * mul if mul is not None else v)
                    for c, v, mul in zip(fmt.columns, values, fmt.msg_mults, strict=False)
                }
                found.append((i, fmt.name, row))
                i = data.find(pat, j)
            else:
                i = data.find(pat, i + 1)
    found.sort(key=lambda r: r[0])
    recovered = 0
    for _, name, row in found:
        if _df_sample(name, tuple(row), row.__getitem__, raw) is not None:
            recovered += 1
    return recovered


# -- cleaning and records ---------------------------------------------------------------
def _clean(
    t: list[float],
    values: ArrayLike,
    ncols: int,
    valid: Callable[[Array], BoolArray] | None = None,
) -> tuple[Array, Array, int]:
    """Drop invalid samples, sort by time, drop repeated stamps (the first sample kept).

    A sample is invalid where its time is not finite or negative, or where ``valid(values)``
    (default: all columns finite) is False.  Returns (t (M,), values (M, ncols), dropped).
    """
    tt = np.asarray(t, dtype=float).reshape(-1)
    v = np.asarray(values, dtype=float).reshape(len(tt), ncols)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(tt) & (tt >= 0.0) & (tt < _T_MAX_S)
        ok &= np.all(np.isfinite(v), axis=1) if valid is None else valid(v)
    tt, v = tt[ok], v[ok]
    order = np.argsort(tt, kind="stable")
    tt, v = tt[order], v[order]
    first = np.r_[True, np.diff(tt) > 0] if len(tt) else np.zeros(0, dtype=bool)
    tt, v = tt[first], v[first]
    return tt, v, int(len(ok) - len(tt))


def _in(x: Array, lo: float, hi: float) -> BoolArray:
    """``lo <= x <= hi`` (False for NaN)."""
    return (x >= lo) & (x <= hi)


def _wrap(a: Array) -> Array:
    """Angles [rad] wrapped to (-pi, pi]."""
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w <= -np.pi, w + 2.0 * np.pi, w)


def _build(path: Path, raw: _Raw, p_ref: float | None, *, tlog: bool, what: str) -> Telemetry:
    dropped: dict[str, int] = {}

    # Dataflash has no checksums: a corrupt payload behind an intact header decodes to
    # anything, so values outside physical ranges are dropped along with non-finite ones.
    baro: TimeSeries | None = None
    if raw.baro_t:
        if tlog:
            t, v, dropped["baro"] = _clean(
                raw.baro_t, raw.baro_press, 1, lambda v: _in(v[:, 0], *_PRESS_RANGE_HPA)
            )
            if len(t):
                ref = float(v[0, 0]) if p_ref is None else p_ref
                alt = pressure_altitude(v[:, 0], ref)
                baro = TimeSeries(t, np.stack([alt, v[:, 0]], axis=1), BARO_COLUMNS)
        else:

            def baro_ok(v: Array) -> BoolArray:
                press_ok = _in(v[:, 1], *_PRESS_RANGE_HPA)
                if p_ref is None:  # a missing Press does not spoil a logged Alt
                    press_ok |= np.isnan(v[:, 1])
                return _in(v[:, 0], -_ALT_ABS_MAX_M, _ALT_ABS_MAX_M) & press_ok

            pairs = np.stack([raw.baro_alt, raw.baro_press], axis=1)
            t, v, dropped["baro"] = _clean(raw.baro_t, pairs, 2, baro_ok)
            if p_ref is not None:
                v[:, 0] = pressure_altitude(v[:, 1], p_ref)
            if len(t):
                baro = TimeSeries(t, v, BARO_COLUMNS)

    attitude: TimeSeries | None = None
    if raw.att_t:
        t, v, dropped["attitude"] = _clean(
            raw.att_t, raw.att, 3, lambda v: np.all(np.abs(v) <= 2.0 * np.pi + 1e-6, axis=1)
        )
        if len(t):
            attitude = TimeSeries(t, _wrap(v), ATTITUDE_COLUMNS, angular=(0, 1, 2))

    gps: TimeSeries | None = None
    home = raw.home
    if raw.gps_t:
        # lat, lon, alt must be valid; satellites and HDOP may be unknown (NaN).
        t, v, dropped["gps"] = _clean(
            raw.gps_t,
            raw.gps,
            5,
            lambda v: (
                _in(v[:, 0], -90.0, 90.0)
                & _in(v[:, 1], -180.0, 180.0)
                & _in(v[:, 2], *_GPS_ALT_RANGE_M)
            ),
        )
        if len(t):
            if home is None:
                home = GeoPoint(float(v[0, 0]), float(v[0, 1]), float(v[0, 2]))
            enu = geodetic_to_enu(v[:, 0], v[:, 1], v[:, 2], home.as_tuple())
            gps = TimeSeries(t, np.concatenate([enu, v], axis=1), GPS_COLUMNS)

    gps_velocity: TimeSeries | None = None
    if raw.vel_t:
        # east/north must be valid; up may be unknown (NaN: a log without vertical speed).
        t, v, dropped["gps_velocity"] = _clean(
            raw.vel_t,
            raw.vel,
            3,
            lambda v: (
                np.all(np.abs(v[:, :2]) <= _VEL_MAX_MPS, axis=1)
                & (np.isnan(v[:, 2]) | (np.abs(v[:, 2]) <= _VEL_MAX_MPS))
            ),
        )
        if len(t):
            gps_velocity = TimeSeries(t, v, GPS_VELOCITY_COLUMNS)

    if baro is None and attitude is None and gps is None:
        raise TelemetryError(path, f"no usable barometer, attitude or GPS messages in this {what}")
    gimbal = _gimbal(raw, attitude, dropped)

    trig = np.unique(np.asarray(raw.triggers, dtype=float))
    trig = trig[np.isfinite(trig)]
    for note in raw.notes:
        logger.debug("%s: %s", path, note)
    logger.debug(
        "%s: baro %d, attitude %d, gps %d, gps velocity %d, gimbal %d, camera triggers %d, "
        "dropped %s, home %s",
        path,
        len(baro) if baro is not None else 0,
        len(attitude) if attitude is not None else 0,
        len(gps) if gps is not None else 0,
        len(gps_velocity) if gps_velocity is not None else 0,
        len(gimbal) if gimbal is not None else 0,
        len(trig),
        dropped,
        home,
    )
    return Telemetry(
        source=path,
        baro=baro,
        attitude=attitude,
        gps=gps,
        home=home,
        camera_triggers=trig,
        gps_velocity=gps_velocity,
        gimbal=gimbal,
    )


def _gimbal(raw: _Raw, attitude: TimeSeries | None, dropped: dict[str, int]) -> TimeSeries | None:
    """The gimbal's samples as mount angles: roll, pitch and yaw relative to the heading."""
    if not raw.gimbal_t:
        return None
    t, v, dropped["gimbal"] = _clean(
        raw.gimbal_t,
        raw.gimbal,
        4,
        lambda v: np.all(np.abs(v[:, :3]) <= 2.0 * np.pi + 1e-6, axis=1),
    )
    earth = v[:, 3] > 0.5
    if earth.any():
        vehicle_yaw = (
            attitude.at(t[earth])[:, 2]
            if attitude is not None
            else np.full(int(earth.sum()), np.nan)
        )
        v[earth, 2] -= vehicle_yaw
        ok = np.isfinite(v[:, 2])
        if not ok.all():
            raw.notes.append(
                f"{int((~ok).sum())} gimbal samples with an earth-frame yaw dropped: no vehicle "
                "attitude at their time"
            )
            dropped["gimbal"] += int((~ok).sum())
            t, v = t[ok], v[ok]
    if not len(t):
        return None
    raw.notes.append(f"gimbal angles from {raw.gimbal_source} ({len(t)} samples)")
    return TimeSeries(t, _wrap(v[:, :3]), GIMBAL_COLUMNS, angular=(0, 1, 2))
