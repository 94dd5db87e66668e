"""The joint estimator on a synthetic world whose truth is known exactly."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from eyesky.backend.estimator import Estimator, batch_estimate
from eyesky.config import EstimatorConfig
from eyesky.records import FrameMeasurements

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import CAMERA, world  # noqa: E402


def _errors(out, truth):
    obj = [np.linalg.norm(o.world_p - truth[f.frame][1][o.id]) for f in out for o in f.objects]
    cam = [np.linalg.norm(f.world_T_cam[:3, 3] - truth[f.frame][0][:3, 3]) for f in out]
    return np.array(obj), np.array(cam)


def _online(meas, cfg):
    est = Estimator(CAMERA, cfg)
    out = []
    for m in meas:
        out += est.add_frame(m)
    return est, out + est.finish()


WEAK = dataclasses.replace(EstimatorConfig(), birth_velocity_sigma=50.0)


@pytest.mark.parametrize("keyframe_interval_s", [0.0, 0.1])
def test_exact_measurements_recover_the_truth(rng, keyframe_interval_s):
    meas, truth = world(rng, frames=60)
    cfg = dataclasses.replace(WEAK, keyframe_interval_s=keyframe_interval_s)
    est, out = _online(meas, cfg)
    assert [f.frame for f in out] == list(range(1, 61))  # every frame, once, in order
    obj, cam = _errors(out, truth)
    assert obj.max() < 0.01 and cam.max() < 0.01
    assert est.stats.recoveries == 0
    # Covariances are there and sane: metres-scale, positive definite.
    covs = [o.covariance for f in out for o in f.objects]
    assert all(c is not None and np.all(np.linalg.eigvalsh(c) > 0) for c in covs)
    batch = batch_estimate(CAMERA, meas, cfg)
    assert [f.frame for f in batch] == list(range(1, 61))
    b_obj, _ = _errors(batch, truth)
    assert b_obj.max() < 0.01


def test_sloped_ground_is_estimated_from_plane_observations(rng):
    meas, truth = world(rng, frames=45, slope_deg=8.0)
    # The terrain prior (level within 5°) pulls the first frames' 8° plane by up to ~0.5°
    # (objects 5 cm off); here only the observations are under test.
    _, out = _online(meas, dataclasses.replace(WEAK, terrain_sigma_tilt_deg=30.0))
    obj, _ = _errors(out, truth)
    assert obj.max() < 0.05
    n = out[-1].ground[0].world_n
    want = np.array([0.0, -np.tan(np.radians(8.0)), 1.0])
    want /= np.linalg.norm(want)
    assert np.degrees(np.arccos(np.clip(n @ want, -1, 1))) < 0.2


def test_sloped_ground_under_noise(rng):
    """As above with noisy footpoints (2 px) and plane observations (normal 1°, height 0.1 m,
    about the factor's σ): measured over 6 seeds, normal error 0.08-0.38°, object error mean
    0.11-0.25 m, max 0.52 m (exact measurements: < 0.2° and < 0.05 m)."""
    meas, truth = world(
        rng, frames=45, slope_deg=8.0, px_noise=2.0, plane_noise_deg=1.0, plane_height_noise=0.1
    )
    _, out = _online(meas, WEAK)
    obj, _ = _errors(out, truth)
    assert 0.02 < obj.mean() < 0.5 and obj.max() < 1.0  # the noise shows, bounded
    plane = out[-1].ground[0]
    want = np.array([0.0, -np.tan(np.radians(8.0)), 1.0])
    want /= np.linalg.norm(want)
    assert np.degrees(np.arccos(np.clip(plane.world_n @ want, -1, 1))) < 0.8
    assert abs(plane.world_n @ plane.world_point) < 0.15  # the true plane passes the origin


def test_solver_failure_recovers_and_the_run_goes_on(rng):
    meas, truth = world(rng, frames=40)
    est = Estimator(CAMERA, WEAK)

    class Flaky:
        """The real smoother, but its 8th update throws as gtsam does on a bad system."""

        def __init__(self, inner):
            self.inner, self.calls = inner, 0

        def update(self, *a):
            self.calls += 1
            if self.calls == 8:
                raise RuntimeError("Indeterminate linear system detected (injected)")
            return self.inner.update(*a)

        def __getattr__(self, name):
            return getattr(self.inner, name)

    est._smoother = Flaky(est._smoother)
    out = []
    for m in meas:
        out += est.add_frame(m)
    out += est.finish()
    assert est.stats.recoveries == 1
    assert sorted(f.frame for f in out) == list(range(1, 41))
    obj, _ = _errors(
        [f for f in out if np.all([np.isfinite(o.world_p).all() for o in f.objects])], truth
    )
    assert obj.max() < 0.05


def test_measurements_json_round_trip(rng):
    meas, _ = world(rng, frames=3, slope_deg=5.0)
    for m in meas:
        back = FrameMeasurements.from_json(json.loads(json.dumps(m.to_json())))
        assert back.frame == m.frame and len(back.tracks) == len(m.tracks)
        np.testing.assert_allclose(back.world_R_cam, m.world_R_cam)
        np.testing.assert_allclose(back.tracks[0].uv, m.tracks[0].uv)
        np.testing.assert_allclose(back.ground[0].cam_n, m.ground[0].cam_n)


def test_missing_telemetry_degrades_not_crashes(rng):
    meas, truth = world(rng, frames=30)
    holes = [
        dataclasses.replace(m, gps_enu=None, baro_alt=None if m.frame % 7 == 0 else m.baro_alt)
        if 10 <= m.frame <= 20
        else m
        for m in meas
    ]
    est, out = _online(holes, WEAK)
    assert len(out) == 30 and est.stats.recoveries == 0
    obj, _ = _errors(out, truth)
    assert obj.mean() < 0.5


@pytest.mark.parametrize("lag", [0.5, 2.0])
def test_window_length_bounds_latency(rng, lag):
    meas, _ = world(rng, frames=90)
    est = Estimator(CAMERA, dataclasses.replace(WEAK, lag_s=lag))
    first_out = None
    for m in meas:
        if est.add_frame(m) and first_out is None:
            first_out = m.time
    assert first_out is not None and lag - 0.1 <= first_out <= lag + 0.1


def test_batch_never_raises_on_a_marginal_or_an_indeterminate_solve(rng, monkeypatch, caplog):
    """reoptimize died on a marginalCovariance that gtsam could not compute, and on an
    indeterminate system: each object without a marginal gets None (counted, logged), and an
    indeterminate solve is retried with QR and damping before it is one clear error."""
    import gtsam

    import eyesky.backend.estimator as estimator
    from eyesky.errors import EyeskyError

    meas, truth = world(rng, frames=30)
    real_marginals, real_lm = gtsam.Marginals, gtsam.LevenbergMarquardtOptimizer
    calls = {"marginal": 0, "lm": 0}

    class Marginals:
        def __init__(self, *a):
            self.inner = real_marginals(*a)

        def marginalCovariance(self, key):  # noqa: N802 - gtsam's name
            calls["marginal"] += 1
            if calls["marginal"] % 3 == 0:
                raise RuntimeError("Indeterminant linear system detected (injected)")
            return self.inner.marginalCovariance(key)

    def lm(graph, values, params):
        calls["lm"] += 1
        if calls["lm"] == 1:  # the first solve fails as gtsam does on a bad system
            raise RuntimeError("Indeterminant linear system detected (injected)")
        return real_lm(graph, values, params)

    monkeypatch.setattr(estimator.gtsam, "Marginals", Marginals)
    monkeypatch.setattr(estimator.gtsam, "LevenbergMarquardtOptimizer", lm)
    out = batch_estimate(CAMERA, meas, WEAK)
    # One solve (the camera and the ground; the one-way objects are smoothed given them),
    # retried.
    assert [f.frame for f in out] == list(range(1, 31)) and calls["lm"] == 2
    obj, _ = _errors(out, truth)
    assert obj.max() < 0.05  # the damped QR retry still solves it
    covs = [o.covariance for f in out for o in f.objects]
    assert any(c is None for c in covs) and any(c is not None for c in covs)
    assert "marginals could not be computed" in caplog.text

    def always(graph, values, params):
        raise RuntimeError("Indeterminant linear system detected (injected)")

    monkeypatch.setattr(estimator.gtsam, "LevenbergMarquardtOptimizer", always)
    with pytest.raises(EyeskyError, match="the batch solve failed: Indeterminant"):
        batch_estimate(CAMERA, meas, WEAK)


def test_an_unmeasured_ground_cell_stays_level_under_one_way_objects(rng):
    """The objects stand in a ground cell nothing measures (no plane observations): the cell
    must stay at the take-off datum, where the terrain prior puts it.  Coupled to the
    objects (``object_coupling: joint``) least squares moves it: noisy footpoints of walking
    people shrink the scene towards the camera (issue 12's scale pull; on the simulator the
    cell rose metres).  Measured here, worst over 3 seeds: one-way 0.000 m, joint 8.2 m."""
    import dataclasses as dc

    from eyesky.regions import region_of

    cell = region_of(0, 0)
    rises = {}
    for coupling in ("one-way", "joint"):
        worst = 0.0
        for seed in range(3):
            meas, truth = world(np.random.default_rng(seed), frames=90, px_noise=2.0, accel_psd=0.5)
            meas = [
                dc.replace(m, ground=(), tracks=tuple(dc.replace(o, region=cell) for o in m.tracks))
                for m in meas
            ]
            cfg = dc.replace(WEAK, object_coupling=coupling)
            _, out = _online(meas, cfg)
            for f in out:
                for g in f.ground:
                    if g.region == cell:
                        # the plane's height under the objects (x, y ~ 0..20 m)
                        worst = max(worst, abs(float(g.world_point[2])))
        rises[coupling] = worst
    assert rises["one-way"] < 0.05, rises
    assert rises["joint"] > 2 * rises["one-way"] + 0.05, rises
