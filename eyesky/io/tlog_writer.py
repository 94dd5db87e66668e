"""Write MAVLink telemetry logs (.tlog) that pymavlink, MAVProxy and Mission Planner read.

A .tlog is a plain sequence of records, each an 8-byte big-endian unsigned timestamp
(microseconds since the unix epoch) followed by one packed MAVLink frame.  As in MAVProxy's
logs, the two lowest bits of the stamp are cleared (pymavlink reads them as a link number),
so record stamps have a 4 µs resolution.

Frames are MAVLink 2, packed with pymavlink's generated ``common`` dialect (every message
written here is in ``common``, so any dialect reads them back, except ``MOUNT_STATUS``, which
is ArduPilot's: ``ardupilotmega``, the dialect pymavlink reads with by default).  The
vehicle's boot time is the time of the first message written; ``time_boot_ms`` fields count
from it.

Used by the simulator to write the telemetry of a simulated flight, and by tests::

    with TlogWriter(path) as w:
        w.heartbeat(t0)
        w.baro(t0, pressure_at_altitude(10.0, 1013.25))
        w.attitude(t0, roll=0.0, pitch=0.0, yaw=1.0)
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

from pymavlink.dialects.v20 import common as mavlink2

from eyesky.io.telemetry import pressure_at_altitude

__all__ = ["TlogWriter", "pressure_at_altitude"]

_UINT16_MAX = 65535


class _Sink:
    """The minimal file object pymavlink's ``MAVLink`` wants (it is never written through)."""

    def write(self, buf: bytes) -> None:  # pragma: no cover - never called
        raise RuntimeError("TlogWriter packs frames itself")


