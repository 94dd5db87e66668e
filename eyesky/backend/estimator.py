"""The joint estimator online: camera poses, ground planes and object tracks in one GTSAM
graph (:mod:`eyesky.backend.graph` builds it), over a sliding window.

gtsam's ``IncrementalFixedLagSmoother`` (iSAM2) over ``lag_s`` seconds; a frame is final when
it is about to leave the window and is returned then, with the marginal covariance of each
object position.  If the solver throws, the window is re-initialised from the last good
estimate and the run goes on (logged, counted in ``recoveries``).  One-way objects (the
default) are not variables of the window: they inform neither the camera nor the ground, so
each track is smoothed given them, outside it (:mod:`eyesky.backend.objects`: the same
posterior at a fraction of the cost; ``object_smoother: false`` keeps them in the window).
Offline (:func:`batch_estimate`, :mod:`eyesky.backend.batch`): the same factors over the whole
flight, Levenberg–Marquardt.
"""

from __future__ import annotations

import logging
import math
import time
from array import array
from dataclasses import dataclass, field

import gtsam
import numpy as np

from eyesky import factors
from eyesky.backend.batch import BatchGraph, batch_estimate, batch_graph, keyframes_of
from eyesky.backend.config import EstimatorConfig
from eyesky.backend.estimates import Emitter, object_states, smoothed_states, with_given_covariance
from eyesky.backend.graph import GraphBuilder, brief, ground_plane_of, pose_matrix
from eyesky.backend.keyframes import Keyframer
from eyesky.backend.keys import C, E, G, P, X
from eyesky.backend.objects import ObjectSmoother
from eyesky.records import (
    Array,
    Camera,
    FrameEstimate,
    FrameMeasurements,
    GroundPlane,
    ObjectState,
)

__all__ = [
    "BatchGraph",
    "Estimator",
    "batch_estimate",
    "batch_graph",
    "ground_plane_of",
    "keyframes_of",
]

logger = logging.getLogger(__name__)


@dataclass
class _Stats:
    # Doubles, not a list of Python floats: over a 30-minute flight the list was ~3.5 MB.
    update_s: array = field(default_factory=lambda: array("d"))  # per keyframe update [s]
    frame_s: array = field(default_factory=lambda: array("d"))  # per frame added [s]
    recoveries: int = 0
    missing_covariances: int = 0
    skipped_observations: int = 0
    # The yaw bias [rad] after each keyframe update, and the keyframe's video time [s].
    yaw_bias_t: array = field(default_factory=lambda: array("d"))
    yaw_bias: array = field(default_factory=lambda: array("d"))


class _LiveEstimate:
    """The smoother's current estimate, read one variable at a time.

    ``calculateEstimate()`` retracts every variable of the window (~13 ms with 30 objects in
    view, more than the rest of an update but the solve); an update only reads the few it
    links to and the frame it finalises.  Valid until the next update.
    """

    def __init__(self, smoother: gtsam.IncrementalFixedLagSmoother) -> None:
        self._smoother = smoother
        self._isam = smoother.getISAM2()
        self._cache: dict[int, object] = {}

    def exists(self, key: int) -> bool:
        return bool(self._isam.valueExists(key))

    def _get(self, key: int, read):
        v = self._cache.get(key)
        if v is None:
            v = self._cache[key] = read(key)
        return v

    def atPose3(self, key: int) -> gtsam.Pose3:  # noqa: N802 - gtsam.Values' names
        return self._get(key, self._smoother.calculateEstimatePose3)

    def atPoint3(self, key: int) -> Array:  # noqa: N802
        return self._get(key, self._smoother.calculateEstimatePoint3)

    def atDouble(self, key: int) -> float:  # noqa: N802
        return self._get(key, self._smoother.calculateEstimateDouble)


