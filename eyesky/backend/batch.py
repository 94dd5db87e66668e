"""The joint estimator offline: every keyframe's factors in one graph, Levenberg–Marquardt
(``eyesky run --offline``, ``eyesky reoptimize``); one-way objects are then smoothed given
that camera and ground, as online."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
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
    ObjectState,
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


class _Marginals:
    """Marginal covariances of a solved graph, or None (counted in ``missing``) where gtsam
    cannot give one: a user gets every estimate, and a covariance only where the system gives
    one.  ``on`` False (covariances off): None for every key."""

    def __init__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, on: bool) -> None:
        self.missing = 0
        self._values = values
        self._marginals = None
        if on:
            try:
                self._marginals = gtsam.Marginals(graph, _subset(values, graph.keyVector()))
            except RuntimeError as e:
                logger.warning("batch: no covariances (%s)", brief(e))

    def __call__(self, key: int) -> Array | None:
        if self._marginals is None or not self._values.exists(key):
            return None
        try:
            return np.asarray(self._marginals.marginalCovariance(key), float)
        except (RuntimeError, IndexError):
            self.missing += 1
            return None


def _frame_estimates(
    frames: list[FrameMeasurements],
    cfg: EstimatorConfig,
    builder: GraphBuilder,
    est: gtsam.Values,
    objects_at: Callable[[FrameMeasurements, gtsam.Pose3 | None], tuple[ObjectState, ...]],
) -> list[FrameEstimate]:
    """Every frame's estimate from the batch solution ``est``: keyframes with their objects
    (``objects_at``), the frames between interpolated."""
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
        pose = est.atPose3(X(m.frame)) if est.exists(X(m.frame)) else None
        objects = objects_at(m, pose)
        pose_m = None if pose is None else pose_matrix(pose)
        out.extend(emitter.key(FrameEstimate(m.frame, m.time, pose_m, objects, ground, yaw_bias)))
    return out + emitter.flush()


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
    objects = _Marginals(object_graph, est, cfg.covariances)
    given = _Marginals(given_graph, est, cfg.covariances) if one_way else None

    def objects_at(m: FrameMeasurements, pose: gtsam.Pose3 | None) -> tuple[ObjectState, ...]:
        cov_of: Callable[[int], Array | None] = objects
        if given is not None and pose is not None:
            cov_of = with_given_covariance(m, builder, objects, pose, given(X(m.frame)), given, est)
        return object_states(m, builder, est, pose, cov_of)

    out = _frame_estimates(frames, cfg, builder, est, objects_at)
    missing = objects.missing + (given.missing if given is not None else 0)
    if missing:
        logger.warning("batch: %d marginals could not be computed (no sigma there)", missing)
    return out


def _batch_smoothed(
    camera: Camera, frames: list[FrameMeasurements], cfg: EstimatorConfig, max_iterations: int
) -> list[FrameEstimate]:
    """:func:`batch_estimate` with one-way objects smoothed outside the graph: the camera and
    the ground over the whole flight (Levenberg–Marquardt), then every track given them
    (:class:`~eyesky.backend.objects.ObjectSmoother`, each state over ``lag_s`` of its
    future, as online: what changes offline is the camera and the ground under it)."""
    builder, graph, values = build_batch_graph(camera, frames, cfg, smooth_objects=True)
    smoother = builder.objects
    assert smoother is not None
    est = _solve_batch(graph, values, max_iterations)
    marginal = _Marginals(graph, est, cfg.covariances)
    ground_covs: dict[int, Array | None] = {}

    def ground_cov_of(key: int) -> Array | None:
        if key not in ground_covs:
            ground_covs[key] = marginal(key)
        return ground_covs[key]

    def pose_of(k: int) -> gtsam.Pose3 | None:
        return est.atPose3(X(k)) if est.exists(X(k)) else None

    def plane_of(r: int) -> gtsam.Pose3 | None:
        return est.atPose3(G(r)) if est.exists(G(r)) else None

    def objects_at(m: FrameMeasurements, pose: gtsam.Pose3 | None) -> tuple[ObjectState, ...]:
        smoothed = smoother.finalise(m.frame, pose_of, plane_of, horizon_s=cfg.lag_s)
        cam_cov = marginal(X(m.frame)) if m.tracks else None
        covs = ground_cov_of if cfg.covariances else None
        return smoothed_states(m, smoothed, pose, camera, plane_of, cam_cov, covs)

    out = _frame_estimates(frames, cfg, builder, est, objects_at)
    if marginal.missing:
        logger.warning(
            "batch: %d marginals could not be computed (no sigma there)", marginal.missing
        )
    return out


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
