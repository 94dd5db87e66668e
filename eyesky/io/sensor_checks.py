"""Sensor faults found where a flight enters: the log's kinds, its clock and the detections.

Run by :func:`eyesky.io.flight.load_flight`; what is found is logged (one warning per fault)
and reported in ``summary.json``'s ``faults`` (FORMATS.md), as
:class:`~eyesky.records.SensorFault` stretches of video time.  The frames' own faults (VO
lost, frozen frames) are found by the frontend as the run goes
(:meth:`eyesky.frontend.stage.Frontend.faults`).

What is looked for, per kind of the log (times on the log's clock, compared with the video's
span ``first_frame_time + [0, (N - 1)/fps]``):

- ``missing``: no sample of the kind in the log, or none before a late start or after an
  early end of it while the video runs (a log shorter than the video);
- ``dropout``: a gap between samples longer than :data:`GAP_S` (and than
  :data:`GAP_PERIODS` of the kind's median sample period);
- ``step`` (barometer): the height jumping between two samples by more than
  :data:`BARO_STEP_M` plus what the vehicle can climb (:data:`BARO_MAX_RATE_MPS`) in
  between; the fault lasts while the summed jumps keep it off (until it steps back);
- ``jump`` (GPS): a horizontal fix off the last by more than :data:`GPS_JUMP_M` plus the
  distance flown (the GPS velocity times the interval, or :data:`GPS_MAX_SPEED_MPS` without
  velocity); it lasts until the positions jump back (or the next gap);
- ``step`` (attitude): the yaw turning between two samples by more than :data:`YAW_STEP_DEG`
  beyond the median turn of its neighbours (a compass disturbed; a real turn is smooth);
- ``clock_offset`` (telemetry): the log's ``CAMERA_TRIGGER`` stamps, where there is one per
  frame, placing frame 1 more than :data:`CLOCK_TOLERANCE_S` away from ``first_frame_time``
  (:func:`clock_offset`); the flight's frame times are then corrected by it
  (``flight.yaml`` ``clock_sync: camera_trigger``, the default) and the fault says so;
- detections ``missing``: at least :data:`NO_DETECTIONS_S` of frames without a detection in
  a flight with :data:`MIN_DETECTIONS_PER_FRAME` or more per frame around them; ``burst``:
  frames with far more detections than the flight's median (:data:`BURST_FACTOR`).

``masked`` gives, per kind of the log, the stretches of the log's clock whose samples are not
to be used (dropouts, steps and jumps): :func:`eyesky.io.flight.frame_telemetry` gives the
frames there no sample of that kind, so a gap is a gap (not a line drawn across it) and a
jumped reading is no reading.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from eyesky.records import Boxes, FaultKind, FaultSensor, SensorFault, Telemetry, TimeSeries

logger = logging.getLogger(__name__)

__all__ = [
    "SensorCheck",
    "check_detections",
    "check_flight",
    "check_telemetry",
    "clock_offset",
    "frame_runs",
]

Array = NDArray[np.float64]

#: [s] the shortest gap between samples that is a dropout (for any kind) ...
GAP_S = 0.5
#: ... and in median sample periods of the kind (5 Hz GPS: 1 s).
GAP_PERIODS = 5.0
#: [m] a barometer jump larger than this (plus the climb) is a step.
BARO_STEP_M = 1.5
#: [m/s] the fastest climb or descent of a multicopter (DJI: 6 m/s; with margin).
BARO_MAX_RATE_MPS = 10.0
#: [m] a GPS fix farther than this from the last (plus the distance flown) is a jump.
GPS_JUMP_M = 10.0
#: [m/s] the error of the GPS velocity over one interval, and the fastest flight without one.
GPS_VEL_ERROR_MPS, GPS_MAX_SPEED_MPS = 3.0, 30.0
#: [deg] a yaw change between two samples this far from its neighbours' is a step.
YAW_STEP_DEG = 4.0
#: [s] camera triggers farther than this from first_frame_time are a clock offset.
CLOCK_TOLERANCE_S = 0.05
#: [frame periods] the triggers measure frame 1's time only where their median distance from
#: a steady frame clock (after the offset) is below this: a log whose stamps jitter by more
#: (a ground station's receive times over a bad link) cannot place a frame.
CLOCK_MAX_SPREAD_FRAMES = 0.25
#: [s] the largest offset corrected: farther off, first_frame_time is on another clock or
#: zone (an hour, a .bin's boot clock) rather than a camera late by a few frames, and the
#: manifest is to be fixed (a video the log then does not overlap stays an error).
CLOCK_MAX_CORRECTION_S = 5.0
#: [s] the shortest stretch without detections reported, and the detections per frame the
#: seconds around it must average.
NO_DETECTIONS_S, MIN_DETECTIONS_PER_FRAME = 1.0, 2.0
#: A burst: frames with more than max(median + BURST_MIN_EXTRA, BURST_FACTOR x median)
#: detections, for at least BURST_MIN_FRAMES frames (gaps shorter than that closed).
BURST_MIN_EXTRA, BURST_FACTOR, BURST_MIN_FRAMES = 10, 2.0, 3

_KINDS: tuple[tuple[FaultSensor, str, str], ...] = (
    ("baro", "baro", "SCALED_PRESSURE / BARO"),
    ("attitude", "attitude", "ATTITUDE / ATT"),
    ("gps", "gps", "GPS fixes"),
)


@dataclass(frozen=True)
class SensorCheck:
    """What the checks found: ``faults`` (video time) and, per kind of the log ("baro",
    "attitude", "gps"), ``masked`` stretches ``(t0, t1)`` of the log's clock [s] whose samples
    are not to be used."""

    faults: tuple[SensorFault, ...] = ()
    masked: dict[str, tuple[tuple[float, float], ...]] = field(default_factory=dict)


@dataclass
class _Found:
    """Faults on the log's clock, turned into video time at the end."""

    t_first: float
    t_last: float
    fps: float
    faults: list[SensorFault] = field(default_factory=list)
    masked: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    def add(
        self,
        sensor: FaultSensor,
        kind: FaultKind,
        t0: float,
        t1: float,
        detail: str,
        mask: bool = True,
        mask_from: float | None = None,
    ) -> None:
        """A fault over ``[t0, t1]`` of the log's clock; kept where it overlaps the video.
        ``mask``: its samples are not to be used, from ``mask_from`` (the last good sample
        before it: a frame between that and the first bad one is half bad) or ``t0``."""
        end = self.t_last
        if t1 < self.t_first or t0 > end:
            return
        if mask:
            self.masked.setdefault(sensor, []).append((t0 if mask_from is None else mask_from, t1))
        s, e = max(t0, self.t_first) - self.t_first, min(t1, end) - self.t_first
        self.faults.append(SensorFault(sensor, kind, round(s, 3), round(e, 3), detail))


