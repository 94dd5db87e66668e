"""The joint estimator: camera poses, ground planes and object tracks in one GTSAM graph.

Every frame adds (see :mod:`eyesky.factors`):

- camera ``X(k)``: attitude prior (logged attitude + mount) through the compass frame ``C()``,
  one state for the flight whose yaw is the compass's bias (``yaw_bias``; else a weak yaw
  prior), barometer height with a random-walk bias ``B(k)``, GPS (robust), GPS velocity
  between ``X(k-1)`` and ``X(k)`` (each fix once), and either the VO relative pose from
  ``X(k-1)`` or, without VO, a weak kinematic prior (bounded speed and turn rate);
- ground ``G(r)`` (a frame per local ground region): plane observations from the depth
  frontend; the take-off region is anchored by the barometer's zero (the ground at take-off);
- each tracked box: a new object state ``P/Q/V(n)``; the footpoint factor (the box's
  bottom-centre is the projection of the object's ground point — the paper's back-projection,
  Sec. 3.4, as a factor), the object on its ground frame, and a constant-velocity
  (white-acceleration) motion factor from the track's previous state.

Online (:class:`Estimator`): gtsam's ``IncrementalFixedLagSmoother`` (iSAM2) over ``lag_s``
seconds; a frame is final when it is about to leave the window and is returned then, with the
marginal covariance of each object position.  If the solver throws, the window is
re-initialised from the last good estimate and the run goes on (logged, counted in
``recoveries``).  One-way objects (the default) are not variables of the window: they inform
neither the camera nor the ground, so each track is smoothed given them, outside it
(:mod:`eyesky.backend.objects`: the same posterior at a fraction of the cost;
``object_smoother: false`` keeps them in the window).
Offline (:func:`batch_estimate`): the same factors over the whole flight, Levenberg–Marquardt
(one-way objects: then smoothed given that camera and ground, as online).
"""

from __future__ import annotations

import logging
import math
import time
from array import array
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import gtsam
import numpy as np

from eyesky import factors
from eyesky.backend.config import EstimatorConfig
from eyesky.backend.keyframes import Keyframer, interpolate_pose
from eyesky.backend.keys import B, C, E, G, P, Q, V, X
from eyesky.backend.objects import ObjectSmoother, SmoothedObject
from eyesky.errors import EyeskyError
from eyesky.factors.extent_footpoint import beyond_near_edge
from eyesky.records import (
    Array,
    Camera,
    Category,
    FrameEstimate,
    FrameMeasurements,
    GroundObservation,
    GroundPlane,
    ObjectState,
    TrackObservation,
    VelocityFix,
)
from eyesky.regions import region_cell, region_of

logger = logging.getLogger(__name__)

# Birth velocity sigma multipliers by class: vehicles may already be moving fast when first seen.
_BIRTH_SCALE = {
    Category.CAR: 5.0,
    Category.VAN: 5.0,
    Category.TRUCK: 5.0,
    Category.BUS: 5.0,
    Category.MOTOR: 4.0,
    Category.BICYCLE: 2.0,
}


@dataclass
class _TrackState:
    n: int
    time: float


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


def _brief(e: Exception) -> str:
    """gtsam's exception text (several lines, starting with a newline) as one short line."""
    return " ".join(str(e).split())[:200]


def _pose_matrix(p: gtsam.Pose3) -> Array:
    return np.asarray(p.matrix(), dtype=float)


def _world_T_ground_from(world_n: Array, world_point: Array) -> gtsam.Pose3:
    """A ground frame with up-axis ``world_n`` through ``world_point``, x towards world east."""
    z = world_n / np.linalg.norm(world_n)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    world_R_ground = np.stack([x, y, z], axis=1)
    return gtsam.Pose3(gtsam.Rot3(world_R_ground), world_point)


def ground_plane_of(region: int, world_T_ground: gtsam.Pose3, cov6: Array | None) -> GroundPlane:
    """The plane of a ground frame (up-axis and origin in the world) and its (3, 3) covariance
    of (tilt about the frame's x, y [rad], height along its normal [m])."""
    n = world_T_ground.rotation().matrix()[:, 2].copy()
    origin = world_T_ground.translation()
    cov = None
    if cov6 is not None:
        idx = [0, 1, 5]  # right perturbation in the ground frame: tilt x, y; along z
        cov = cov6[np.ix_(idx, idx)]
    return GroundPlane(region, n, np.asarray(origin, float), cov)


