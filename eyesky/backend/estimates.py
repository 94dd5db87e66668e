"""A keyframe's estimate as the outputs hold it: object states with their covariances, and
the frames between keyframes (:class:`Emitter`), online and in batch."""

from __future__ import annotations

import math
from collections.abc import Callable

import gtsam
import numpy as np

from eyesky import factors
from eyesky.backend.graph import GraphBuilder
from eyesky.backend.keyframes import interpolate_pose
from eyesky.backend.keys import G, P, V
from eyesky.backend.objects import SmoothedObject
from eyesky.records import (
    Array,
    Camera,
    FrameEstimate,
    FrameMeasurements,
    ObjectState,
)


def object_states(
    m: FrameMeasurements,
    builder: GraphBuilder,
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


def smoothed_states(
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
    (:func:`eyesky.factors.standing_footpoint.hit_sensitivities`).  ``ground_cov_of`` None:
    covariances are off (none is given)."""
    cam = camera
    c = None if pose is None else np.asarray(pose.translation(), float)
    covs: dict[int, Array | None] = {}
    if ground_cov_of is not None and pose is not None:
        # The camera's and each ground frame's share, for every box of the frame at once.
        with_cov = [
            (o, plane_of(o.region), ground_cov_of(G(o.region)))
            for o in m.tracks
            if o.id in smoothed
        ]
        with_cov = [(o, W, g) for o, W, g in with_cov if W is not None]
        if with_cov:
            rays = np.array(
                [
                    [(o.uv[0] - cam.cx) / cam.fx, (o.uv[1] - cam.cy) / cam.fy, 1.0]
                    for o, _, _ in with_cov
                ]
            )
            Jc, Jg, hit = factors.hit_sensitivities(
                pose,
                [np.asarray(W.rotation().matrix(), float) for _, W, _ in with_cov],
                [np.asarray(W.translation(), float) for _, W, _ in with_cov],
                rays,
            )
            cam_part = Jc @ cam_cov @ np.transpose(Jc, (0, 2, 1)) if cam_cov is not None else None
            for i, (o, _, g_cov) in enumerate(with_cov):
                if cam_part is None or g_cov is None:
                    covs[o.id] = None  # without the camera's or the ground's share it would lie
                    continue
                cov = smoothed[o.id].covariance.copy()
                if hit[i]:
                    cov += cam_part[i] + Jg[i] @ g_cov @ Jg[i].T
                covs[o.id] = cov
    out = []
    for o in m.tracks:
        s = smoothed.get(o.id)
        if s is None:
            p, v, cov = np.full(3, np.nan), np.full(3, np.nan), None
        else:
            p, v, cov = s.world_p, s.velocity, covs.get(o.id)
        rng = float(np.linalg.norm(p - c)) if c is not None and np.all(np.isfinite(p)) else math.nan
        out.append(ObjectState(o.id, o.category, p, cov, v, rng, o.ltwh, o.score))
    return tuple(out)


def with_given_covariance(
    m: FrameMeasurements,
    builder: GraphBuilder,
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


class Emitter:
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