def check_flight(
    telemetry: Telemetry,
    detections: Boxes,
    first_frame_time: float,
    n_frames: int,
    fps: float,
    clock_correction_s: float = 0.0,
) -> SensorCheck:
    """Every check on a loaded flight (its log and its detections); each fault logged.
    ``clock_correction_s``: see :func:`check_telemetry`."""
    tel = check_telemetry(telemetry, first_frame_time, n_frames, fps, clock_correction_s)
    faults = (*tel.faults, *check_detections(detections, n_frames, fps))
    for f in faults:
        logger.warning(
            "%s: %s %s from %.2f s to %.2f s of video: %s",
            telemetry.source,
            f.sensor,
            f.kind.replace("_", " "),
            f.start_s,
            f.end_s,
            f.detail,
        )
    return SensorCheck(faults, tel.masked)


def check_telemetry(
    telemetry: Telemetry,
    first_frame_time: float,
    n_frames: int,
    fps: float,
    clock_correction_s: float = 0.0,
) -> SensorCheck:
    """The log's faults while the video runs (module docstring); ``masked`` on its clock.

    ``first_frame_time``: the manifest's [s on the log's clock]; ``clock_correction_s``: what
    the flight's frame times are shifted by (:func:`clock_offset`, 0: none): frame 1 is at
    ``first_frame_time + clock_correction_s`` for every check but the clock's own, which
    compares the triggers with the manifest's time and says whether it was corrected.
    """
    t_first = float(first_frame_time) + float(clock_correction_s)
    found = _Found(t_first, t_first + (n_frames - 1) / fps, fps)
    for sensor, attr, what in _KINDS:
        ts: TimeSeries | None = getattr(telemetry, attr)
        if _coverage(found, sensor, ts, what):
            assert ts is not None
            if sensor == "baro":
                _baro_steps(found, ts)
            elif sensor == "gps":
                _gps_jumps(found, ts, telemetry.gps_velocity)
            else:
                _yaw_steps(found, ts)
    _clock(found, telemetry.camera_triggers, float(first_frame_time), n_frames, clock_correction_s)
    found.faults.sort(key=lambda f: (f.start_s, f.sensor))
    masked = {k: tuple(_merge(v)) for k, v in found.masked.items()}
    return SensorCheck(tuple(found.faults), masked)