class _Builder:
    """Turns :class:`FrameMeasurements` into factors and initial values (online and batch)."""

    def __init__(
        self, camera: Camera, config: EstimatorConfig, smooth_objects: bool = False
    ) -> None:
        self.camera = camera
        self.cfg = config
        # One-way objects smoothed outside the graph (eyesky.backend.objects), or (the
        # Cramér–Rao bound's graph, ``object_smoother: false``) as states in it.
        self.objects: ObjectSmoother | None = None
        if smooth_objects and config.object_coupling == "one-way" and config.object_smoother:
            self.objects = ObjectSmoother(camera, config)
        self.K = factors.calibration(camera.fx, camera.fy, camera.cx, camera.cy)
        self.next_state = 0
        self.tracks: dict[int, _TrackState] = {}
        self.prev: tuple[int, float] | None = None  # (frame, time) of the last frame added
        self.regions: set[int] = set()
        self.state_of: dict[tuple[int, int], int] = {}  # (frame, track id) -> n
        self.carry: dict[int, object] = {}  # key -> value to re-anchor after a restart
        self.prev_raw: gtsam.Pose3 | None = None
        self.prev_had_gps = False
        self.prev_had_att = False
        self.stats_vo_rejected = 0  # VO relative poses the telemetry contradicted
        self.stats_ground_rejected = 0  # plane observations too steep, or far off their region
        self.region_obs: dict[int, int] = {}  # region -> plane observations accepted
        self.stats_skipped = 0  # footpoints whose ray met no ground (no state made)
        self.stats_gated = 0  # detections too far from their track's prediction to link
        self.stats_velocity = 0  # GPS velocity fixes used
        self.keys: deque[tuple[int, float]] = deque()  # recent keyframes (frame, time)
        self.fixes: list[VelocityFix] = []  # GPS velocity fixes waiting for their span's end
        self.compass_added = False
        self.last_gps: tuple[int, float] | None = None  # (keyframe, time) of the last E(k)
        self.gps_bias_carry: Array | None = None  # the bias as estimated before a restart
        # yaw_bias "auto": the bias is a state from the first VO step on. VO measures the
        # camera's motion in its own frame, GPS velocity in the world's: together they see
        # the heading. Without VO nothing observes the bias, and a free shared state only
        # lets the objects' errors pull every heading at once.
        self.bias_on = config.yaw_bias is True

    def build(
        self, m: FrameMeasurements, est: gtsam.Values, alive: Callable[[int], bool]
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, dict[int, float]]:
        cfg = self.cfg
        graph = gtsam.NonlinearFactorGraph()
        new = gtsam.Values()
        stamps: dict[int, float] = {}
        k, t = m.frame, m.time

        def lookup_pose(key: int) -> gtsam.Pose3 | None:
            if new.exists(key):
                return new.atPose3(key)
            if est.exists(key):
                return est.atPose3(key)
            return None

        prev_pose = None
        dt = None
        if self.prev is not None and alive(X(self.prev[0])):
            prev_pose = lookup_pose(X(self.prev[0]))
            dt = max(t - self.prev[1], 1e-3)

        # --- camera ----------------------------------------------------------------------
        if cfg.yaw_bias == "auto" and m.vo is not None:
            self.bias_on = True
        compass = self._compass(est, new, graph, stamps, t) if self.bias_on else None
        if m.world_R_cam is not None:
            R = gtsam.Rot3(m.world_R_cam)
            if compass is not None:
                # The logged attitude turned by the yaw bias as estimated so far: the guess,
                # and the frame the telemetry's motion is expressed in without VO.
                R = compass.rotation().compose(R)
        elif prev_pose is not None:
            R = prev_pose.rotation()
        else:
            R = gtsam.Rot3(np.diag([1.0, -1.0, -1.0]))  # nadir, no better guess
        # VO against the telemetry: a VO that lost itself (a bad two-view start, a wrong
        # match) reports a confident motion the attitude and GPS contradict; such a relative
        # pose is dropped (the telemetry bridges the step), not fought by robust GPS.
        vo = m.vo
        if vo is not None and self.prev_raw is not None and m.world_R_cam is not None:
            dR = self.prev_raw.rotation().between(R)
            T_vo = gtsam.Pose3(vo.prev_T_cur)
            ang = float(np.linalg.norm(gtsam.Rot3.Logmap(dR.between(T_vo.rotation()))))
            if self.prev_had_att and ang > math.radians(cfg.vo_gate_deg):
                vo = None
                self.stats_vo_rejected += 1
        if m.gps_enu is not None:
            tr = np.array(
                [m.gps_enu[0], m.gps_enu[1], m.baro_alt if m.baro_alt is not None else m.gps_enu[2]]
            )
        elif prev_pose is not None:
            tr = np.asarray(prev_pose.translation(), float).copy()
            if vo is not None:
                tr = np.array(prev_pose.compose(gtsam.Pose3(vo.prev_T_cur)).translation(), float)
            if m.baro_alt is not None:
                tr[2] = m.baro_alt
        else:
            tr = np.array([0.0, 0.0, m.baro_alt if m.baro_alt is not None else 0.0])
        X_raw = gtsam.Pose3(R, tr)  # from this frame's measurements alone
        X_init = X_raw
        delta_raw = None  # measured motion since the last frame, where telemetry has it all
        if self.prev_raw is not None and m.gps_enu is not None and self.prev_had_gps:
            delta_raw = self.prev_raw.between(X_raw)
            if vo is not None:
                moved = np.asarray(delta_raw.translation(), float)
                off = np.linalg.norm(np.asarray(gtsam.Pose3(vo.prev_T_cur).translation()) - moved)
                if off > cfg.vo_gate_m + cfg.vo_gate_rel * np.linalg.norm(moved):
                    vo = None
                    self.stats_vo_rejected += 1
        if prev_pose is not None:
            # Start from the previous *estimate* moved by the measured motion (VO, else the
            # change in raw telemetry): raw GPS is metres off the smoothed track, and that
            # offset would reach every new object state's initial guess.
            if vo is not None:
                X_init = prev_pose.compose(gtsam.Pose3(vo.prev_T_cur))
            elif self.prev_raw is not None:
                X_init = prev_pose.compose(self.prev_raw.between(X_raw))
        self.prev_raw = X_raw
        self.prev_had_gps = m.gps_enu is not None
        self.prev_had_att = m.world_R_cam is not None
        new.insert(X(k), X_init)
        stamps[X(k)] = t
        if X(k) in self.carry:  # re-anchored after a solver failure
            graph.add(
                gtsam.PriorFactorPose3(
                    X(k),
                    self.carry.pop(X(k)),
                    gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, 0.02), np.full(3, 0.5)]),
                )
            )
        if m.world_R_cam is not None:
            self._add_attitude(k, m.world_R_cam, graph)
        if m.baro_alt is not None:
            b_prev = None
            if self.prev is not None and alive(B(self.prev[0])):
                b_prev = B(self.prev[0])
            b0 = est.atDouble(b_prev) if b_prev is not None and est.exists(b_prev) else 0.0
            if b_prev is not None and new.exists(b_prev):
                b0 = new.atDouble(b_prev)
            new.insert(B(k), float(b0))
            stamps[B(k)] = t
            graph.add(factors.make_baro_factor(X(k), B(k), m.baro_alt, cfg.sigma_baro))
            if b_prev is not None and dt is not None:
                graph.add(factors.make_bias_walk(b_prev, B(k), dt, cfg.baro_bias_rate))
            else:
                carried = self.carry.pop(B(k), None)
                graph.add(
                    factors.make_bias_prior(
                        B(k), cfg.sigma_baro_bias, float(carried) if carried is not None else 0.0
                    )
                )
        if m.gps_enu is not None and cfg.gps_bias:
            self._add_biased_gps(k, t, m.gps_enu, est, new, graph, stamps, alive)
        elif m.gps_enu is not None:
            graph.add(
                factors.make_gps_factor(
                    X(k),
                    m.gps_enu,
                    cfg.gps_sigma_horizontal,
                    cfg.gps_sigma_vertical,
                    robust="huber",
                )
            )
        elif prev_pose is None:
            # No GPS: the world origin is on the ground below the first camera (FORMATS.md).
            graph.add(
                gtsam.GPSFactor(
                    X(k),
                    np.array([tr[0], tr[1], 0.0]),
                    gtsam.noiseModel.Gaussian.SqrtInformation(np.diag([100.0, 100.0, 0.0])),
                )
            )
        if cfg.gps_velocity:
            self._add_gps_velocities(k, t, m.gps_velocity, graph, alive)
        if prev_pose is not None and dt is not None:
            if vo is not None:
                graph.add(
                    factors.make_vo_factor(
                        X(self.prev[0]), X(k), gtsam.Pose3(vo.prev_T_cur), vo.covariance
                    )
                )
            elif delta_raw is not None:
                # No VO: the change in (interpolated) GPS, barometer and attitude since the last
                # frame, whose errors are strongly correlated in time and so nearly cancel.
                # The barometer's noise is white, so its frame-to-frame change is not better
                # than its value: vertical gets its own (weak) sigma, about world up.
                scale = math.sqrt(max(dt * 30.0, 1e-3))
                cov = np.zeros((6, 6))
                cov[:3, :3] = np.eye(3) * (cfg.telemetry_delta_rot * scale) ** 2
                w = np.diag(
                    [
                        cfg.telemetry_delta_trans,
                        cfg.telemetry_delta_trans,
                        cfg.telemetry_delta_vertical,
                    ]
                )
                Rk = X_raw.rotation().matrix()  # the error's translation is in the camera frame
                cov[3:, 3:] = Rk.T @ (w * scale) ** 2 @ Rk
                graph.add(
                    gtsam.BetweenFactorPose3(
                        X(self.prev[0]), X(k), delta_raw, gtsam.noiseModel.Gaussian.Covariance(cov)
                    )
                )
            else:  # neither VO nor GPS: only that a drone is not arbitrarily fast
                sig = np.r_[
                    np.full(3, cfg.drone_max_turn_rate * dt), np.full(3, cfg.drone_max_speed * dt)
                ]
                graph.add(
                    gtsam.BetweenFactorPose3(
                        X(self.prev[0]), X(k), gtsam.Pose3(), gtsam.noiseModel.Diagonal.Sigmas(sig)
                    )
                )
        self.prev = (k, t)

        # --- ground ------------------------------------------------------------------------
        obs_by_region: dict[int, list[GroundObservation]] = {}
        max_tilt = math.cos(math.radians(cfg.ground_max_tilt_deg))
        for g in m.ground:
            world_n = X_init.rotation().matrix() @ (g.cam_n / np.linalg.norm(g.cam_n))
            if world_n[2] < max_tilt:  # steeper than any ground people stand on: a bad fit
                self.stats_ground_rejected += 1
                continue
            if self.region_obs.get(g.region, 0) >= 3 and alive(G(g.region)):
                # A region seen a few times already: a plane far off its estimate is a bad fit
                # (moving objects in the patch, no texture), not news about the ground.
                Wr = est.atPose3(G(g.region))
                n_est = Wr.rotation().matrix()[:, 2]
                h_est = float(n_est @ (np.asarray(X_init.translation()) - Wr.translation()))
                ang = math.degrees(math.acos(min(1.0, float(n_est @ world_n))))
                if ang > cfg.ground_gate_deg or abs(g.height - h_est) > cfg.ground_gate_m + (
                    cfg.ground_gate_rel * abs(h_est)
                ):
                    self.stats_ground_rejected += 1
                    continue
            self.region_obs[g.region] = self.region_obs.get(g.region, 0) + 1
            obs_by_region.setdefault(g.region, []).append(g)
        regions = set(obs_by_region) | {o.region for o in m.tracks}
        anchors: dict[int, Array] = {}
        level = gtsam.Pose3()  # the take-off datum
        for o in m.tracks:
            if o.region not in anchors:
                p = self._backproject(o.uv, X_init, level)
                if p is not None:
                    anchors[o.region] = p
        for r in sorted(regions):
            if not alive(G(r)):
                self._init_region(
                    r, X_init, obs_by_region.get(r, []), anchors.get(r), est, graph, new, alive
                )
            stamps[G(r)] = t
            if obs_by_region.get(r):
                for g in obs_by_region[r]:
                    sn, sh = cfg.ground_sigma_normal, cfg.ground_sigma_height
                    if g.covariance is not None:
                        sn = float(np.sqrt(max(g.covariance[0, 0], g.covariance[1, 1])))
                        sh = float(np.sqrt(g.covariance[2, 2]))
                    graph.add(
                        factors.make_plane_seen_factor(
                            X(k), G(r), g.cam_n, g.height, sn, sh, cfg.ground_robust_k
                        )
                    )

        # --- objects -----------------------------------------------------------------------
        if self.objects is not None:

            def plane_of(r: int) -> gtsam.Pose3:
                return new.atPose3(G(r)) if new.exists(G(r)) else est.atPose3(G(r))

            self.objects.add(list(m.tracks), k, t, X_init, plane_of)
        else:
            for o in m.tracks:
                self._add_object(o, k, t, X_init, est, new, graph, stamps, alive)
        return graph, new, stamps

    def _add_biased_gps(
        self,
        k: int,
        t: float,
        fix: Array,
        est: gtsam.Values,
        new: gtsam.Values,
        graph: gtsam.NonlinearFactorGraph,
        stamps: dict[int, float],
        alive: Callable[[int], bool],
    ) -> None:
        """The fix on the camera and the receiver's bias ``E(k)``, which follows the last one
        by a Gauss–Markov step (or starts from its prior, or from the bias carried over a
        solver restart)."""
        cfg = self.cfg
        sh, sv = cfg.gps_sigma_horizontal, cfg.gps_sigma_vertical
        last = self.last_gps
        if last is not None and alive(E(last[0])):
            src = new if new.exists(E(last[0])) else est
            new.insert(E(k), np.asarray(src.atPoint3(E(last[0])), float))
            graph.add(
                factors.make_gps_bias_step(
                    E(last[0]), E(k), max(t - last[1], 1e-3), cfg.gps_bias_tau_s, sh, sv
                )
            )
        else:
            mean = self.gps_bias_carry if self.gps_bias_carry is not None else np.zeros(3)
            self.gps_bias_carry = None
            new.insert(E(k), mean)
            graph.add(factors.make_gps_bias_prior(E(k), sh, sv, mean))
        stamps[E(k)] = t
        graph.add(
            factors.make_biased_gps_factor(
                X(k), E(k), fix, cfg.gps_sigma_white_horizontal, cfg.gps_sigma_white_vertical
            )
        )
        self.last_gps = (k, t)

    def _compass(
        self,
        est: gtsam.Values,
        new: gtsam.Values,
        graph: gtsam.NonlinearFactorGraph,
        stamps: dict[int, float],
        t: float,
    ) -> gtsam.Pose3:
        """The compass frame's current estimate; made (with its prior) the first time.  It is
        stamped at every update, so the fixed-lag smoother never marginalises it."""
        stamps[C()] = t
        if new.exists(C()):
            return new.atPose3(C())
        if self.compass_added and est.exists(C()):
            return est.atPose3(C())
        carried = self.carry.pop(C(), None)  # (frame, yaw sigma [rad]) after a solver failure
        if carried is not None:
            frame, sigma = carried
            bias = factors.yaw_bias_of(frame)
        else:
            bias, sigma = 0.0, math.radians(self.cfg.sigma_yaw_bias_deg)
        graph.add(factors.make_compass_prior(C(), sigma, bias))
        new.insert(C(), factors.compass_frame(bias))
        self.compass_added = True
        return new.atPose3(C())

    def _add_attitude(self, k: int, world_R_cam: Array, graph: gtsam.NonlinearFactorGraph) -> None:
        """The logged attitude: about the compass frame (the bias a state), or a plain prior."""
        cfg = self.cfg
        tilt = math.radians(cfg.sigma_tilt_deg)
        if self.bias_on:
            graph.add(
                factors.make_compass_attitude_factor(
                    C(), X(k), world_R_cam, tilt, math.radians(cfg.sigma_yaw_white_deg)
                )
            )
        else:
            graph.add(
                factors.make_attitude_factor(
                    X(k), world_R_cam, tilt, math.radians(cfg.sigma_yaw_deg)
                )
            )

    def _add_gps_velocities(
        self,
        k: int,
        t: float,
        fixes: tuple[VelocityFix, ...],
        graph: gtsam.NonlinearFactorGraph,
        alive: Callable[[int], bool],
    ) -> None:
        """Each GPS velocity fix, once, on the motion between the keyframes about
        ``gps_velocity_span_s / 2`` before and after it (added when the later one comes).

        A span centred on the fix: the mean velocity over it is the fix's to second order,
        and over a long span the VO's per-frame translation noise is small against the
        distance flown, so the fix measures the camera's heading (0.1 s: the VO's noise,
        ~1.5° of direction per keyframe in the oracle benchmark, was the larger error)."""
        half = 0.5 * self.cfg.gps_velocity_span_s
        self.keys.append((k, t))
        while self.keys and self.keys[0][1] < t - 2.0 * half - 1.0:
            self.keys.popleft()
        self.fixes.extend(f for f in fixes if np.all(np.isfinite(f.world_v[:2])))
        tol = 0.5 * self.cfg.keyframe_interval_s
        waiting = []
        for fix in self.fixes:
            if t < fix.time + half - tol:
                waiting.append(fix)
                continue
            before = [(a, ta) for a, ta in self.keys if ta < t - 1e-3 and alive(X(a))]
            if before:
                a, ta = min(before, key=lambda kt: abs(kt[1] - (fix.time - half)))
                self._add_gps_velocity(a, ta, k, t, fix, graph)
        self.fixes = waiting

    def _add_gps_velocity(
        self,
        a: int,
        t_a: float,
        b: int,
        t_b: float,
        fix: VelocityFix,
        graph: gtsam.NonlinearFactorGraph,
    ) -> None:
        """One GPS velocity fix on the motion between keyframes a and b.  The fix is at one
        instant, the factor is the mean over [t_a, t_b]: their difference, the acceleration
        times the fix's distance from the middle, is added to the noise."""
        cfg = self.cfg
        off = cfg.gps_velocity_accel * abs(fix.time - 0.5 * (t_a + t_b))
        graph.add(
            factors.make_gps_velocity_factor(
                X(a),
                X(b),
                t_b - t_a,
                fix.world_v,
                math.hypot(cfg.gps_velocity_sigma, off),
                math.hypot(cfg.gps_velocity_sigma_vertical, off),
                cfg.gps_velocity_robust_k,
            )
        )
        self.stats_velocity += 1

    def _init_region(
        self,
        r: int,
        X_init: gtsam.Pose3,
        obs: list[GroundObservation],
        anchor: Array | None,
        est: gtsam.Values,
        graph: gtsam.NonlinearFactorGraph,
        new: gtsam.Values,
        alive: Callable[[int], bool],
    ) -> None:
        """A new ground frame ``G(r)``: its gauge, and for a cell its terrain prior (level at
        the take-off datum, loosely) and continuity with each neighbouring cell in the window.

        ``anchor``: a world point of the cell (an object's footpoint on the datum), where the
        frame's origin goes; without one, beneath the camera."""
        cfg = self.cfg
        home_tilt = math.radians(cfg.home_ground_sigma_tilt_deg)
        tilt: float | None = None  # prior on the plane itself: tilt [rad], height [m]
        height: float | None = None
        carried = self.carry.pop(G(r), None)
        cam = np.asarray(X_init.translation(), float)
        at = np.array([cam[0], cam[1], 0.0]) if anchor is None else np.asarray(anchor, float)
        if carried is not None:  # re-anchored after a solver failure
            Gr, tilt, height = carried, math.radians(2.0), 0.3
        elif obs:
            world_n = X_init.rotation().matrix() @ (obs[0].cam_n / np.linalg.norm(obs[0].cam_n))
            # The origin beneath the camera, on the observed plane (origins far from the
            # camera made the camera's position worse: 1.95 -> 2.43 m on the oracle's
            # basketball flight).
            Gr = _world_T_ground_from(world_n, cam - obs[0].height * world_n)
            if r == 0:  # the take-off ground: level, at the barometer's zero
                graph.add(
                    factors.make_gauge_prior(
                        G(r), gtsam.Pose3(), 1e3, 1e3, home_tilt, cfg.home_ground_sigma_height
                    )
                )
        else:
            if r == 0:
                Gr = est.atPose3(G(0)) if est.exists(G(0)) else gtsam.Pose3()
                tilt, height = home_tilt, cfg.home_ground_sigma_height
            else:
                Gr = self._predicted_plane(r, at, est, new, alive)
        # The gauge (heading, position along the plane) is arbitrary: pin it firmly, which
        # keeps the system well conditioned and changes no observable quantity.
        graph.add(
            factors.make_gauge_prior(
                G(r), Gr, cfg.gauge_sigma_heading, cfg.gauge_sigma_along, tilt, height
            )
        )
        new.insert(G(r), Gr)
        self.regions.add(r)
        if r == 0 or carried is not None:
            return
        origin = np.asarray(Gr.translation(), float)
        graph.add(
            factors.make_terrain_prior(
                G(r),
                np.array([origin[0], origin[1], 0.0]),
                math.radians(cfg.terrain_sigma_tilt_deg),
                cfg.terrain_sigma_height,
            )
        )
        for s_, Gs in self._neighbours(r, est, new, alive) if cfg.terrain_continuity else ():
            a_p_b = np.array(Gs.transformTo(origin), float)
            a_p_b[2] = 0.0
            graph.add(
                factors.make_terrain_continuity(
                    G(s_),
                    G(r),
                    a_p_b,
                    math.radians(cfg.terrain_continuity_sigma_tilt_deg),
                    cfg.terrain_continuity_sigma_height,
                    cfg.terrain_continuity_robust_k,
                )
            )

    def _neighbours(
        self, r: int, est: gtsam.Values, new: gtsam.Values, alive: Callable[[int], bool]
    ) -> list[tuple[int, gtsam.Pose3]]:
        """The 8 cells around cell ``r`` that are in the window, with their frames."""
        ix, iy = region_cell(r)
        out = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                if dx == dy == 0:
                    continue
                s_ = region_of(ix + dx, iy + dy)
                if s_ < 1:
                    continue
                if new.exists(G(s_)):
                    out.append((s_, new.atPose3(G(s_))))
                elif alive(G(s_)) and est.exists(G(s_)):
                    out.append((s_, est.atPose3(G(s_))))
        return out

    def _predicted_plane(
        self, r: int, at: Array, est: gtsam.Values, new: gtsam.Values, alive: Callable[[int], bool]
    ) -> gtsam.Pose3:
        """The first guess of an unobserved cell: its neighbours' planes carried to ``at``
        (their mean normal and height there), else level at the take-off datum."""
        nbrs = self._neighbours(r, est, new, alive)
        if not nbrs:
            return gtsam.Pose3(gtsam.Rot3(), at)
        ns, zs = [], []
        for _, Gs in nbrs:
            n = Gs.rotation().matrix()[:, 2]
            o = np.asarray(Gs.translation(), float)
            ns.append(n)
            zs.append(o[2] - (n[0] * (at[0] - o[0]) + n[1] * (at[1] - o[1])) / n[2])
        n = np.mean(ns, axis=0)
        return _world_T_ground_from(n, np.array([at[0], at[1], float(np.mean(zs))]))

    def _add_object(
        self,
        o: TrackObservation,
        k: int,
        t: float,
        X_init: gtsam.Pose3,
        est: gtsam.Values,
        new: gtsam.Values,
        graph: gtsam.NonlinearFactorGraph,
        stamps: dict[int, float],
        alive: Callable[[int], bool],
    ) -> None:
        cfg = self.cfg
        Gr = new.atPose3(G(o.region)) if new.exists(G(o.region)) else est.atPose3(G(o.region))
        prev = self.tracks.get(o.id)
        linked = prev is not None and t - prev.time <= cfg.max_link_gap_s and alive(P(prev.n))
        radius = cfg.footprint.radius(o.category.label) if cfg.footpoint_extent else 0.0
        p0 = self._backproject(o.uv, X_init, Gr)
        if p0 is not None and radius > 0.0:
            # The ray meets the ground at the footprint's near edge: the centre lies beyond.
            p0 = beyond_near_edge(p0, np.asarray(X_init.translation(), float), radius)
        if linked and p0 is not None:
            # Gate: a tracker ID switch (or a detection on something else) must not be welded
            # to the track by the stiff motion model; it starts a new object segment instead.
            src = new if new.exists(P(prev.n)) else est
            pred = np.asarray(src.atPoint3(P(prev.n)), float) + (t - prev.time) * np.asarray(
                src.atPoint3(V(prev.n)), float
            )
            rng = float(np.linalg.norm(p0 - np.asarray(X_init.translation(), float)))
            if np.linalg.norm((p0 - pred)[:2]) > max(cfg.link_gate_m, cfg.link_gate_range * rng):
                linked = False
                self.stats_gated += 1
                logger.debug(
                    "gate %s %.2f rng %.1f", o.id, float(np.linalg.norm((p0 - pred)[:2])), rng
                )
        if p0 is None:
            if linked:  # keep the track going from its last estimate
                src = new if new.exists(P(prev.n)) else est
                p0 = np.asarray(src.atPoint3(P(prev.n)), float)
            else:
                self.stats_skipped += 1
                return
        n = self.next_state
        self.next_state += 1
        v0 = np.zeros(3)
        if linked:
            src = new if new.exists(V(prev.n)) else est
            v0 = np.asarray(src.atPoint3(V(prev.n)), float)
        new.insert(P(n), p0)
        new.insert(V(n), v0)
        stamps[P(n)] = stamps[V(n)] = t
        sigma = max(cfg.footpoint_sigma_px, cfg.footpoint_sigma_box * float(o.ltwh[3]))
        if cfg.object_coupling == "one-way":
            graph.add(
                factors.make_standing_footpoint_factor(
                    X(k),
                    P(n),
                    G(o.region),
                    o.uv,
                    self.K,
                    radius,
                    sigma,
                    cfg.on_ground_sigma,
                    cfg.footpoint_robust_k,
                )
            )
        else:
            new.insert(Q(n), Gr.transformTo(p0))
            stamps[Q(n)] = t
            graph.add(
                factors.make_extent_footpoint_factor(
                    X(k), P(n), o.uv, self.K, radius, sigma, cfg.footpoint_robust_k
                )
            )
            for f in factors.make_on_ground_factors(P(n), G(o.region), Q(n), cfg.on_ground_sigma):
                graph.add(f)
        if linked:
            qx, qy, qz = factors.q_for(o.category.label)
            # The ground holds the object's height; a stiff vertical model only hurts conditioning.
            q = (qx, qy, max(qz, cfg.vertical_q))
            graph.add(factors.make_motion_factor(P(prev.n), V(prev.n), P(n), V(n), prev.time, t, q))
        else:
            s = cfg.birth_velocity_sigma * _BIRTH_SCALE.get(o.category, 1.0)
            graph.add(
                gtsam.PriorFactorPoint3(
                    V(n), np.zeros(3), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, s))
                )
            )
        self.tracks[o.id] = _TrackState(n, t)
        self.state_of[(k, o.id)] = n

    def _backproject(self, uv: Array, X_cam: gtsam.Pose3, Gr: gtsam.Pose3) -> Array | None:
        """The footpoint's ray from ``X_cam`` meets the ground frame ``Gr`` (world_T_ground)."""
        cam = self.camera  # uv is undistorted already: the plain pinhole ray
        ray = np.array([(uv[0] - cam.cx) / cam.fx, (uv[1] - cam.cy) / cam.fy, 1.0])
        d = X_cam.rotation().matrix() @ (ray / np.linalg.norm(ray))
        c = np.asarray(X_cam.translation(), float)
        n = Gr.rotation().matrix()[:, 2]
        origin = np.asarray(Gr.translation(), float)
        den = float(n @ d)
        if den > -1e-3:
            return None
        s = float(n @ (origin - c)) / den
        if not 0.0 < s < 2000.0:
            return None
        return c + s * d


