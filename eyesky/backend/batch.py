"""The joint estimator offline: every keyframe's factors in one graph, Levenberg–Marquardt
(``eyesky run --offline``, ``eyesky reoptimize``); one-way objects are then smoothed given
that camera and ground, as online."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass

import gtsam
import numpy as np

from eyesky import factors
from eyesky.backend.config import EstimatorConfig
from eyesky.backend.estimates import Emitter, object_states, smoothed_states, with_given_covariance
from eyesky.backend.graph import GraphBuilder, brief, ground_plane_of, pose_matrix
from eyesky.backend.keyframes import Keyframer
from eyesky.backend.keys import C, G, X
from eyesky.errors import EyeskyError
from eyesky.records import (
    Array,
    Camera,
    FrameEstimate,
    FrameMeasurements,
)

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchGraph:
    """The whole flight's factor graph with its initial values, and where each object state is.

    ``state_of``: (frame, track id) -> object state index n (keys ``P(n)``, ``Q(n)``, ``V(n)``).
    """

    graph: gtsam.NonlinearFactorGraph
    initial: gtsam.Values
    state_of: dict[tuple[int, int], int]
    regions: frozenset[int]


def keyframes_of(
    frames: Iterable[FrameMeasurements], config: EstimatorConfig
) -> list[FrameMeasurements]:
    """The keyframes of a flight, their VO composed between them (as the online estimator)."""
    kf = Keyframer(config.keyframe_interval_s)
    out = [km for km in map(kf.push, frames) if km is not None]
    last = kf.close()
    return out if last is None else [*out, last]


def build_batch_graph(
    camera: Camera,
    frames: list[FrameMeasurements],
    config: EstimatorConfig,
    smooth_objects: bool = False,
) -> tuple[GraphBuilder, gtsam.NonlinearFactorGraph, gtsam.Values]:
    """Every keyframe's factors in one graph (what :func:`batch_estimate` optimises); with
    ``smooth_objects``, one-way objects go to the builder's smoother instead of the graph."""
    builder = GraphBuilder(camera, config, smooth_objects)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for m in keyframes_of(frames, config):
        g, new, _ = builder.build(m, values, values.exists)
        graph.push_back(g)
        values.insert(new)
    return builder, graph, values


def batch_graph(
    camera: Camera, frames: Iterable[FrameMeasurements], config: EstimatorConfig | None = None
) -> BatchGraph:
    """The batch problem as a value, e.g. to linearise it at the truth (the Cramér–Rao bound)."""
    builder, graph, values = build_batch_graph(camera, list(frames), config or EstimatorConfig())
    return BatchGraph(graph, values, dict(builder.state_of), frozenset(builder.regions))


def batch_estimate(
    camera: Camera,
    frames: Iterable[FrameMeasurements],
    config: EstimatorConfig | None = None,
    max_iterations: int = 100,
) -> list[FrameEstimate]:
    """Offline: the same factors over the whole flight at once, Levenberg–Marquardt."""
    cfg = config or EstimatorConfig()
    frames = list(frames)
    if cfg.object_coupling == "one-way" and cfg.object_smoother:
        return _batch_smoothed(camera, frames, cfg, max_iterations)
    builder, graph, values = build_batch_graph(camera, frames, cfg)
    one_way = cfg.object_coupling == "one-way"
    if one_way:
        est, given_graph, object_graph = _solve_one_way(graph, values, max_iterations)
    else:
        est = _solve_batch(graph, values, max_iterations)
        given_graph = object_graph = graph
    missing = 0

    def marginals_of(g: gtsam.NonlinearFactorGraph) -> gtsam.Marginals | None:
        if not cfg.covariances:
            return None
        try:
            return gtsam.Marginals(g, _subset(est, g.keyVector()))
        except RuntimeError as e:
            logger.warning("batch: no covariances (%s)", brief(e))
            return None

    objects = marginals_of(object_graph)
    given = marginals_of(given_graph) if one_way else None

    def marginal(marginals: gtsam.Marginals | None, key: int) -> Array | None:
        """The marginal of ``key``, or None (counted) where it cannot be computed: a user
        gets every estimate, and a covariance only where the system gives one."""
        nonlocal missing
        if marginals is None:
            return None
        try:
            return np.asarray(marginals.marginalCovariance(key), float)
        except (RuntimeError, IndexError):
            missing += 1
            return None

    def cov(key: int) -> Array | None:
        return marginal(objects, key)

    key_frames = {m.frame for m in keyframes_of(frames, cfg)}
    emitter = Emitter()
    out = []
    for m in frames:
        if m.frame not in key_frames:
            emitter.between.append(m)
            continue
        pose = est.atPose3(X(m.frame)) if est.exists(X(m.frame)) else None
        ground = tuple(
            ground_plane_of(r, est.atPose3(G(r)), None)
            for r in sorted(builder.regions)
            if est.exists(G(r))
        )
        fe = FrameEstimate(
            m.frame,
            m.time,
            None if pose is None else pose_matrix(pose),
            object_states(
                m,
                builder,
                est,
                pose,
                cov
                if given is None or pose is None
                else with_given_covariance(
                    m,
                    builder,
                    cov,
                    pose,
                    marginal(given, X(m.frame)),
                    lambda k: marginal(given, k),
                    est,
                ),
            ),
            ground,
            factors.yaw_bias_of(est.atPose3(C())) if est.exists(C()) else None,
        )
        out.extend(emitter.key(fe))
    if missing:
        logger.warning("batch: %d object marginals could not be computed (no sigma there)", missing)
    return out + emitter.flush()


