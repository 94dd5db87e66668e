"""DJI SRT telemetry: the subtitle track DJI drones record beside their video.

A SRT is a sequence of blocks separated by blank lines: a counter, a time range
``HH:MM:SS,mmm --> HH:MM:SS,mmm`` (the video time the block covers; some old files have
none), and a few text lines whose layout depends on the model and firmware. The layouts
read here (the samples in ``shared/data/dji_srt_samples``):

- bracketed fields, one block per frame (Mavic 3, Air 2S, Mavic Air 2, Mavic 2):
  ``[latitude: 41.42] [longitude: 2.23]`` (``longtitude`` in Mavic 2 firmware),
  ``[rel_alt: 1.2 abs_alt: 120.4]`` or ``[altitude: 117.0]`` (absolute), a wall-clock line
  ``2022-08-07 13:40:40,774,808`` or ``2021-12-25 12:27:52.373``;
- comma-separated fields, one block per second (Mavic Mini, Phantom 4 RTK):
  ``GPS (lon, lat, sats)``, ``HOME (lon, lat, alt m)``, ``H 85.80m`` (height above home),
  ``F.PRY (pitch°, roll°, yaw°)`` (the aircraft), ``G.PRY (pitch°, roll°, yaw°)`` (the
  gimbal, earth-referenced);
- the old layout, one block per second (Phantom 3/4, Mavic Pro, Matrice):
  ``HOME(lon,lat) 2017.08.05 14:11:51``, ``GPS(lon,lat,sats) BAROMETER:1.9`` or
  ``Hb:1.9 Hs:1.9``; Matrice firmware writes ``GPS(lat,lon,altM)`` (altitude with an ``M``).

Video time of a block: the start of its time range; without time ranges, its wall-clock
time less the first block's. Heights: ``rel_alt``/``H``/``BAROMETER``/``Hb`` are above
the take-off point; ``abs_alt``/``altitude`` above mean sea level as the drone reports it.
"""

from __future__ import annotations

import datetime as dt
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eyesky.errors import TelemetryError
from eyesky.records import Array

logger = logging.getLogger(__name__)

__all__ = ["SrtBlock", "SrtTrack", "read_srt"]

_NUM = r"[-+]?\d+(?:\.\d+)?"
_RANGE = re.compile(r"(\d+):(\d\d):(\d\d)[,.](\d+)\s*-->\s*(\d+):(\d\d):(\d\d)[,.](\d+)")
_DATETIME = re.compile(
    r"(\d{4})[-.](\d{1,2})[-.](\d{1,2})\s+(\d{1,2}):(\d\d):(\d\d)(?:[,.](\d{1,3})(?:\d*))?"
)
_BRACKET = re.compile(
    r"\[\s*([a-z_]+)\s*:\s*(" + _NUM + r")\s*(?:([a-z_]+)\s*:\s*(" + _NUM + r"))?"
)
_GPS_PAREN = re.compile(
    r"GPS\s*\(\s*(" + _NUM + r")\s*,\s*(" + _NUM + r")\s*,\s*(" + _NUM + r")(M?)"
)
_HOME_PAREN = re.compile(
    r"HOME\s*\(\s*(" + _NUM + r")\s*,\s*(" + _NUM + r")(?:\s*,\s*(" + _NUM + r")m?)?\s*\)"
)
_PRY = re.compile(
    r"\b([FG])\.PRY\s*\(\s*(" + _NUM + r")°?\s*,\s*(" + _NUM + r")°?\s*,\s*(" + _NUM + r")°?"
)
_HEIGHT = re.compile(r"(?:BAROMETER\s*:\s*|\bHb\s*:\s*|(?:^|,)\s*H\s+)(" + _NUM + r")", re.M)


@dataclass(frozen=True)
class SrtBlock:
    """One SRT block. Angles [deg]; heights [m]; NaN where the block does not say.

    ``t``: video time [s]; ``wall``: the drone's clock (no zone) or None; ``rel_alt``:
    height above the take-off point; ``abs_alt``: altitude (MSL); ``gimbal``, ``aircraft``:
    (pitch, roll, yaw) or None; ``home``: (lat, lon, alt) with alt NaN where not given.
    """

    index: int
    t: float
    wall: dt.datetime | None
    lat: float
    lon: float
    rel_alt: float = math.nan
    abs_alt: float = math.nan
    satellites: float = math.nan
    gimbal: tuple[float, float, float] | None = None
    aircraft: tuple[float, float, float] | None = None
    home: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class SrtTrack:
    """The blocks of a SRT, in time order, and what the file says about itself."""

    path: Path
    blocks: tuple[SrtBlock, ...]
    per_frame: bool  # one block per video frame (FrameCnt / SrtCnt), else per second or so

    def __len__(self) -> int:
        return len(self.blocks)

    @property
    def t(self) -> Array:
        return np.array([b.t for b in self.blocks])

    def column(self, name: str) -> Array:
        return np.array([getattr(b, name) for b in self.blocks], dtype=float)

    @property
    def interval(self) -> float:
        """The median time between blocks [s]."""
        return float(np.median(np.diff(self.t))) if len(self) > 1 else math.nan