def _object_states(
    m: FrameMeasurements,
    builder: _Builder,
    est: gtsam.Values,
    world_T_cam: gtsam.Pose3 | None,
    cov_of,
) -> tuple[ObjectState, ...]:
    out = []
    c = None if world_T_cam is None else np.asarray(world_T_cam.translation(), float)
    for o in m.tracks:
        n = builder.state_of.get((m.frame, o.id))
        if n is None or not est.exists(P(n)):
            p, v, cov = np.full(3, np.nan), np.full(3, np.nan), None
        else:
            p = np.asarray(est.atPoint3(P(n)), float)
            v = np.asarray(est.atPoint3(V(n)), float)
            cov = cov_of(P(n))
        rng = float(np.linalg.norm(p - c)) if c is not None and np.all(np.isfinite(p)) else math.nan
        out.append(ObjectState(o.id, o.category, p, cov, v, rng, o.ltwh, o.score))
    return tuple(out)


def _smoothed_states(
    m: FrameMeasurements,
    smoothed: dict[int, SmoothedObject],
    pose: gtsam.Pose3 | None,
    camera: Camera,
    plane_of: Callable[[int], gtsam.Pose3 | None],
    cam_cov: Array | None,
    ground_cov_of: Callable[[int], Array | None] | None,
) -> tuple[ObjectState, ...]:
    """The frame's boxes as object states.  One-way, each smoothed covariance (given the
    camera and the ground) adds theirs: ``Σ + J_c Σ_c J_cᵀ + J_g Σ_g J_gᵀ``, the Jacobians
    those of the box's ray meeting its ground plane
    (:func:`eyesky.factors.standing_footpoint.hit_sensitivity`).  ``ground_cov_of`` None:
    covariances are off (none is given)."""
    cam = camera
    c = None if pose is None else np.asarray(pose.translation(), float)
    out = []
    for o in m.tracks:
        s = smoothed.get(o.id)
        if s is None:
            p, v, cov = np.full(3, np.nan), np.full(3, np.nan), None
        else:
            p, v, cov = s.world_p, s.velocity, None
            Gr = plane_of(o.region)
            if ground_cov_of is not None and pose is not None and Gr is not None:
                cov = s.covariance.copy()
                ray = np.array([(o.uv[0] - cam.cx) / cam.fx, (o.uv[1] - cam.cy) / cam.fy, 1.0])
                hit = factors.hit_sensitivity(pose, Gr, ray)
                g_cov = ground_cov_of(G(o.region))
                if cam_cov is None or g_cov is None:
                    cov = None  # without the camera's or the ground's share it would lie
                elif hit is not None:
                    _, Jc, Jg = hit
                    cov += Jc @ cam_cov @ Jc.T + Jg @ g_cov @ Jg.T
        rng = float(np.linalg.norm(p - c)) if c is not None and np.all(np.isfinite(p)) else math.nan
        out.append(ObjectState(o.id, o.category, p, cov, v, rng, o.ltwh, o.score))
    return tuple(out)


