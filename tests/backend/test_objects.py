"""One-way object tracks smoothed outside the window: the same posterior as in the graph."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import gtsam
import numpy as np

from eyesky import factors
from eyesky.backend.estimator import Estimator, batch_estimate
from eyesky.backend.objects import filter_step, smooth
from eyesky.config import EstimatorConfig

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import CAMERA, world  # noqa: E402


def _chain(rng, n):
    """A random chain: times, position measurements with full covariances, a PSD."""
    t = np.cumsum(rng.uniform(0.05, 0.4, n))
    truth = np.cumsum(rng.normal(0.0, 0.5, (n, 3)), axis=0)
    R = []
    for _ in range(n):
        A = rng.normal(0.0, 0.3, (3, 3))
        R.append(A @ A.T + 0.01 * np.eye(3))
    z = np.array(
        [p + rng.multivariate_normal(np.zeros(3), c) for p, c in zip(truth, R, strict=True)]
    )
    z[n // 2] += 25.0  # one gross outlier, for the robust kernel
    return t, z, np.array(R), np.array([0.5, 0.8, 0.01])


def _gtsam_chain(t, z, R, seen, q, sigma_v, robust_k, at=None):
    """The same chain as a factor graph (priors on positions, the built-in motion factor),
    solved by Levenberg–Marquardt, with its marginals; and the graph's cost at the solution
    and at ``at`` (N, 6) (NaN without)."""
    P = lambda i: gtsam.symbol("p", i)  # noqa: E731
    V = lambda i: gtsam.symbol("v", i)  # noqa: E731
    g = gtsam.NonlinearFactorGraph()
    vals = gtsam.Values()
    g.add(gtsam.PriorFactorPoint3(V(0), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, sigma_v)))
    for i in range(len(t)):
        vals.insert(P(i), z[0] if not seen[i] else z[i])
        vals.insert(V(i), np.zeros(3))
        if seen[i]:
            noise = gtsam.noiseModel.Gaussian.Covariance(R[i])
            if robust_k is not None:
                noise = gtsam.noiseModel.Robust.Create(
                    gtsam.noiseModel.mEstimator.Huber.Create(robust_k), noise
                )
            g.add(gtsam.PriorFactorPoint3(P(i), z[i], noise))
        if i:
            g.add(factors.make_motion_factor(P(i - 1), V(i - 1), P(i), V(i), t[i - 1], t[i], q))
    est = gtsam.LevenbergMarquardtOptimizer(g, vals).optimize()
    marg = gtsam.Marginals(g, est)
    cost_at = np.nan
    if at is not None:
        mine = gtsam.Values()
        for i in range(len(t)):
            mine.insert(P(i), at[i, :3])
            mine.insert(V(i), at[i, 3:])
        cost_at = g.error(mine)
    return (
        np.array([est.atPoint3(P(i)) for i in range(len(t))]),
        np.array([marg.marginalCovariance(P(i)) for i in range(len(t))]),
        g.error(est),
        cost_at,
    )


def test_the_smoother_is_the_factor_graphs_posterior(rng):
    """The banded solve over stacked chains (ragged lengths, a step without a footpoint)
    gives the factor graph's MAP estimate and first marginal; with the Huber kernel too."""
    chains = [_chain(rng, n) for n in (12, 7, 9)]
    N = 12
    B = len(chains)
    dt, z, R = np.ones((B, N)), np.zeros((B, N, 3)), np.tile(np.eye(3), (B, N, 1, 1))
    dt[:, 0] = 0.0  # each chain starts at its first step (its prior is the birth's)
    seen = np.zeros((B, N), bool)
    sigma_v = 3.0
    x0 = np.zeros((B, 6))
    P0 = np.tile(np.diag([1e6, 1e6, 1e6, sigma_v**2, sigma_v**2, sigma_v**2]), (B, 1, 1))
    for b, (t, zb, Rb, _) in enumerate(chains):
        n = len(t)
        dt[b, 1:n] = np.diff(t)
        z[b, :n], R[b, :n], seen[b, :n] = zb, Rb, True
        seen[b, 1] = False  # a step with no footpoint (the ray missed the ground)
        x0[b, :3] = zb[0]
    q = np.array([c[3] for c in chains])
    length = np.array([len(c[0]) for c in chains])
    for robust_k in (None, 2.0):
        xs, P_first, w = smooth(x0, P0, dt, z, R, seen, q, length, robust_k, passes=60)
        assert np.all(np.isnan(xs[1, 7:])) and np.all(np.isfinite(xs[1, :7]))
        for b, (t, zb, Rb, qb) in enumerate(chains):
            n = len(t)
            p_ref, cov_ref, cost, cost_mine = _gtsam_chain(
                t, zb, Rb, seen[b, :n], qb, sigma_v, robust_k, xs[b, :n]
            )
            if robust_k is None:
                np.testing.assert_allclose(xs[b, :n, :3], p_ref, atol=1e-5)
                np.testing.assert_allclose(P_first[b, :3, :3], cov_ref[0], rtol=1e-4, atol=1e-8)
            else:
                # Huber's cost is flat along some directions of a chain this short (one
                # measurement missing, one gross outlier): the reweighted solve must reach
                # the minimum's cost, not LM's point.
                assert cost_mine <= cost * (1.0 + 1e-6)
                assert np.argmin(w[b, :n]) == n // 2 and w[b, n // 2] < 0.1  # the outlier
        if robust_k is not None:  # the outlier pulled far less than without the kernel
            plain, _, _ = smooth(x0, P0, dt, z, R, seen, q, length)
            i = len(chains[0][0]) // 2
            truthish = 0.5 * (chains[0][1][i - 1] + chains[0][1][i + 1])
            assert np.linalg.norm(xs[0, i, :3] - truthish) < np.linalg.norm(
                plain[0, i, :3] - truthish
            )