def _merge(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def _coverage(found: _Found, sensor: FaultSensor, ts: TimeSeries | None, what: str) -> bool:
    """``missing`` and ``dropout`` faults of one kind; False when it has no samples at all."""
    t_first, t_last = found.t_first, found.t_last
    if ts is None or len(ts) == 0:
        found.add(sensor, "missing", t_first, t_last, f"no {what} in the log", mask=False)
        return False
    t = ts.t
    period = float(np.median(np.diff(t))) if len(t) > 1 else math.inf
    gap = max(GAP_S, GAP_PERIODS * period) if math.isfinite(period) else GAP_S
    frame = 1.0 / found.fps
    if t[0] > t_first + frame:
        found.add(
            sensor,
            "missing",
            t_first,
            float(t[0]),
            f"the log's {what} start {t[0] - t_first:.2f} s after frame 1",
            mask=False,
        )
    if t[-1] < t_last - frame:
        found.add(
            sensor,
            "missing",
            float(t[-1]),
            t_last,
            f"the log's {what} end {t_last - t[-1]:.2f} s before the last frame",
            mask=False,
        )
    dt = np.diff(t)
    for i in np.flatnonzero(dt > gap):
        found.add(sensor, "dropout", float(t[i]), float(t[i + 1]), f"no {what} for {dt[i]:.2f} s")
    return True


def _offset_spans(
    t: Array, jumps: NDArray[np.intp], sizes: Array, threshold: float, resets: Array
) -> list[tuple[float, float, float]]:
    """Stretches where the summed jumps (``sizes`` (J, D) at samples ``jumps``) exceed
    ``threshold``: (start, end, largest offset); the sum restarts at each time in ``resets``."""
    spans: list[tuple[float, float, float]] = []
    off = np.zeros(sizes.shape[1] if sizes.ndim > 1 else 1)
    start: float | None = None
    peak = 0.0
    for j, i in enumerate(jumps):
        ti = float(t[i])
        if start is not None and np.any((resets > start) & (resets <= ti)):
            r = float(resets[(resets > start) & (resets <= ti)][0])
            spans.append((start, r, peak))
            off[:], start, peak = 0.0, None, 0.0
        off = off + np.atleast_1d(sizes[j])
        mag = float(np.linalg.norm(off))
        if mag > threshold and start is None:
            start, peak = ti, mag
        elif mag > threshold:
            peak = max(peak, mag)
        elif start is not None:
            spans.append((start, ti, peak))
            start, peak = None, 0.0
            off[:] = 0.0  # back on the track: forget the rounding of the sum
    if start is not None:
        later = resets[resets > start]
        spans.append((start, float(later[0]) if len(later) else float(t[-1]), peak))
    return spans


def _before(t: Array, t0: float) -> float:
    """The sample time before ``t0`` (``t0`` itself for the first)."""
    i = int(np.searchsorted(t, t0))
    return float(t[i - 1]) if i > 0 else t0


def _gaps(t: Array) -> Array:
    """Times where a dropout ends (the first sample after a gap)."""
    if len(t) < 2:
        return np.zeros(0)
    dt = np.diff(t)
    gap = max(GAP_S, GAP_PERIODS * float(np.median(dt)))
    return t[1:][dt > gap]


def _baro_steps(found: _Found, ts: TimeSeries) -> None:
    t, alt = ts.t, ts.column("alt")
    if len(t) < 2:
        return
    d, dt = np.diff(alt), np.diff(t)
    jumps = np.flatnonzero(np.abs(d) > BARO_STEP_M + BARO_MAX_RATE_MPS * dt) + 1
    if not len(jumps):
        return
    sizes = d[jumps - 1][:, None]
    for t0, t1, peak in _offset_spans(t, jumps, sizes, BARO_STEP_M / 2, np.zeros(0)):
        found.add(
            "baro",
            "step",
            t0,
            t1,
            f"the barometer jumped {peak:.1f} m and back",
            mask_from=_before(t, t0),
        )


def _gps_jumps(found: _Found, ts: TimeSeries, velocity: TimeSeries | None) -> None:
    t = ts.t
    if len(t) < 2:
        return
    en = np.column_stack([ts.column("east"), ts.column("north")])
    d, dt = np.diff(en, axis=0), np.diff(t)
    tm = 0.5 * (t[1:] + t[:-1])
    allowed = GPS_JUMP_M + GPS_MAX_SPEED_MPS * dt
    if velocity is not None and len(velocity):
        v = velocity.at(tm)[:, [velocity.columns.index("east"), velocity.columns.index("north")]]
        ok = np.all(np.isfinite(v), axis=1)
        d = np.where(ok[:, None], d - np.nan_to_num(v) * dt[:, None], d)
        allowed = np.where(ok, GPS_JUMP_M + GPS_VEL_ERROR_MPS * dt, allowed)
    jumps = np.flatnonzero(np.linalg.norm(d, axis=1) > allowed) + 1
    if not len(jumps):
        return
    for t0, t1, peak in _offset_spans(t, jumps, d[jumps - 1], GPS_JUMP_M / 2, _gaps(t)):
        found.add(
            "gps",
            "jump",
            t0,
            t1,
            f"GPS positions {peak:.0f} m off the track",
            mask_from=_before(t, t0),
        )


def _yaw_steps(found: _Found, ts: TimeSeries) -> None:
    t, yaw = ts.t, ts.column("yaw")
    if len(t) < 8:
        return
    d = np.degrees(np.angle(np.exp(1j * np.diff(yaw))))
    n = len(d)
    # the median turn of the 3 intervals on each side (not the interval itself)
    idx = np.arange(n)[:, None] + np.r_[-3:0, 1:4][None, :]
    near = np.median(d[np.clip(idx, 0, n - 1)], axis=1)
    jumps = np.flatnonzero(np.abs(d - near) > YAW_STEP_DEG) + 1
    if not len(jumps):
        return
    sizes = (d - near)[jumps - 1][:, None]
    for t0, t1, peak in _offset_spans(t, jumps, sizes, YAW_STEP_DEG / 2, _gaps(t)):
        # reported, not masked: without attitude a frame has no 3D at all, and the
        # estimator's yaw-bias state is the place for a compass that is off
        found.add("attitude", "step", t0, t1, f"the yaw jumped {peak:.1f} deg and back", mask=False)


def clock_offset(
    triggers: Array, first_frame_time: float, n_frames: int, fps: float
) -> float | None:
    """What the camera triggers put frame 1 off ``first_frame_time`` by [s] (trigger minus
    manifest), or None where they cannot tell: not one trigger per frame (give or take 1 %),
    not at the frame rate, or stamps too scattered about a steady frame clock
    (:data:`CLOCK_MAX_SPREAD_FRAMES`).  The median over every frame, so a few late stamps do
    not move it."""
    trig = np.asarray(triggers, float)
    if len(trig) < 2 or abs(len(trig) - n_frames) > max(2, n_frames // 100):
        return None
    if abs(float(np.median(np.diff(trig))) * fps - 1.0) > 0.05:
        return None
    m = min(len(trig), n_frames)
    res = trig[:m] - float(first_frame_time) - np.arange(m) / fps
    offset = float(np.median(res))
    if float(np.median(np.abs(res - offset))) * fps > CLOCK_MAX_SPREAD_FRAMES:
        return None
    return offset


def _clock(
    found: _Found, triggers: Array, first_frame_time: float, n_frames: int, correction: float
) -> None:
    """A clock offset the triggers measure against the manifest's ``first_frame_time``."""
    offset = clock_offset(triggers, first_frame_time, n_frames, found.fps)
    if offset is None or abs(offset) <= CLOCK_TOLERANCE_S:
        return
    if abs(correction - offset) <= 1e-9:
        what = f"; the frame times are corrected by {offset:+.3f} s"
    elif correction == 0.0 and abs(offset) > CLOCK_MAX_CORRECTION_S:
        what = f"; not corrected (more than {CLOCK_MAX_CORRECTION_S:g} s: fix first_frame_time)"
    elif correction == 0.0:
        what = "; not corrected (flight.yaml clock_sync: manifest)"
    else:
        what = f"; the frame times are shifted by {correction:+.3f} s"
    found.add(
        "telemetry",
        "clock_offset",
        found.t_first,
        found.t_last,
        f"CAMERA_TRIGGER puts frame 1 {offset:+.2f} s from first_frame_time{what}",
        mask=False,
    )


def frame_runs(flags: NDArray[np.bool_], times: Array) -> list[tuple[float, float, int]]:
    """Runs of True in per-frame ``flags`` (row k: frame k + 1 at video time ``times[k]``
    [s]): the first and the last frame's time of each, and its length in frames."""
    f = np.r_[False, np.asarray(flags, bool), False]
    starts = np.flatnonzero(~f[:-1] & f[1:])
    ends = np.flatnonzero(f[:-1] & ~f[1:])
    return [
        (float(times[s]), float(times[e - 1]), int(e - s))
        for s, e in zip(starts, ends, strict=True)
    ]


def check_detections(detections: Boxes, n_frames: int, fps: float) -> list[SensorFault]:
    """Stretches without detections, and bursts of them (module docstring)."""
    if n_frames < 1 or len(detections) == 0:
        return []
    frames = detections.frame[(detections.frame >= 1) & (detections.frame <= n_frames)]
    counts = np.bincount(frames - 1, minlength=n_frames)[:n_frames].astype(float)
    times = np.arange(n_frames) / fps
    out: list[SensorFault] = []
    around = max(1, int(round(2.0 * fps)))
    for s, e, n in frame_runs(counts == 0, times):
        if n / fps < NO_DETECTIONS_S:
            continue
        a = int(round(s * fps))
        near = np.r_[counts[max(0, a - around) : a], counts[a + n : a + n + around]]
        if len(near) and near.mean() >= MIN_DETECTIONS_PER_FRAME:
            out.append(
                SensorFault(
                    "detections",
                    "missing",
                    round(s, 3),
                    round(e, 3),
                    f"no detections in {n} frames, {near.mean():.1f} per frame around",
                )
            )
    med = float(np.median(counts))
    limit = max(med + BURST_MIN_EXTRA, BURST_FACTOR * med)
    high = counts > limit
    for s, _, n in frame_runs(~high, times):  # close gaps of a few frames inside a burst
        a = int(round(s * fps))
        if 0 < a and a + n < n_frames and n < BURST_MIN_FRAMES:
            high[a : a + n] = True
    for s, e, n in frame_runs(high, times):
        if n >= BURST_MIN_FRAMES:
            a = int(round(s * fps))
            out.append(
                SensorFault(
                    "detections",
                    "burst",
                    round(s, 3),
                    round(e, 3),
                    f"{counts[a : a + n].mean():.0f} detections per frame in {n} frames against "
                    f"a median of {med:.0f}",
                )
            )
    return out