def _given(
    m: FrameMeasurements,
    builder: _Builder,
    cov_of: Callable[[int], Array | None],
    pose: gtsam.Pose3,
    cam_cov: Array | None,
    ground_cov_of: Callable[[int], Array | None],
    est,
) -> Callable[[int], Array | None]:
    """``cov_of`` with the camera's and the ground's uncertainty carried into each one-way
    object's marginal: ``Σ + J_c Σ_c J_cᵀ + J_g Σ_g J_gᵀ``, the Jacobians those of the object's
    ray meeting its ground plane (:func:`eyesky.factors.standing_footpoint.hit_sensitivity`)."""
    cam = builder.camera
    added: dict[int, Array] = {}
    for o in m.tracks:
        n = builder.state_of.get((m.frame, o.id))
        if n is None or not est.exists(G(o.region)):
            continue
        ray = np.array([(o.uv[0] - cam.cx) / cam.fx, (o.uv[1] - cam.cy) / cam.fy, 1.0])
        hit = factors.hit_sensitivity(pose, est.atPose3(G(o.region)), ray)
        if hit is None:
            continue
        _, Jc, Jg = hit
        extra = np.zeros((3, 3))
        if cam_cov is not None:
            extra += Jc @ cam_cov @ Jc.T
        g_cov = ground_cov_of(G(o.region))
        if g_cov is not None:
            extra += Jg @ g_cov @ Jg.T
        added[P(n)] = extra

    def of(key: int) -> Array | None:
        c = cov_of(key)
        return None if c is None else c + added.get(key, 0.0)

    return of