class TlogWriter:
    """A MAVLink 2 .tlog writer; a context manager.

    ``system_id`` / ``component_id`` are the frames' source ids (1/1: the autopilot).
    Every method takes ``t_unix``, the record stamp [s, unix epoch]; the stamps must not
    decrease from one call to the next (``ValueError`` otherwise).
    """

    def __init__(self, path: str | Path, system_id: int = 1, component_id: int = 1) -> None:
        if not (0 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError(
                f"system_id and component_id must be in 0..255, got {system_id}, {component_id}"
            )
        self.path = Path(path)
        self._mav = mavlink2.MAVLink(_Sink(), srcSystem=system_id, srcComponent=component_id)
        self._f: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._t_boot: float | None = None
        self._t_last: float = -math.inf
        self.count = 0

    # -- context manager ---------------------------------------------------------------
    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if self._f is not None:
            self._f.close()
            self._f = None

    # -- messages ------------------------------------------------------------------------
    def heartbeat(self, t_unix: float) -> None:
        """HEARTBEAT of an armed ArduPilot quadrotor."""
        self._stamp(t_unix)
        self._write(
            t_unix,
            self._mav.heartbeat_encode(
                type=mavlink2.MAV_TYPE_QUADROTOR,
                autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode=mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
                | mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                custom_mode=0,
                system_status=mavlink2.MAV_STATE_ACTIVE,
            ),
        )

    def baro(self, t_unix: float, press_hpa: float, temp_c: float = 20.0) -> None:
        """SCALED_PRESSURE: absolute pressure [hPa], temperature [°C] (stored in c°C)."""
        if not (math.isfinite(press_hpa) and press_hpa > 0.0):
            raise ValueError(f"press_hpa must be a positive pressure in hPa, got {press_hpa}")
        boot_ms = self._stamp(t_unix)
        self._write(
            t_unix,
            self._mav.scaled_pressure_encode(
                time_boot_ms=boot_ms,
                press_abs=float(press_hpa),
                press_diff=0.0,
                temperature=_clamp_int(round(temp_c * 100.0), -32768, 32767),
            ),
        )

    def attitude(
        self,
        t_unix: float,
        roll: float,
        pitch: float,
        yaw: float,
        rollspeed: float = 0.0,
        pitchspeed: float = 0.0,
        yawspeed: float = 0.0,
    ) -> None:
        """ATTITUDE: body FRD w.r.t. NED, Z-Y-X Euler angles [rad], body rates [rad/s]."""
        boot_ms = self._stamp(t_unix)
        self._write(
            t_unix,
            self._mav.attitude_encode(
                boot_ms,
                float(roll),
                float(pitch),
                float(yaw),
                float(rollspeed),
                float(pitchspeed),
                float(yawspeed),
            ),
        )

    def gps(
        self,
        t_unix: float,
        lat_deg: float,
        lon_deg: float,
        alt_msl_m: float,
        relative_alt_m: float,
        fix_type: int = 3,
        satellites: int = 12,
        hdop: float = 0.8,
        vel_ned: tuple[float, float, float] | None = (0.0, 0.0, 0.0),
    ) -> None:
        """GPS_RAW_INT and GLOBAL_POSITION_INT at the same stamp.

        ``lat_deg``/``lon_deg`` [deg WGS84], ``alt_msl_m`` [m MSL], ``relative_alt_m`` [m above
        home], ``fix_type`` (GPS_FIX_TYPE: 3 = 3D), ``hdop`` [-], ``vel_ned`` [m/s] north, east,
        down, or None where the velocity is unknown: then GPS_RAW_INT alone, its ``vel`` and
        ``cog`` "unknown" (GLOBAL_POSITION_INT has no way to say so).
        """
        _check_latlon(lat_deg, lon_deg)
        boot_ms = self._stamp(t_unix)
        if vel_ned is None:
            self._write(
                t_unix,
                self._mav.gps_raw_int_encode(
                    time_usec=round(t_unix * 1e6),
                    fix_type=int(fix_type),
                    lat=round(lat_deg * 1e7),
                    lon=round(lon_deg * 1e7),
                    alt=round(alt_msl_m * 1000.0),
                    eph=_clamp_int(round(hdop * 100.0), 0, _UINT16_MAX),
                    epv=_UINT16_MAX,
                    vel=_UINT16_MAX,
                    cog=_UINT16_MAX,
                    satellites_visible=_clamp_int(int(satellites), 0, 255),
                ),
            )
            return
        vn, ve, vd = (float(v) for v in vel_ned)
        ground_speed = math.hypot(vn, ve)
        # Course over ground [cdeg, 0..35999]; unknown when standing still.
        cog = (
            round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0) % 36000
            if ground_speed > 0.05
            else _UINT16_MAX
        )
        lat_e7, lon_e7 = round(lat_deg * 1e7), round(lon_deg * 1e7)
        self._write(
            t_unix,
            self._mav.gps_raw_int_encode(
                time_usec=round(t_unix * 1e6),
                fix_type=int(fix_type),
                lat=lat_e7,
                lon=lon_e7,
                alt=round(alt_msl_m * 1000.0),
                eph=_clamp_int(round(hdop * 100.0), 0, _UINT16_MAX),
                epv=_UINT16_MAX,
                vel=_clamp_int(round(ground_speed * 100.0), 0, _UINT16_MAX - 1),
                cog=cog,
                satellites_visible=_clamp_int(int(satellites), 0, 255),
            ),
        )
        self._write(
            t_unix,
            self._mav.global_position_int_encode(
                time_boot_ms=boot_ms,
                lat=lat_e7,
                lon=lon_e7,
                alt=round(alt_msl_m * 1000.0),
                relative_alt=round(relative_alt_m * 1000.0),
                vx=_clamp_int(round(vn * 100.0), -32768, 32767),
                vy=_clamp_int(round(ve * 100.0), -32768, 32767),
                vz=_clamp_int(round(vd * 100.0), -32768, 32767),
                hdg=cog,
            ),
        )

    def home(self, t_unix: float, lat_deg: float, lon_deg: float, alt_msl_m: float) -> None:
        """HOME_POSITION: lat/lon [deg], altitude [m MSL]; local x/y/z zero, identity q."""
        _check_latlon(lat_deg, lon_deg)
        self._stamp(t_unix)
        self._write(
            t_unix,
            self._mav.home_position_encode(
                latitude=round(lat_deg * 1e7),
                longitude=round(lon_deg * 1e7),
                altitude=round(alt_msl_m * 1000.0),
                x=0.0,
                y=0.0,
                z=0.0,
                q=[1.0, 0.0, 0.0, 0.0],
                approach_x=0.0,
                approach_y=0.0,
                approach_z=0.0,
                time_usec=round(t_unix * 1e6),
            ),
        )

    def mount_status(
        self, t_unix: float, pitch_deg: float, roll_deg: float, yaw_deg: float, mode: int = 2
    ) -> None:
        """MOUNT_STATUS (ArduPilot): the mount's pitch, roll [deg] (earth frame) and yaw [deg]
        relative to the vehicle's heading, as ``pointing_a/b/c`` [cdeg]; ``mode``:
        MAV_MOUNT_MODE (2: MAVLink targeting)."""
        from pymavlink.dialects.v20 import ardupilotmega

        self._stamp(t_unix)
        cdeg = [
            _clamp_int(round(v * 100.0), -(2**31), 2**31 - 1)
            for v in (pitch_deg, roll_deg, yaw_deg)
        ]
        msg = ardupilotmega.MAVLink_mount_status_message(0, 0, *cdeg, int(mode))
        self._write(t_unix, msg)

    def gimbal_attitude(
        self, t_unix: float, q_wxyz: tuple[float, float, float, float], flags: int
    ) -> None:
        """GIMBAL_DEVICE_ATTITUDE_STATUS: the gimbal's attitude quaternion (w, x, y, z) and
        GIMBAL_DEVICE_FLAGS ``flags`` (YAW_IN_EARTH_FRAME 64 / YAW_IN_VEHICLE_FRAME 32, or the
        older YAW_LOCK 16: which frame the yaw is in)."""
        boot_ms = self._stamp(t_unix)
        nan = float("nan")
        q = [float(v) for v in q_wxyz]
        self._write(
            t_unix,
            self._mav.gimbal_device_attitude_status_encode(
                0, 0, boot_ms, int(flags), q, nan, nan, nan, 0
            ),
        )

    def camera_trigger(self, t_unix: float, seq: int) -> None:
        """CAMERA_TRIGGER: an image was taken at ``t_unix``; ``seq`` counts images."""
        self._stamp(t_unix)
        self._write(
            t_unix, self._mav.camera_trigger_encode(time_usec=round(t_unix * 1e6), seq=int(seq))
        )

    # -- internals -----------------------------------------------------------------------
    def _stamp(self, t_unix: float) -> int:
        """Check the order of ``t_unix`` [s]; return the boot time [ms] at it."""
        if self._f is None:
            raise ValueError(f"{self.path}: TlogWriter is closed")
        t = float(t_unix)
        if not math.isfinite(t) or t < 0.0:
            raise ValueError(f"t_unix must be a finite unix time in seconds, got {t_unix}")
        if t < self._t_last:
            raise ValueError(
                f"messages must be written in nondecreasing time order: {t} < {self._t_last}"
            )
        if self._t_boot is None:
            self._t_boot = t
        self._t_last = t
        return _clamp_int(round((t - self._t_boot) * 1000.0), 0, 2**32 - 1)

    def _write(self, t_unix: float, msg: mavlink2.MAVLink_message) -> None:
        if self._f is None:  # pragma: no cover - _stamp checks this first
            raise ValueError(f"{self.path}: TlogWriter is closed")
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        usec = round(t_unix * 1e6) & ~3
        self._f.write(struct.pack(">Q", usec) + buf)
        self.count += 1


def _clamp_int(x: int, lo: int, hi: int) -> int:
    return max(lo, min(hi, int(x)))


def _check_latlon(lat_deg: float, lon_deg: float) -> None:
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise ValueError(f"lat_deg must be in [-90, 90], got {lat_deg}")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise ValueError(f"lon_deg must be in [-180, 180], got {lon_deg}")