def _batch_smoothed(
    camera: Camera, frames: list[FrameMeasurements], cfg: EstimatorConfig, max_iterations: int
) -> list[FrameEstimate]:
    """:func:`batch_estimate` with one-way objects smoothed outside the graph: the camera and
    the ground over the whole flight (Levenberg–Marquardt), then every track given them
    (:class:`~eyesky.backend.objects.ObjectSmoother`, each state over ``lag_s`` of its
    future, as online: what changes offline is the camera and the ground under it)."""
    builder, graph, values = build_batch_graph(camera, frames, cfg, smooth_objects=True)
    objects = builder.objects
    assert objects is not None
    est = _solve_batch(graph, values, max_iterations)
    marginals = None
    if cfg.covariances:
        try:
            marginals = gtsam.Marginals(graph, est)
        except RuntimeError as e:
            logger.warning("batch: no covariances (%s)", brief(e))
    missing = 0

    def marginal(key: int) -> Array | None:
        nonlocal missing
        if marginals is None or not est.exists(key):
            return None
        try:
            return np.asarray(marginals.marginalCovariance(key), float)
        except (RuntimeError, IndexError):
            missing += 1
            return None

    def pose_of(k: int) -> gtsam.Pose3 | None:
        return est.atPose3(X(k)) if est.exists(X(k)) else None

    def plane_of(r: int) -> gtsam.Pose3 | None:
        return est.atPose3(G(r)) if est.exists(G(r)) else None

    ground_covs: dict[int, Array | None] = {}

    def ground_cov_of(key: int) -> Array | None:
        if key not in ground_covs:
            ground_covs[key] = marginal(key)
        return ground_covs[key]

    ground = tuple(
        ground_plane_of(r, est.atPose3(G(r)), None)
        for r in sorted(builder.regions)
        if est.exists(G(r))
    )
    yaw_bias = factors.yaw_bias_of(est.atPose3(C())) if est.exists(C()) else None
    key_frames = {m.frame for m in keyframes_of(frames, cfg)}
    emitter = Emitter()
    out = []
    for m in frames:
        if m.frame not in key_frames:
            emitter.between.append(m)
            continue
        pose = pose_of(m.frame)
        smoothed = objects.finalise(m.frame, pose_of, plane_of, horizon_s=cfg.lag_s)
        states = smoothed_states(
            m,
            smoothed,
            pose,
            camera,
            plane_of,
            marginal(X(m.frame)) if m.tracks else None,
            ground_cov_of if cfg.covariances else None,
        )
        fe = FrameEstimate(
            m.frame,
            m.time,
            None if pose is None else pose_matrix(pose),
            states,
            ground,
            yaw_bias,
        )
        out.extend(emitter.key(fe))
    if missing:
        logger.warning("batch: %d marginals could not be computed (no sigma there)", missing)
    return out + emitter.flush()


def _is_object_key(key: int) -> bool:
    return gtsam.Symbol(key).chr() in (ord("p"), ord("q"), ord("v"))


def _subset(values: gtsam.Values, keys: Iterable[int]) -> gtsam.Values:
    """A copy of ``values`` holding only ``keys`` (whatever their types)."""
    keep = set(keys)
    out = gtsam.Values(values)
    for k in out.keys():
        if k not in keep:
            out.erase(k)
    return out


def _solve_one_way(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int
) -> tuple[gtsam.Values, gtsam.NonlinearFactorGraph, gtsam.NonlinearFactorGraph]:
    """The batch solve with one-way objects as graph states (``object_smoother: false``): the
    camera and the ground from their own factors, then the objects given them (held by tight
    priors; the objects' factors have no Jacobian in them, which Levenberg–Marquardt's cost
    check would otherwise fight).  Returns the estimate, the camera-and-ground graph and the
    objects' graph (for their marginals)."""
    given = gtsam.NonlinearFactorGraph()
    objects = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None:
            continue
        (objects if any(_is_object_key(k) for k in f.keys()) else given).push_back(f)
    est = _solve_batch(given, _subset(values, given.keyVector()), max_iterations)
    object_keys = [k for k in objects.keyVector() if _is_object_key(k)]
    held_keys = {k for k in objects.keyVector() if not _is_object_key(k)}
    held = _subset(values, object_keys)
    held.insert(_subset(est, held_keys))
    held.insert(_subset(values, held_keys - set(est.keys())))
    dims = held.dims()
    for k in held_keys:  # the camera and the ground held where they were solved
        prior = gtsam.noiseModel.Isotropic.Sigma(dims[k], 1e-6)
        if dims[k] == 6:
            objects.push_back(gtsam.PriorFactorPose3(k, held.atPose3(k), prior))
        else:
            objects.push_back(gtsam.PriorFactorDouble(k, held.atDouble(k), prior))
    if objects.size():
        solved = _solve_batch(objects, held, max_iterations)
        est.insert(_subset(solved, object_keys))
    return est, given, objects


def _solve_batch(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int
) -> gtsam.Values:
    """Levenberg–Marquardt; an indeterminate system is retried once with QR and diagonal
    damping (a variable the data barely constrains is then held near its initial guess)
    before it is one clear error."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    try:
        return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    except RuntimeError as e:
        logger.warning("batch: %s; solving again with QR and diagonal damping", brief(e))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setLinearSolverType("MULTIFRONTAL_QR")
    params.setDiagonalDamping(True)
    params.setlambdaInitial(1e-3)
    try:
        return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    except RuntimeError as e:
        raise EyeskyError(None, f"the batch solve failed: {brief(e)}") from None