class Estimator:
    """Online joint estimation over a sliding window (iSAM2 fixed-lag smoother).

    ``est.add_frame(measurements) -> [FrameEstimate ...]`` returns the frames that became final
    (left the window); :meth:`finish` returns the rest.  ``keep_history=False`` keeps memory
    constant for long flights (results are only returned, not kept).
    """

    def __init__(
        self, camera: Camera, config: EstimatorConfig | None = None, keep_history: bool = True
    ) -> None:
        self.cfg = config or EstimatorConfig()
        self.camera = camera
        self.keep_history = keep_history
        self._builder = GraphBuilder(camera, self.cfg, smooth_objects=True)
        self._smoother = self._new_smoother()
        self._est = gtsam.Values()
        self._pending: list[tuple[FrameMeasurements, bool]] = []  # (frame, is a keyframe)
        self._keyframer = Keyframer(self.cfg.keyframe_interval_s)
        self._vo_rejected_before = 0  # by builders before a restart
        self._cov_time = -math.inf  # when the marginals were last computed (video time)
        self._cov_cache: dict[int, Array] = {}  # track id -> its latest marginal covariance
        self._ground_cov: Array | None = None
        # One-way objects: the latest marginals of the camera and of each ground frame, whose
        # uncertainty is carried into each object's covariance (the factor does not).
        self._given_cov: dict[int, Array] = {}
        self._cam_cov: Array | None = None
        self._emitter = Emitter()
        self._history: list[FrameEstimate] = []
        self.stats = _Stats()

    def _new_smoother(self) -> gtsam.IncrementalFixedLagSmoother:
        params = gtsam.ISAM2Params()
        # One threshold for every variable: gtsam 4.3's per-kind ISAM2ThresholdMap, set from
        # Python, relinearised every variable at every update (measured: 2897 of 2897, even
        # with thresholds of 10), which re-eliminated the whole window each time.
        params.setRelinearizeThreshold(self.cfg.relinearize_threshold)
        params.relinearizeSkip = self.cfg.relinearize_skip
        # Check only the variables the update touched (the rest keep their linearisation):
        # relinearising the whole window every frame was ~90 % of the update time.
        params.enablePartialRelinearizationCheck = self.cfg.partial_relinearization
        # QR: VO (sub-mm) next to weak gauge priors (metres) is beyond Cholesky's precision.
        params.setFactorization(self.cfg.factorization)
        # Reuse the slots of marginalised factors: otherwise the factor list grows by every
        # factor ever added (~1 MB a minute with 30 objects in view), though they are gone.
        params.findUnusedFactorSlots = self.cfg.reuse_factor_slots

        self._last_marginalized = -math.inf
        return gtsam.IncrementalFixedLagSmoother(
            self.cfg.lag_s + self.cfg.marginalize_every_s, params
        )

    def _set_lag(self, t: float) -> None:
        """Marginalise in batches: an update that marginalises re-eliminates the tree between
        the old variables and the root (most of the window), so the smoother's lag is held
        ``marginalize_every_s`` longer and dropped to ``lag_s`` once that often."""
        every = self.cfg.marginalize_every_s
        if every <= 0.0 or t - self._last_marginalized >= every:
            self._smoother.setSmootherLag(self.cfg.lag_s)
            self._last_marginalized = t
        else:
            self._smoother.setSmootherLag(self.cfg.lag_s + every)

    @property
    def vo_rejected(self) -> int:
        """VO relative poses dropped because the telemetry contradicted them."""
        return self._vo_rejected_before + self._builder.stats_vo_rejected

    def _alive(self, key: int) -> bool:
        return self._est.exists(key)

    def add_frame(self, m: FrameMeasurements) -> list[FrameEstimate]:
        """Add one frame's measurements; returns the frames finalised by this update (in frame
        order).  Only keyframes update the graph (:mod:`eyesky.backend.keyframes`)."""
        tic = time.perf_counter()
        km = self._keyframer.push(m)
        if km is None:
            self._pending.append((m, False))
            self.stats.frame_s.append(time.perf_counter() - tic)
            return []
        graph, new, stamps = self._builder.build(km, self._est, self._alive)
        try:
            self._set_lag(km.time)
            self._smoother.update(graph, new, stamps)
            self._est = _LiveEstimate(self._smoother)
            self._record_yaw_bias(km.time)
        except RuntimeError as e:
            logger.warning(
                "frame %d: the solver failed (%s); re-initialising the window",
                m.frame,
                brief(e),
            )
            out = self._emit(lambda f: True)  # the last good estimate of the window is kept
            self._restart(km)
            self._record(tic)
            return out
        self._pending.append((m, True))
        keys = [f for f, is_key in self._pending if is_key]
        dt = 1.0 / 30.0 if len(keys) < 2 else max(keys[-1].time - keys[-2].time, 1e-3)
        horizon = m.time - (self.cfg.lag_s - 1.5 * dt)
        out = self._emit(lambda f: f.time <= horizon)
        self._record(tic)
        return out

    @property
    def yaw_bias(self) -> float | None:
        """The compass's yaw bias [rad] as estimated now (logged yaw − true yaw), or None."""
        if not self.cfg.yaw_bias or not self._est.exists(C()):
            return None
        return factors.yaw_bias_of(self._est.atPose3(C()))

    def _record_yaw_bias(self, t: float) -> None:
        b = self.yaw_bias
        if b is not None:
            self.stats.yaw_bias_t.append(t)
            self.stats.yaw_bias.append(b)

    def _record(self, tic: float) -> None:
        dt = time.perf_counter() - tic
        self.stats.update_s.append(dt)
        self.stats.frame_s.append(dt)

    def _restart(self, m: FrameMeasurements) -> None:
        self.stats.recoveries += 1
        carry: dict[int, object] = {}
        for r in self._builder.regions:
            if self._est.exists(G(r)):
                carry[G(r)] = self._est.atPose3(G(r))
        if self._est.exists(C()):  # the yaw bias is kept, with what is known of it
            try:
                sigma = math.sqrt(float(self._smoother.marginalCovariance(C())[2, 2]))
            except (RuntimeError, IndexError, ValueError):
                sigma = math.radians(self.cfg.sigma_yaw_white_deg)
            carry[C()] = (self._est.atPose3(C()), max(sigma, math.radians(0.1)))
        self._vo_rejected_before += self._builder.stats_vo_rejected
        builder = GraphBuilder(self.camera, self.cfg, smooth_objects=True)
        builder.next_state = self._builder.next_state
        builder.carry = carry
        last = self._builder.last_gps
        if last is not None and self._est.exists(E(last[0])):  # the GPS bias goes on too
            builder.gps_bias_carry = np.asarray(self._est.atPoint3(E(last[0])), float)
        self._builder = builder
        self._smoother = self._new_smoother()
        self._est = gtsam.Values()
        self._pending = []
        graph, new, stamps = self._builder.build(m, self._est, self._alive)
        try:
            self._smoother.update(graph, new, stamps)
            self._est = _LiveEstimate(self._smoother)
            self._pending.append((m, True))
        except RuntimeError as e:  # the frame itself is unusable: drop it, start clean next time
            logger.warning(
                "frame %d: dropped after a second solver failure (%s)",
                m.frame,
                brief(e),
            )
            self._builder = GraphBuilder(self.camera, self.cfg, smooth_objects=True)
            self._builder.next_state = builder.next_state
            self._smoother = self._new_smoother()
            self._est = gtsam.Values()

    def _covariances(self, keys: list[int]) -> dict[int, Array]:
        """Marginal covariances of ``keys``, in one joint marginal (one pass over the Bayes tree:
        per key, each call walks from its clique to the root again)."""
        if not self.cfg.covariances or not keys:
            return {}
        try:
            jm = self._smoother.getISAM2().jointMarginalCovariance(gtsam.KeyVector(keys))
            return {k: np.asarray(jm.at(k, k), float) for k in keys}
        except (RuntimeError, IndexError):
            out = {}
            for k in keys:
                try:
                    out[k] = np.asarray(self._smoother.marginalCovariance(k), float)
                except (RuntimeError, IndexError):
                    self.stats.missing_covariances += 1
            return out

    def _key_estimate(self, m: FrameMeasurements) -> FrameEstimate:
        pose = self._est.atPose3(X(m.frame)) if self._est.exists(X(m.frame)) else None
        objects = self._builder.objects
        if objects is not None:
            return self._one_way_estimate(m, pose, objects)
        key_of = {
            o.id: P(self._builder.state_of[(m.frame, o.id)])
            for o in m.tracks
            if (m.frame, o.id) in self._builder.state_of
        }
        key_of = {i: k for i, k in key_of.items() if self._est.exists(k)}
        # Marginals every ``covariance_every_s`` (one joint marginal of the frame's objects and
        # the take-off ground: a marginal costs about as much for one key as for thirty);
        # keyframes between reuse each object's latest one; objects with none yet wait for
        # the next, unless they are a quarter of the frame (then it is computed now).
        missing = sum(i not in self._cov_cache for i in key_of)
        due = m.time - self._cov_time >= self.cfg.covariance_every_s - 1e-6 or (
            missing > 0 and missing >= 0.25 * len(key_of)
        )
        wanted = list(key_of.values()) if due else []
        if due and self._est.exists(G(0)):
            wanted.append(G(0))
        one_way = self.cfg.object_coupling == "one-way"
        if due and one_way and key_of:
            wanted.append(X(m.frame))
            wanted += sorted({G(o.region) for o in m.tracks if self._est.exists(G(o.region))})
        cov = self._covariances(wanted)
        if due:
            self._cov_time = m.time
            if G(0) in cov:
                self._ground_cov = cov[G(0)]
            if X(m.frame) in cov:
                self._cam_cov = cov[X(m.frame)]
            self._given_cov.update(
                {k: c for k, c in cov.items() if gtsam.Symbol(k).chr() == ord("g")}
            )
        for i, k in key_of.items():
            if k in cov:
                self._cov_cache[i] = cov[k]
            elif i in self._cov_cache:
                cov[k] = self._cov_cache[i]
        if due:  # forget the objects that have left
            self._cov_cache = {i: self._cov_cache[i] for i in key_of if i in self._cov_cache}
            live = {G(o.region) for o in m.tracks}
            self._given_cov = {k: c for k, c in self._given_cov.items() if k in live}
        cov_of = cov.get
        if one_way and pose is not None:
            cov_of = with_given_covariance(
                m, self._builder, cov.get, pose, self._cam_cov, self._given_cov.get, self._est
            )
        fe = FrameEstimate(
            m.frame,
            m.time,
            None if pose is None else pose_matrix(pose),
            object_states(m, self._builder, self._est, pose, cov_of),
            self._ground(),
            self.yaw_bias,
        )
        for o in m.tracks:
            self._builder.state_of.pop((m.frame, o.id), None)
        return fe

    def _ground(self) -> tuple[GroundPlane, ...]:
        return tuple(
            ground_plane_of(r, self._est.atPose3(G(r)), self._ground_cov if r == 0 else None)
            for r in sorted(self._builder.regions)
            if self._est.exists(G(r))
        )

    def _one_way_estimate(
        self, m: FrameMeasurements, pose: gtsam.Pose3 | None, objects: ObjectSmoother
    ) -> FrameEstimate:
        """A keyframe leaving the window, its objects smoothed given the camera and the ground
        (:mod:`eyesky.backend.objects`); each object's covariance adds the camera's and its
        ground frame's marginals through the ray–plane Jacobians (:func:`with_given_covariance`)."""
        est = self._est

        def pose_of(k: int) -> gtsam.Pose3 | None:
            return est.atPose3(X(k)) if est.exists(X(k)) else None

        def plane_of(r: int) -> gtsam.Pose3 | None:
            return est.atPose3(G(r)) if est.exists(G(r)) else None

        smoothed = objects.finalise(m.frame, pose_of, plane_of)
        # The camera's and the ground's marginals every ``covariance_every_s`` (one joint
        # marginal, cheap without the objects); keyframes between reuse the latest.
        regions = {G(o.region) for o in m.tracks if est.exists(G(o.region))}
        due = m.time - self._cov_time >= self.cfg.covariance_every_s - 1e-6 or bool(
            regions - set(self._given_cov)  # a region new since: its objects need its marginal
        )
        if due and self.cfg.covariances:
            wanted = [G(r) for r in sorted({o.region for o in m.tracks} | {0}) if est.exists(G(r))]
            if pose is not None:
                wanted.append(X(m.frame))
            cov = self._covariances(wanted)
            self._cov_time = m.time
            self._ground_cov = cov.get(G(0), self._ground_cov)
            self._cam_cov = cov.get(X(m.frame), self._cam_cov)
            live = {G(o.region) for o in m.tracks}
            self._given_cov = {k: c for k, c in self._given_cov.items() if k in live}
            self._given_cov.update({k: c for k, c in cov.items() if k != X(m.frame)})
        fe = FrameEstimate(
            m.frame,
            m.time,
            None if pose is None else pose_matrix(pose),
            smoothed_states(
                m,
                smoothed,
                pose,
                self.camera,
                plane_of,
                self._cam_cov,
                self._given_cov.get if self.cfg.covariances else None,
            ),
            self._ground(),
            self.yaw_bias,
        )
        return fe

    def _emit(self, due) -> list[FrameEstimate]:
        """Finalise the due keyframes, each after the frames between it and the one before."""
        out: list[FrameEstimate] = []
        keep: list[tuple[FrameMeasurements, bool]] = []
        for m, is_key in self._pending:
            if keep or not due(m):
                keep.append((m, is_key))
            elif is_key:
                out.extend(self._emitter.key(self._key_estimate(m)))
            else:
                self._emitter.between.append(m)
        self._pending = keep
        if self.keep_history:
            self._history.extend(out)
        return out

    def finish(self) -> list[FrameEstimate]:
        """Finalise every frame still in the window (the last one made a keyframe first)."""
        km = self._keyframer.close()
        if km is not None and self._pending and self._pending[-1][0].frame == km.frame:
            graph, new, stamps = self._builder.build(km, self._est, self._alive)
            try:
                self._smoother.update(graph, new, stamps)
                self._est = _LiveEstimate(self._smoother)
                self._record_yaw_bias(km.time)
                self._pending[-1] = (self._pending[-1][0], True)
            except RuntimeError as e:  # it stays a frame between keyframes: extrapolated
                logger.warning("frame %d: the solver failed (%s)", km.frame, brief(e))
        out = self._emit(lambda f: True)
        tail = self._emitter.flush()
        if self.keep_history:
            self._history.extend(tail)
        return out + tail

    def camera_trajectory(self) -> list[tuple[float, Array]]:
        """(time, world_T_cam (4, 4)) of every finalised frame (``keep_history`` only)."""
        return [(f.time, f.world_T_cam) for f in self._history if f.world_T_cam is not None]

    def smoothed_tracks(self) -> dict[int, list[tuple[int, ObjectState]]]:
        """Track id -> [(frame, state)] of every finalised frame (``keep_history`` only)."""
        out: dict[int, list[tuple[int, ObjectState]]] = {}
        for f in self._history:
            for o in f.objects:
                out.setdefault(o.id, []).append((f.frame, o))
        return out