def test_online_smoother_matches_the_objects_in_the_window(rng):
    """The estimator with tracks smoothed outside the window gives the objects the in-window
    states gave (one-way both: the camera and the ground are the same), to millimetres,
    with covariances that agree."""
    meas, truth = world(rng, frames=90, objects=6, px_noise=1.0, accel_psd=0.3, gps_noise=0.5)
    outs = {}
    for on in (True, False):
        cfg = dataclasses.replace(EstimatorConfig(), object_smoother=on)
        est = Estimator(CAMERA, cfg)
        out = []
        for m in meas:
            out += est.add_frame(m)
        outs[on] = out + est.finish()
        assert est.stats.recoveries == 0
    a, b = outs[True], outs[False]
    assert [f.frame for f in a] == [f.frame for f in b]
    dp, ratio = [], []
    for fa, fb in zip(a, b, strict=True):
        # The same camera, up to iSAM2 relinearising a different set of variables.
        np.testing.assert_allclose(fa.world_T_cam, fb.world_T_cam, atol=2e-3)
        for oa, ob in zip(fa.objects, fb.objects, strict=True):
            assert oa.id == ob.id
            assert np.isfinite(oa.world_p).all() == np.isfinite(ob.world_p).all()
            if np.isfinite(oa.world_p).all():
                dp.append(np.linalg.norm(oa.world_p - ob.world_p))
                if oa.covariance is not None and ob.covariance is not None:
                    ratio.append(np.trace(oa.covariance) / np.trace(ob.covariance))
    assert len(dp) > 300
    assert np.median(dp) < 0.005 and np.max(dp) < 0.05
    assert len(ratio) > 100 and 0.8 < np.median(ratio) < 1.25
    err = [np.linalg.norm(o.world_p - truth[f.frame][1][o.id]) for f in a for o in f.objects]
    assert np.mean(err) < 1.0


def test_a_filter_step_is_the_one_step_posterior(rng):
    """``filter_step`` (what gates the next box, and folds a leaving keyframe into the prior)
    against the one-step smoother."""
    B = 4
    x0 = rng.normal(0.0, 1.0, (B, 6))
    A = rng.normal(0.0, 0.5, (B, 6, 6))
    P0 = A @ np.transpose(A, (0, 2, 1)) + 0.1 * np.eye(6)
    dt = rng.uniform(0.05, 0.5, B)
    z = rng.normal(0.0, 1.0, (B, 3))
    C = rng.normal(0.0, 0.3, (B, 3, 3))
    R = C @ np.transpose(C, (0, 2, 1)) + 0.01 * np.eye(3)
    seen = np.array([True, True, False, True])
    q = rng.uniform(0.1, 2.0, (B, 3))
    x, P = filter_step(x0, P0, dt, z, R, seen, q)
    xs, P_first, _ = smooth(x0, P0, dt[:, None], z[:, None], R[:, None], seen[:, None], q)
    np.testing.assert_allclose(x, xs[:, 0], atol=1e-9)
    np.testing.assert_allclose(P, P_first, rtol=1e-7, atol=1e-10)


