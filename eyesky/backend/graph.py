"""The joint graph's factors and initial values, frame by frame (:class:`GraphBuilder`).

Every keyframe adds (see :mod:`eyesky.factors`):

- camera ``X(k)``: attitude prior (logged attitude + mount) through the compass frame ``C()``,
  one state for the flight whose yaw is the compass's bias (``yaw_bias``; else a weak yaw
  prior), barometer height with a random-walk bias ``B(k)``, GPS (robust) with its offset
  ``E(k)``, GPS velocity between ``X(k-1)`` and ``X(k)`` (each fix once), and either the VO
  relative pose from ``X(k-1)`` or, without VO, a weak kinematic prior (bounded speed and turn
  rate);
- ground ``G(r)`` (a frame per local ground region): plane observations from the depth
  frontend; the take-off region is anchored by the barometer's zero (the ground at take-off);
- each tracked box: one-way, to the track smoother (:mod:`eyesky.backend.objects`), or as a
  new object state ``P/V(n)`` (``Q(n)`` coupled) with the footpoint factor (the box's
  bottom-centre is the projection of the object's ground point — the paper's back-projection,
  Sec. 3.4, as a factor), the object on its ground frame, and a constant-velocity
  (white-acceleration) motion factor from the track's previous state.

Used online (:mod:`eyesky.backend.estimator`) and in batch (:mod:`eyesky.backend.batch`).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from eyesky import factors
from eyesky.backend.config import EstimatorConfig
from eyesky.backend.keys import B, C, E, G, P, Q, V, X
from eyesky.backend.objects import ObjectSmoother, birth_scale
from eyesky.factors.extent_footpoint import beyond_near_edge
from eyesky.records import (
    Array,
    Camera,
    FrameMeasurements,
    GroundObservation,
    GroundPlane,
    TrackObservation,
    VelocityFix,
)
from eyesky.regions import regions_around

logger = logging.getLogger(__name__)


@dataclass
class _TrackState:
    n: int
    time: float


def brief(e: Exception) -> str:
    """gtsam's exception text (several lines, starting with a newline) as one short line."""
    return " ".join(str(e).split())[:200]


def pose_matrix(p: gtsam.Pose3) -> Array:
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


class GraphBuilder:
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
        out = []
        for s_ in regions_around(r):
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
            s = cfg.birth_velocity_sigma * birth_scale(o.category)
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