def _interpolated(m: FrameMeasurements, a: FrameEstimate, b: FrameEstimate | None) -> FrameEstimate:
    """A frame between keyframes ``a`` and ``b`` (``b`` None: after the last keyframe), from
    their estimates: see :mod:`eyesky.backend.keyframes`."""
    span = None if b is None else max(b.time - a.time, 1e-9)
    s = 0.0 if span is None else min(max((m.time - a.time) / span, 0.0), 1.0)
    pose = a.world_T_cam
    if b is not None and b.world_T_cam is not None:
        pose = b.world_T_cam if pose is None else interpolate_pose(pose, b.world_T_cam, s)
    c = None if pose is None else pose[:3, 3]

    def finite(f: FrameEstimate | None) -> dict[int, ObjectState]:
        if f is None:
            return {}
        return {o.id: o for o in f.objects if np.all(np.isfinite(o.world_p))}

    at_a, at_b = finite(a), finite(b)
    out = []
    for o in m.tracks:
        oa, ob = at_a.get(o.id), at_b.get(o.id)
        if oa is not None and ob is not None:
            p = (1.0 - s) * oa.world_p + s * ob.world_p
            v = (1.0 - s) * oa.velocity + s * ob.velocity
            cov = oa.covariance if s < 0.5 else ob.covariance
        elif oa is not None:
            p, v, cov = oa.world_p + (m.time - a.time) * oa.velocity, oa.velocity, oa.covariance
        elif ob is not None and b is not None:
            p, v, cov = ob.world_p - (b.time - m.time) * ob.velocity, ob.velocity, ob.covariance
        else:
            p, v, cov = np.full(3, np.nan), np.full(3, np.nan), None
        rng = float(np.linalg.norm(p - c)) if c is not None and np.all(np.isfinite(p)) else math.nan
        out.append(ObjectState(o.id, o.category, p, cov, v, rng, o.ltwh, o.score))
    return FrameEstimate(m.frame, m.time, pose, tuple(out), a.ground, a.yaw_bias)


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


