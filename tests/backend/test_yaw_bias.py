"""The compass's yaw bias as a state, seen through VO and GPS velocity (synthetic flight)."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest

from eyesky.backend.estimator import Estimator, batch_estimate
from eyesky.backend.keyframes import Keyframer
from eyesky.config import EstimatorConfig
from eyesky.io.flight import velocity_fixes_at_frames
from eyesky.records import FrameMeasurements, TimeSeries, VelocityFix

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import CAMERA, world  # noqa: E402

OFF = dataclasses.replace(EstimatorConfig(), yaw_bias=False, gps_velocity=False)


def _flight(rng: np.random.Generator, bias_deg: float, frames: int = 330):
    """11 s at 30 fps, no objects (the camera alone): the logged yaw off by ``bias_deg``,
    0.3° of white heading noise, oracle-like VO, 5 Hz GPS velocity with 0.1 m/s noise."""
    return world(
        rng,
        frames=frames,
        objects=0,
        gps_noise=1.2,
        tilt_noise_deg=0.1,
        yaw_bias_deg=bias_deg,
        yaw_noise_deg=0.3,
        vo_noise=(0.0005, 0.005),
        gps_velocity_hz=5.0,
        gps_velocity_noise=0.1,
    )


def _online(meas, cfg):
    est = Estimator(CAMERA, cfg)
    out = []
    for m in meas:
        out += est.add_frame(m)
    return est, out + est.finish()


def _yaw_error_deg(out, truth) -> np.ndarray:
    e = []
    for f in out:
        R = f.world_T_cam[:3, :3] @ truth[f.frame][0][:3, :3].T
        e.append(math.degrees(math.atan2(R[1, 0], R[0, 0])))
    return np.array(e)


@pytest.mark.parametrize("bias_deg", [1.73, -2.6])
def test_the_bias_is_recovered_within_half_a_degree_after_10_s(rng, bias_deg):
    meas, truth = _flight(rng, bias_deg)
    est, out = _online(meas, EstimatorConfig())
    t = np.asarray(est.stats.yaw_bias_t)
    b = np.degrees(np.asarray(est.stats.yaw_bias))
    after = b[t >= 10.0]
    assert len(after) and np.all(np.abs(after - bias_deg) < 0.5), after[:5]
    assert est.yaw_bias is not None and abs(math.degrees(est.yaw_bias) - bias_deg) < 0.5
    assert out[-1].yaw_bias is not None and est.stats.recoveries == 0
    # and the cameras' heading with it: the old model keeps the compass's error
    new = np.abs(_yaw_error_deg(out, truth))[len(out) // 3 :]
    _, old_out = _online(meas, OFF)
    old = np.abs(_yaw_error_deg(old_out, truth))[len(out) // 3 :]
    assert new.mean() < 0.5 < 0.5 * abs(bias_deg) < old.mean()


def test_the_bias_survives_marginalisation(rng):
    """A 1 s window: the keyframes that saw the bias first are long gone, it stays known."""
    meas, _ = _flight(rng, 2.2)
    cfg = dataclasses.replace(EstimatorConfig(), lag_s=1.0, marginalize_every_s=0.0)
    est, _ = _online(meas, cfg)
    t = np.asarray(est.stats.yaw_bias_t)
    b = np.degrees(np.asarray(est.stats.yaw_bias))
    assert np.all(np.abs(b[t >= 10.0] - 2.2) < 0.5)
    assert np.std(b[t >= 8.0]) < 0.2  # settled, not re-learnt every window


def test_batch_estimates_the_bias_too(rng):
    meas, _ = _flight(rng, -1.4, frames=240)
    out = batch_estimate(CAMERA, meas, EstimatorConfig())
    assert out[0].yaw_bias is not None and abs(math.degrees(out[0].yaw_bias) + 1.4) < 0.5


def test_switches_off(rng):
    meas, _ = _flight(rng, 2.0, frames=60)
    est, out = _online(meas, OFF)
    assert est.yaw_bias is None and out[-1].yaw_bias is None and not len(est.stats.yaw_bias)
    assert est._builder.stats_velocity == 0
    est, _ = _online(meas, EstimatorConfig())
    # each fix once, on the keyframes half a span before and after it (none yet for the last)
    half = 0.5 * EstimatorConfig().gps_velocity_span_s
    fixes = [f.time for m in meas for f in m.gps_velocity]
    assert est._builder.stats_velocity == sum(f + half - 0.05 <= meas[-1].time for f in fixes)


def test_the_bias_is_carried_through_a_solver_failure(rng, monkeypatch):
    meas, _ = _flight(rng, 1.9)
    est = Estimator(CAMERA, EstimatorConfig())
    real = gtsam.IncrementalFixedLagSmoother.update
    calls = {"n": 0}

    def flaky(self, *a):
        calls["n"] += 1
        if calls["n"] == 90:
            raise RuntimeError("Indeterminant linear system (injected)")
        return real(self, *a)

    monkeypatch.setattr(gtsam.IncrementalFixedLagSmoother, "update", flaky)
    for m in meas:
        est.add_frame(m)
    est.finish()
    assert est.stats.recoveries == 1
    t = np.asarray(est.stats.yaw_bias_t)
    b = np.degrees(np.asarray(est.stats.yaw_bias))
    after = b[(t > 9.2) & (t < 9.8)]  # just after the restart: not back at the prior's 0
    assert len(after) and np.all(np.abs(after - 1.9) < 0.6)


def test_velocity_fixes_each_go_to_one_frame_and_one_keyframe():
    log_t = 100.0 + np.arange(10) / 30.0
    fix_t = np.array([99.9, 100.0, 100.05, 100.06, 100.19, 100.31, 100.5])
    series = TimeSeries(fix_t, np.tile([1.0, 2.0, np.nan], (7, 1)), ("east", "north", "up"))
    per_frame = velocity_fixes_at_frames(series, log_t)
    times = [round(f.time, 6) for fs in per_frame for f in fs]
    assert times == [0.0, 0.05, 0.06, 0.19]  # before the first / after the last: dropped
    assert [len(fs) for fs in per_frame] == [1, 0, 2, 0, 0, 0, 1, 0, 0, 0]
    frames = [
        FrameMeasurements(k + 1, float(log_t[k] - 100.0), None, None, None, gps_velocity=fs)
        for k, fs in enumerate(per_frame)
    ]
    kf = Keyframer(0.1)
    keys = [km for km in map(kf.push, frames) if km is not None]
    last = kf.close()
    keys += [last] if last is not None else []
    assert [round(f.time, 6) for km in keys for f in km.gps_velocity] == times
    back = FrameMeasurements.from_json(json.loads(json.dumps(frames[2].to_json())))
    assert len(back.gps_velocity) == 2 and np.isnan(back.gps_velocity[0].world_v[2])
    np.testing.assert_array_equal(back.gps_velocity[1].world_v[:2], [1.0, 2.0])
    assert isinstance(back.gps_velocity[0], VelocityFix)
