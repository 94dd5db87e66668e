"""PX4 ULog (.ulg) -> :class:`LogSamples`, through pyulog.

Topics read: ``vehicle_air_data`` (``baro_pressure_pa``), ``vehicle_attitude`` (``q``, the
rotation body FRD -> NED, w x y z), ``vehicle_gps_position`` (or ``sensor_gps`` in newer
PX4: fixes with ``fix_type >= 3``; ``lat``/``lon`` [1e-7 deg] and ``alt`` [mm MSL], or
``latitude_deg``/``longitude_deg``/``altitude_msl_m``; velocity ``vel_n_m_s`` ...),
``home_position`` (``lat``, ``lon``, ``alt`` [m MSL]) and ``camera_capture`` /
``camera_trigger`` (trigger times).  ULog stamps are the boot clock [µs]; where the GPS
gives the UTC time (``time_utc_usec``), the samples are put on the unix clock by the
median offset between the two.
"""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from eyesky.errors import TelemetryError
from eyesky.io.importers.samples import LogSamples
from eyesky.records import GeoPoint

logger = logging.getLogger(__name__)

__all__ = ["read_ulog"]

_TOPICS = [
    "vehicle_air_data",
    "vehicle_attitude",
    "vehicle_gps_position",
    "sensor_gps",
    "home_position",
    "camera_capture",
    "camera_trigger",
]


def _topic(ulog: Any, name: str) -> dict[str, np.ndarray] | None:
    """The data of the first instance (multi_id 0) of ``name``, or None."""
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0 and len(d.data["timestamp"]):
            return d.data
    return None


class _NotAdvancing(Exception):
    """pyulog went back to the same place of the file again and again: it would loop forever."""


class _ForwardFile:
    """A binary file that stops a reader looping in place.

    pyulog 1.3's definitions loop, on an unknown message type near the end of the file, reads
    fewer bytes than the header says and seeks back by the full size: it lands where it was
    and reads the same bytes forever.  Its resync seeks back to advance by one byte, so the
    places a relative backward seek lands on only grow while it makes progress; the same
    place reached :data:`REVISITS` times is a loop, and raises :class:`_NotAdvancing`.
    """

    REVISITS = 3

    def __init__(self, path: Path) -> None:
        self._f = open(path, "rb")
        self._landed: Counter[int] = Counter()

    def read(self, n: int = -1) -> bytes:
        return self._f.read(n)

    def tell(self) -> int:
        return self._f.tell()

    def seek(self, offset: int, whence: int = 0) -> int:
        pos = self._f.seek(offset, whence)
        if whence == 1 and offset < 0:
            self._landed[pos] += 1
            if self._landed[pos] >= self.REVISITS:
                raise _NotAdvancing(f"byte {pos}")
        return pos

    def close(self) -> None:
        self._f.close()


def read_ulog(path: str | Path) -> tuple[LogSamples, float]:
    """Read a ULog; returns (samples, boot-to-sample-clock offset [s]: add it to a boot time).

    Raises :class:`TelemetryError` naming the file for a file pyulog cannot parse or one
    without barometer, attitude and GPS.
    """
    from pyulog import ULog

    path = Path(path)
    if not path.is_file():
        raise TelemetryError(path, "ULog file not found")
    f = _ForwardFile(path)
    try:
        ulog = ULog(f, message_name_filter_list=_TOPICS)
    except _NotAdvancing as e:
        raise TelemetryError(
            path, f"cannot parse as a PX4 ULog (corrupt: the parser loops at {e})"
        ) from None
    except Exception as e:  # pyulog raises anything from struct.error to IndexError
        detail = (str(e).splitlines() or [""])[0]
        raise TelemetryError(
            path, f"cannot parse as a PX4 ULog ({type(e).__name__}: {detail})"
        ) from None
    finally:
        f.close()
    air = _topic(ulog, "vehicle_air_data")
    att = _topic(ulog, "vehicle_attitude")
    gps = _topic(ulog, "vehicle_gps_position") or _topic(ulog, "sensor_gps")
    if air is None and att is None and gps is None:
        raise TelemetryError(
            path, "no vehicle_air_data, vehicle_attitude or vehicle_gps_position in this ULog"
        )

    offset = 0.0
    clock = "boot"
    out: dict[str, Any] = {}
    if gps is not None:
        ok = gps["fix_type"] >= 3
        if "latitude_deg" in gps:
            lat, lon = gps["latitude_deg"][ok], gps["longitude_deg"][ok]
            alt = gps["altitude_msl_m"][ok]
        else:
            lat, lon = gps["lat"][ok] * 1e-7, gps["lon"][ok] * 1e-7
            alt = gps["alt"][ok] * 1e-3
        t = gps["timestamp"][ok] * 1e-6
        utc = gps.get("time_utc_usec")
        if utc is not None and np.any(utc[ok] > 0):
            good = utc[ok] > 0
            offset = float(np.median(utc[ok][good] * 1e-6 - t[good]))
            clock = "unix"
        out["gps_t"] = t
        out["gps_sats"] = gps["satellites_used"][ok].astype(float)
        out["gps_hdop"] = (
            gps["hdop"][ok].astype(float) if "hdop" in gps else np.full(len(t), np.nan)
        )
        if all(k in gps for k in ("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")):
            out["gps_vel"] = np.stack(
                [gps["vel_n_m_s"][ok], gps["vel_e_m_s"][ok], gps["vel_d_m_s"][ok]], axis=1
            ).astype(float)
        home_d = _topic(ulog, "home_position")
        if home_d is not None:
            home = GeoPoint(
                float(home_d["lat"][-1]), float(home_d["lon"][-1]), float(home_d["alt"][-1])
            )
        elif len(t):
            home = GeoPoint(float(lat[0]), float(lon[0]), float(alt[0]))
        else:
            home = None
        out["home"] = home
        rel = alt - (home.alt if home is not None else 0.0)
        out["gps"] = np.stack([lat, lon, alt, rel], axis=1).astype(float)
    if air is not None:
        out["baro_t"] = air["timestamp"] * 1e-6
        out["baro_hpa"] = air["baro_pressure_pa"].astype(float) / 100.0
    if att is not None:
        q = np.stack([att[f"q[{i}]"] for i in (1, 2, 3, 0)], axis=1)  # x y z w
        ok = np.linalg.norm(q, axis=1) > 0.5
        ypr = Rotation.from_quat(q[ok]).as_euler("ZYX")
        out["att_t"] = att["timestamp"][ok] * 1e-6
        out["att"] = ypr[:, ::-1].copy()  # roll, pitch, yaw
    trig = _topic(ulog, "camera_capture") or _topic(ulog, "camera_trigger")
    if trig is not None:
        out["triggers"] = trig["timestamp"] * 1e-6
    for k in ("baro_t", "att_t", "gps_t", "triggers"):
        if k in out:
            out[k] = out[k].astype(float) + offset
    samples = LogSamples(clock=clock, **out)
    logger.debug(
        "%s: baro %d, attitude %d, gps %d, triggers %d (%s clock)",
        path,
        len(samples.baro_t),
        len(samples.att_t),
        len(samples.gps_t),
        len(samples.triggers),
        clock,
    )
    return samples, offset