def _wall(text: str) -> dt.datetime | None:
    m = _DATETIME.search(text)
    if m is None:
        return None
    y, mo, d, h, mi, s, frac = m.groups()
    try:
        ms = int((frac or "0").ljust(3, "0")[:3])
        return dt.datetime(int(y), int(mo), int(d), int(h), int(mi), int(s), ms * 1000)
    except ValueError:
        return None


def _range_start(m: re.Match[str]) -> float:
    h, mi, s, ms = (int(x) for x in m.groups()[:4])
    return h * 3600 + mi * 60 + s + ms / 1000.0


def _parse_block(index: int, lines: list[str]) -> tuple[float | None, SrtBlock | None]:
    """(range start [s] or None, the block or None where it holds no position)."""
    text = " ".join(re.sub(r"<[^>]*>", " ", ln) for ln in lines)
    rng = _RANGE.search(text)
    t = _range_start(rng) if rng else None
    body = text[rng.end() :] if rng else text
    fields: dict[str, float] = {}
    for m in _BRACKET.finditer(body):
        fields[m.group(1)] = float(m.group(2))
        if m.group(3):
            fields[m.group(3)] = float(m.group(4))
    lat = fields.get("latitude", math.nan)
    lon = fields.get("longitude", fields.get("longtitude", math.nan))
    rel = fields.get("rel_alt", math.nan)
    absolute = fields.get("abs_alt", fields.get("altitude", math.nan))
    sats = math.nan
    gps = _GPS_PAREN.search(body)
    if gps:
        a, b, c, unit = float(gps.group(1)), float(gps.group(2)), float(gps.group(3)), gps.group(4)
        if unit:  # Matrice: GPS(lat, lon, altM)
            lat, lon, absolute = a, b, c
        else:  # GPS(lon, lat, satellites)
            lon, lat, sats = a, b, c
    home = None
    hm = _HOME_PAREN.search(body)
    if hm:  # HOME(lon, lat[, alt m])
        home = (float(hm.group(2)), float(hm.group(1)), float(hm.group(3) or "nan"))
    h = _HEIGHT.search(body)
    if h and math.isnan(rel):
        rel = float(h.group(1))
    pry = {m.group(1): tuple(float(m.group(k)) for k in (2, 3, 4)) for m in _PRY.finditer(body)}
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return t, None
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):  # a digit or a decimal point lost
        return t, None
    block = SrtBlock(
        index=index,
        t=t if t is not None else math.nan,
        wall=_wall(body),
        lat=lat,
        lon=lon,
        rel_alt=rel,
        abs_alt=absolute,
        satellites=sats,
        gimbal=pry.get("G"),  # type: ignore[arg-type]
        aircraft=pry.get("F"),  # type: ignore[arg-type]
        home=home,
    )
    return t, block


def read_srt(path: str | Path) -> SrtTrack:
    """Read a DJI SRT file; :class:`TelemetryError` naming the file for one without positions.

    A last block cut short (a file copied while recording) is dropped with a warning; so are
    blocks without a position (lat/lon 0, 0 before a GPS fix, one off the globe, |lat| > 90 or
    |lon| > 180, or a layout not known here).
    """
    path = Path(path)
    if not path.is_file():
        raise TelemetryError(path, "SRT file not found")
    raw = path.read_bytes()
    if not raw.strip():
        raise TelemetryError(path, "empty SRT file (no subtitle blocks)")
    text = raw.decode("utf-8-sig", errors="replace").replace("\r\n", "\n").replace("\r", "\n")
    chunks = [c.strip("\n").split("\n") for c in re.split(r"\n\s*\n", text) if c.strip()]
    blocks: list[SrtBlock] = []
    no_position = 0
    cut = False
    per_frame = bool(re.search(r"(FrameCnt|SrtCnt)\s*:", text))
    for k, lines in enumerate(chunks):
        _, block = _parse_block(k + 1, lines)
        if block is None or (block.lat == 0.0 and block.lon == 0.0):
            if k == len(chunks) - 1 and len(chunks) > 1:
                cut = True
            else:
                no_position += 1
            continue
        blocks.append(block)
    if not blocks:
        raise TelemetryError(
            path, f"no block with a GPS position in {len(chunks)} blocks (not a DJI SRT?)"
        )
    if cut:
        logger.warning("%s: the last block is cut short or has no position; dropped", path)
    if no_position:
        logger.warning("%s: %d blocks without a GPS position skipped", path, no_position)
    if any(math.isnan(b.t) for b in blocks):  # no time ranges: the wall clock gives the times
        if any(b.wall is None for b in blocks):
            raise TelemetryError(path, "blocks have neither a time range nor a date and time")
        w0 = blocks[0].wall
        assert w0 is not None
        blocks = [
            SrtBlock(**{**b.__dict__, "t": (b.wall - w0).total_seconds()})  # type: ignore[operator]
            for b in blocks
        ]
    blocks.sort(key=lambda b: b.t)
    t = np.array([b.t for b in blocks])
    keep = np.r_[True, np.diff(t) > 0]
    if not keep.all():
        logger.warning("%s: %d blocks repeat an earlier time; dropped", path, int((~keep).sum()))
        blocks = [b for b, k in zip(blocks, keep, strict=True) if k]
    return SrtTrack(path=path, blocks=tuple(blocks), per_frame=per_frame)