def test_batch_smoother_matches_the_objects_in_the_graph(rng):
    """Offline, the tracks smoothed given the batch camera and ground agree with the objects
    solved as graph states given them (the two-stage solve), to centimetres."""
    meas, truth = world(rng, frames=60, objects=5, px_noise=1.0, accel_psd=0.3, gps_noise=0.5)
    outs = {}
    for on in (True, False):
        cfg = dataclasses.replace(EstimatorConfig(), object_smoother=on)
        outs[on] = batch_estimate(CAMERA, meas, cfg)
    dp = [
        np.linalg.norm(oa.world_p - ob.world_p)
        for fa, fb in zip(outs[True], outs[False], strict=True)
        for oa, ob in zip(fa.objects, fb.objects, strict=True)
        if np.isfinite(oa.world_p).all() and np.isfinite(ob.world_p).all()
    ]
    assert len(dp) > 200 and np.median(dp) < 0.02


def test_a_chain_that_is_not_positive_definite_spoils_no_other(rng):
    """The chains are solved as one banded system; one that cannot be (a prior that is not
    positive definite) gets no estimate, and the others the same as alone."""
    t, z, R, q = _chain(rng, 6)
    B, N = 3, 6
    dt = np.tile(np.r_[0.0, np.diff(t)], (B, 1))
    zs, Rs, seen = np.tile(z, (B, 1, 1)), np.tile(R, (B, 1, 1, 1)), np.ones((B, N), bool)
    x0 = np.tile(np.r_[z[0], np.zeros(3)], (B, 1))
    P0 = np.tile(np.diag([1e6] * 3 + [9.0] * 3), (B, 1, 1))
    P0[1] = -1e-4 * np.eye(6)  # not a covariance (its information outweighs the data)
    xs, P_first, _ = smooth(x0, P0, dt, zs, Rs, seen, np.tile(q, (B, 1)))
    alone, P_alone, _ = smooth(x0[:1], P0[:1], dt[:1], zs[:1], Rs[:1], seen[:1], q[None])
    assert np.all(np.isnan(xs[1]))
    for b in (0, 2):
        np.testing.assert_allclose(xs[b], alone[0], atol=1e-9)
        np.testing.assert_allclose(P_first[b], P_alone[0], atol=1e-12)


def test_interpolated_boxes_are_motion_steps_not_footpoints(rng):
    """Boxes the tracker filled into a gap carry no measurement: with ``interpolated_boxes:
    predict`` (the default) the smoother steps the motion model through them.  A gap's boxes
    40 px off (an interpolation across a turn) then leave the estimates there where the
    detections on either side put them; taken as footpoints (``measure``) they drag the
    estimates metres off."""
    meas, truth = world(rng, frames=90, objects=6, px_noise=1.0, accel_psd=0.3, gps_noise=0.5)
    gap = range(35, 60)
    shifted = []
    for m in meas:
        tracks = list(m.tracks)
        if m.frame in gap:
            for j, o in enumerate(tracks):
                if o.id % 2 == 0:
                    uv = o.uv + np.array([0.0, 40.0])
                    tracks[j] = dataclasses.replace(o, uv=uv, interpolated=True)
        shifted.append(dataclasses.replace(m, tracks=tuple(tracks)))
    err: dict[str, dict[bool, list[float]]] = {}
    for mode in ("predict", "measure"):
        est = Estimator(CAMERA, dataclasses.replace(EstimatorConfig(), interpolated_boxes=mode))
        out = []
        for m in shifted:
            out += est.add_frame(m)
        out += est.finish()
        assert est.stats.recoveries == 0
        err[mode] = {True: [], False: []}
        for f in out:
            for o in f.objects:
                if o.id % 2 or not np.isfinite(o.world_p).all():
                    continue
                in_gap = f.frame in range(40, 55)  # (the gap's middle)
                err[mode][in_gap].append(np.linalg.norm(o.world_p - truth[f.frame][1][o.id]))
    assert len(err["predict"][True]) > 20
    assert np.mean(err["predict"][True]) < 1.5 * np.mean(err["predict"][False]) + 0.1
    assert np.mean(err["measure"][True]) > 4.0 * np.mean(err["predict"][True])