class _Emitter:
    """Puts keyframe estimates and the frames between them out in frame order."""

    def __init__(self) -> None:
        self.last_key: FrameEstimate | None = None
        self.between: list[FrameMeasurements] = []  # non-key frames since ``last_key``

    def key(self, fe: FrameEstimate) -> list[FrameEstimate]:
        out = [_interpolated(m, self.last_key, fe) for m in self.between] if self.last_key else []
        self.last_key, self.between = fe, []
        return [*out, fe]

    def flush(self) -> list[FrameEstimate]:
        """The frames after the last keyframe (moved on from it by their velocities)."""
        out = [_interpolated(m, self.last_key, None) for m in self.between] if self.last_key else []
        self.between = []
        return out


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
        self._builder = _Builder(camera, self.cfg, smooth_objects=True)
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
        self._emitter = _Emitter()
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
                _brief(e),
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
        builder = _Builder(self.camera, self.cfg, smooth_objects=True)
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
                _brief(e),
            )
            self._builder = _Builder(self.camera, self.cfg, smooth_objects=True)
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
            cov_of = _given(
                m, self._builder, cov.get, pose, self._cam_cov, self._given_cov.get, self._est
            )
        fe = FrameEstimate(
            m.frame,
            m.time,
            None if pose is None else _pose_matrix(pose),
            _object_states(m, self._builder, self._est, pose, cov_of),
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
        ground frame's marginals through the ray–plane Jacobians (:func:`_given`)."""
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
            None if pose is None else _pose_matrix(pose),
            _smoothed_states(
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
                logger.warning("frame %d: the solver failed (%s)", km.frame, _brief(e))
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
) -> tuple[_Builder, gtsam.NonlinearFactorGraph, gtsam.Values]:
    """Every keyframe's factors in one graph (what :func:`batch_estimate` optimises); with
    ``smooth_objects``, one-way objects go to the builder's smoother instead of the graph."""
    builder = _Builder(camera, config, smooth_objects)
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
            return gtsam.Marginals(g, _subset(est, g))
        except RuntimeError as e:
            logger.warning("batch: no covariances (%s)", _brief(e))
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
    emitter = _Emitter()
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
            None if pose is None else _pose_matrix(pose),
            _object_states(
                m,
                builder,
                est,
                pose,
                cov
                if given is None or pose is None
                else _given(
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
            logger.warning("batch: no covariances (%s)", _brief(e))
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
    emitter = _Emitter()
    out = []
    for m in frames:
        if m.frame not in key_frames:
            emitter.between.append(m)
            continue
        pose = pose_of(m.frame)
        smoothed = objects.finalise(m.frame, pose_of, plane_of, horizon_s=cfg.lag_s)
        states = _smoothed_states(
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
            None if pose is None else _pose_matrix(pose),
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


def _subset(values: gtsam.Values, graph: gtsam.NonlinearFactorGraph) -> gtsam.Values:
    """The values of ``graph``'s keys."""
    out = gtsam.Values()
    for k in graph.keyVector():
        out.insert(k, _value(values, k))
    return out


def _value(values: gtsam.Values, key: int):
    c = gtsam.Symbol(key).chr()
    if c in (ord("x"), ord("g"), ord("c")):
        return values.atPose3(key)
    if c == ord("b"):
        return values.atDouble(key)
    return values.atPoint3(key)  # p, q, v, e


def _solve_one_way(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int
) -> tuple[gtsam.Values, gtsam.NonlinearFactorGraph, gtsam.NonlinearFactorGraph]:
    """The batch solve with one-way objects: the camera and the ground from their own factors,
    then the objects given them (held by tight priors; the objects' factors have no Jacobian
    in them, which Levenberg–Marquardt's cost check would otherwise fight).  Returns the
    estimate, the camera-and-ground graph and the objects' graph (for their marginals)."""
    given = gtsam.NonlinearFactorGraph()
    objects = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None:
            continue
        (objects if any(_is_object_key(k) for k in f.keys()) else given).push_back(f)
    est = _solve_batch(given, _subset(values, given), max_iterations)
    held = gtsam.Values()
    for k in objects.keyVector():
        if _is_object_key(k):
            held.insert(k, _value(values, k))
        elif not held.exists(k):
            v = _value(est, k) if est.exists(k) else _value(values, k)
            held.insert(k, v)
            n = 6 if gtsam.Symbol(k).chr() in (ord("x"), ord("g"), ord("c")) else 1
            prior = gtsam.noiseModel.Isotropic.Sigma(n, 1e-6)
            if n == 6:
                objects.push_back(gtsam.PriorFactorPose3(k, v, prior))
            else:
                objects.push_back(gtsam.PriorFactorDouble(k, v, prior))
    if objects.size():
        solved = _solve_batch(objects, held, max_iterations)
        for k in solved.keys():
            if _is_object_key(k):
                est.insert(k, _value(solved, k))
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
        logger.warning("batch: %s; solving again with QR and diagonal damping", _brief(e))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setLinearSolverType("MULTIFRONTAL_QR")
    params.setDiagonalDamping(True)
    params.setlambdaInitial(1e-3)
    try:
        return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    except RuntimeError as e:
        raise EyeskyError(None, f"the batch solve failed: {_brief(e)}") from None
