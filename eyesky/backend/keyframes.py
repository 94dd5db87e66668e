"""Keyframes: the estimator's states at a lower rate than the video, every frame still output.

A 3 s window at 30 fps holds ~90 camera poses and, with 30 objects in view, ~2700 object
states; the update and the marginal covariances grow with that.  The camera and the objects
move smoothly over a tenth of a second, so the graph gets states only at *keyframes* (every
``keyframe_interval_s``, and at every frame that carries a ground-plane observation):

- the VO between consecutive frames is composed into one relative pose between keyframes,
  its covariance carried along (``Σ_ac = Ad(T_bc⁻¹) Σ_ab Ad(T_bc⁻¹)ᵀ + Σ_bc``, gtsam's right
  perturbation);
- telemetry and tracked boxes are taken at the keyframe itself, except the GPS velocity fixes,
  each in one frame only: a keyframe carries every fix since the previous keyframe;
- the last frame of a flight is a keyframe too;
- every frame between two final keyframes is output by interpolation: the camera pose along the
  geodesic between the two keyframe poses, each object between its two keyframe states (or
  moved by its estimated velocity from the nearer one, when only one holds the object), with the
  nearer state's covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np

from eyesky.records import Array, FrameMeasurements, RelativePose, VelocityFix


def compose_relative(a: RelativePose, b: RelativePose) -> RelativePose:
    """``a`` (frame i -> j) then ``b`` (j -> k): the relative pose i -> k with its covariance."""
    T_ab = gtsam.Pose3(a.prev_T_cur)
    T_bc = gtsam.Pose3(b.prev_T_cur)
    Ad = T_bc.inverse().AdjointMap()
    cov = Ad @ a.covariance @ Ad.T + b.covariance
    return RelativePose(np.asarray(T_ab.compose(T_bc).matrix(), float), 0.5 * (cov + cov.T))


@dataclass
class Keyframer:
    """Decides which frames are keyframes and carries the VO between them (online).

    ``push(m)`` returns the measurement to add to the graph when ``m`` is a keyframe (with the
    VO composed since the previous keyframe), else None.  ``interval_s <= 0``: every frame.
    """

    interval_s: float
    _last_time: float | None = None
    _vo: RelativePose | None = None
    _vo_broken: bool = False
    _held: FrameMeasurements | None = None  # the last frame pushed, if it was not a keyframe
    _fixes: tuple[VelocityFix, ...] = ()  # GPS velocity fixes since the last keyframe

    def push(self, m: FrameMeasurements) -> FrameMeasurements | None:
        self._fixes += m.gps_velocity
        if self._last_time is not None:
            if m.vo is None:
                self._vo_broken = True  # a gap in VO: no relative pose across it
            elif not self._vo_broken:
                self._vo = m.vo if self._vo is None else compose_relative(self._vo, m.vo)
        due = (
            self._last_time is None
            or m.time - self._last_time >= self.interval_s - 1e-6
            or bool(m.ground)
        )
        if not due:
            self._held = m
            return None
        return self._key(m)

    def _key(self, m: FrameMeasurements) -> FrameMeasurements:
        vo = None if self._vo_broken else self._vo
        fixes = self._fixes
        self._last_time, self._vo, self._vo_broken, self._held = m.time, None, False, None
        self._fixes = ()
        return replace(m, vo=vo, gps_velocity=fixes)

    def close(self) -> FrameMeasurements | None:
        """At the end of the flight: the last frame as a keyframe, if it was not one (so the
        flight's end is estimated, not extrapolated)."""
        return None if self._held is None else self._key(self._held)


def interpolate_pose(T_a: Array, T_b: Array, s: float) -> Array:
    """The pose a fraction ``s`` along the geodesic from ``T_a`` to ``T_b`` (4×4 each)."""
    a, b = gtsam.Pose3(T_a), gtsam.Pose3(T_b)
    xi = gtsam.Pose3.Logmap(a.between(b))
    return np.asarray(a.compose(gtsam.Pose3.Expmap(s * xi)).matrix(), float)
