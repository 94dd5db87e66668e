"""Issue 14: sensor faults found where the flight enters (``eyesky.io.sensor_checks``)."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from eyesky.io.sensor_checks import check_detections, check_telemetry, clock_offset, frame_runs
from eyesky.io.telemetry import (
    ATTITUDE_COLUMNS,
    BARO_COLUMNS,
    GPS_COLUMNS,
    GPS_VELOCITY_COLUMNS,
)
from eyesky.records import Boxes, SensorFault, Telemetry, TimeSeries

T0, FPS, N = 1000.0, 30.0, 301  # the video: log time 1000-1010 s


def _telemetry(rng: np.random.Generator, span: tuple[float, float] = (990.0, 1015.0)) -> Telemetry:
    """A clean log: a drone climbing at 1 m/s, flying east at 5 m/s, turning at 20 deg/s."""
    a, b = span
    tb = np.arange(a, b, 1 / 25)
    alt = 10.0 + (tb - a) + rng.normal(0, 0.15, len(tb))
    ta = np.arange(a, b, 1 / 40)
    att = np.column_stack([rng.normal(0, 0.005, (len(ta), 2)), np.radians(20.0) * (ta - a)])
    att[:, 2] = np.angle(np.exp(1j * (att[:, 2] + rng.normal(0, np.radians(0.3), len(ta)))))
    tg = np.arange(a, b, 1 / 5)
    east = 5.0 * (tg - a) + rng.normal(0, 0.3, len(tg))
    north = rng.normal(0, 0.3, len(tg))
    gps = np.column_stack([east, north, 10 + (tg - a), np.zeros((len(tg), 5))])
    vel = np.column_stack([np.full(len(tg), 5.0), np.zeros(len(tg)), np.ones(len(tg))])
    return Telemetry(
        source=Path("log.tlog"),
        baro=TimeSeries(tb, np.column_stack([alt, np.full(len(tb), 1000.0)]), BARO_COLUMNS),
        attitude=TimeSeries(ta, att, ATTITUDE_COLUMNS, angular=(0, 1, 2)),
        gps=TimeSeries(tg, gps, GPS_COLUMNS),
        home=None,
        camera_triggers=T0 + np.arange(N) / FPS,
        gps_velocity=TimeSeries(tg, vel, GPS_VELOCITY_COLUMNS),
    )


def _edit(ts: TimeSeries, t0: float, t1: float, col: int, add: float = 0.0, drop: bool = False):
    inside = (ts.t >= t0) & (ts.t < t1)
    if drop:
        return TimeSeries(ts.t[~inside], ts.values[~inside], ts.columns, ts.angular)
    v = ts.values.copy()
    v[inside, col] += add
    return TimeSeries(ts.t, v, ts.columns, ts.angular)


def _check(tel: Telemetry, first_frame_time: float = T0) -> list[SensorFault]:
    return list(check_telemetry(tel, first_frame_time, N, FPS).faults)


def _one(faults: list[SensorFault]) -> SensorFault:
    assert len(faults) == 1, faults
    return faults[0]


def test_a_clean_log_has_no_faults(rng) -> None:
    tel = _telemetry(rng)
    check = check_telemetry(tel, T0, N, FPS)
    assert check.faults == () and check.masked == {}


def test_baro_dropout(rng) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, baro=_edit(tel.baro, 1004.0, 1009.0, 0, drop=True))
    check = check_telemetry(tel, T0, N, FPS)
    f = _one(list(check.faults))
    assert (f.sensor, f.kind) == ("baro", "dropout")
    assert f.start_s == pytest.approx(4.0, abs=0.05) and f.end_s == pytest.approx(9.0, abs=0.05)
    assert check.masked["baro"][0] == pytest.approx((1004.0, 1009.0), abs=0.05)


@pytest.mark.parametrize("step", [50.0, 5.0, -3.0])
def test_baro_step_and_back(rng, step: float) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, baro=_edit(tel.baro, 1004.0, 1006.0, 0, add=step))
    check = check_telemetry(tel, T0, N, FPS)
    f = _one(list(check.faults))
    assert (f.sensor, f.kind) == ("baro", "step")
    assert f.start_s == pytest.approx(4.0, abs=0.05) and f.end_s == pytest.approx(6.0, abs=0.05)
    jumped = re.search(r"jumped ([\d.]+) m", f.detail)
    assert jumped is not None and float(jumped.group(1)) == pytest.approx(abs(step), abs=0.5)
    # masked from the last good sample before the step (frames between are half off)
    assert check.masked["baro"][0] == pytest.approx((1004.0 - 0.04, 1006.0), abs=0.05)


def test_baro_step_that_stays_lasts_to_the_end(rng) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, baro=_edit(tel.baro, 1004.0, 2000.0, 0, add=20.0))
    f = _one(_check(tel))
    assert f.kind == "step" and f.end_s == 10.0


def test_a_fast_climb_is_not_a_step(rng) -> None:
    tel = _telemetry(rng)
    t = tel.baro.t
    v = tel.baro.values.copy()
    v[:, 0] += 6.0 * np.clip(t - 1004.0, 0, 3)  # 6 m/s for 3 s, on top of the 1 m/s climb
    assert _check(replace(tel, baro=TimeSeries(t, v, BARO_COLUMNS))) == []


def test_gps_glitch(rng) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, gps=_edit(tel.gps, 1004.0, 1006.0, 0, add=100.0))
    check = check_telemetry(tel, T0, N, FPS)
    f = _one(list(check.faults))
    assert (f.sensor, f.kind) == ("gps", "jump") and "off the track" in f.detail
    assert f.start_s == pytest.approx(4.0, abs=0.21) and f.end_s == pytest.approx(6.0, abs=0.21)
    assert check.masked["gps"][0] == pytest.approx((1004.0 - 0.2, 1006.0), abs=0.21)


def test_gps_glitch_without_velocity(rng) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, gps=_edit(tel.gps, 1004.0, 1006.0, 1, add=-80.0), gps_velocity=None)
    assert _one(_check(tel)).kind == "jump"


def test_gps_loss(rng) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, gps=_edit(tel.gps, 1004.0, 1014.0, 0, drop=True))
    f = _one(_check(tel))
    assert (f.sensor, f.kind) == ("gps", "dropout")
    # clipped to the video's end (frame 301 at 10 s)
    assert f.start_s == pytest.approx(3.8, abs=0.21) and f.end_s == 10.0


def test_yaw_step_reported_not_masked(rng) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, attitude=_edit(tel.attitude, 1004.0, 1007.0, 2, add=np.radians(10.0)))
    check = check_telemetry(tel, T0, N, FPS)
    f = _one(list(check.faults))
    assert (f.sensor, f.kind) == ("attitude", "step") and "yaw jumped" in f.detail
    assert f.start_s == pytest.approx(4.0, abs=0.03) and f.end_s == pytest.approx(7.0, abs=0.03)
    assert "attitude" not in check.masked


def test_a_fast_smooth_yaw_swing_is_not_a_step(rng) -> None:
    tel = _telemetry(rng)
    t = tel.attitude.t
    u = np.clip((t - 1003.0) / 0.9, 0, 1)
    v = tel.attitude.values.copy()
    v[:, 2] = np.angle(
        np.exp(1j * (v[:, 2] + np.radians(90.0) * (u - np.sin(2 * np.pi * u) / (2 * np.pi))))
    )
    assert _check(replace(tel, attitude=TimeSeries(t, v, ATTITUDE_COLUMNS, (0, 1, 2)))) == []


@pytest.mark.parametrize("kind", ["baro", "attitude", "gps"])
def test_a_kind_missing_from_the_log(rng, kind: str) -> None:
    f = _one(_check(replace(_telemetry(rng), **{kind: None})))
    assert (f.sensor, f.kind) == (kind, "missing")
    assert (f.start_s, f.end_s) == (0.0, 10.0)


def test_log_shorter_than_the_video(rng) -> None:
    tel = _telemetry(rng, span=(990.0, 1008.0))
    faults = _check(tel)
    assert {f.sensor for f in faults} == {"baro", "attitude", "gps"}
    for f in faults:
        assert f.kind == "missing" and "before the last frame" in f.detail
        assert f.start_s == pytest.approx(8.0, abs=0.21)


def test_log_starting_after_the_video(rng) -> None:
    faults = _check(_telemetry(rng, span=(1002.0, 1015.0)))
    assert {(f.sensor, f.kind) for f in faults} == {
        (s, "missing") for s in ("baro", "attitude", "gps")
    }
    assert all(f.start_s == 0.0 and f.end_s == pytest.approx(2.0, abs=0.05) for f in faults)


def test_clock_offset_against_the_camera_triggers(rng) -> None:
    tel = _telemetry(rng)
    f = _one(_check(tel, first_frame_time=T0 + 0.5))
    assert (f.sensor, f.kind) == ("telemetry", "clock_offset") and "-0.50 s" in f.detail
    assert _check(tel, first_frame_time=T0 + 0.01) == []  # within a frame's time
    # triggers that are not one per frame say nothing about frame 1
    assert _check(replace(tel, camera_triggers=tel.camera_triggers[::10]), T0 + 0.5) == []


def test_faults_outside_the_video_are_not_reported(rng) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, baro=_edit(tel.baro, 992.0, 995.0, 0, add=30.0))
    assert _check(tel) == []


def _dets(counts: np.ndarray) -> Boxes:
    frame = np.repeat(np.arange(1, len(counts) + 1), counts)
    return Boxes.from_arrays(frame=frame, ltwh=np.tile([10.0, 10.0, 5.0, 12.0], (len(frame), 1)))


def test_detections_missing_and_burst(rng) -> None:
    counts = rng.poisson(6, N) + 1  # never empty by chance
    counts[120:180] = 0  # 2 s without
    counts[200:230] += 20  # a burst of false positives
    faults = check_detections(_dets(counts), N, FPS)
    assert [(f.kind, f.start_s, f.end_s) for f in faults] == [
        ("missing", 4.0, round(179 / FPS, 3)),
        ("burst", round(200 / FPS, 3), round(229 / FPS, 3)),
    ]
    assert all(f.sensor == "detections" for f in faults)


def test_sparse_detections_are_not_missing(rng) -> None:
    counts = (rng.random(N) < 0.05).astype(int)  # an empty scene: a false positive now and then
    assert check_detections(_dets(counts), N, FPS) == []
    assert check_detections(Boxes.empty(), N, FPS) == []


def test_frame_runs() -> None:
    flags = np.array([0, 1, 1, 0, 0, 1, 0, 1], bool)
    assert frame_runs(flags, np.arange(8) / 10) == [(0.1, 0.2, 2), (0.5, 0.5, 1), (0.7, 0.7, 1)]
    assert frame_runs(np.zeros(3, bool), np.arange(3) / 10.0) == []


def test_clock_offset_measured_from_the_triggers(rng) -> None:
    tel = _telemetry(rng)
    trig = tel.camera_triggers
    assert clock_offset(trig, T0 + 0.5, N, FPS) == pytest.approx(-0.5, abs=1e-9)
    assert clock_offset(trig, T0, N, FPS) == pytest.approx(0.0, abs=1e-9)
    late = trig.copy()
    late[::7] += 0.2  # a few stamps late: the median holds
    assert clock_offset(late, T0 + 0.5, N, FPS) == pytest.approx(-0.5, abs=1e-9)
    # stamps scattered by a frame and more cannot place frame 1
    assert clock_offset(trig + rng.uniform(-1.5, 1.5, N) / FPS, T0 + 0.5, N, FPS) is None
    assert clock_offset(trig[::2], T0 + 0.5, N, FPS) is None  # not one per frame


def test_a_corrected_clock_is_reported_and_the_other_faults_follow_it(rng) -> None:
    tel = _telemetry(rng)
    tel = replace(tel, baro=_edit(tel.baro, 1004.0, 1005.0, 0, add=30.0))
    # the manifest puts frame 1 at 1000.5 s, the triggers at 1000 s
    off = _check(tel, first_frame_time=T0 + 0.5)
    corrected = list(check_telemetry(tel, T0 + 0.5, N, FPS, clock_correction_s=-0.5).faults)
    clock = [f for f in corrected if f.kind == "clock_offset"]
    assert len(clock) == 1 and "corrected by -0.500 s" in clock[0].detail
    assert "not corrected" in next(f for f in off if f.kind == "clock_offset").detail
    step = next(f for f in corrected if f.kind == "step")
    assert step.start_s == pytest.approx(4.0, abs=0.05)  # on the triggers' clock
    assert next(f for f in off if f.kind == "step").start_s == pytest.approx(3.5, abs=0.05)
