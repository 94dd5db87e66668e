"""The joint estimator's settings (``estimator:`` in ``configs/default.yaml``).

Dependency-free on purpose (no gtsam): :mod:`eyesky.config` composes it into the pipeline
config without importing the backend, and :mod:`eyesky.backend.estimator` imports it from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from eyesky._validate import at_least, in_range, non_negative, positive

__all__ = ["EstimatorConfig", "FootprintConfig"]


@dataclass(frozen=True)
class FootprintConfig:
    """Footprint radius per class [m]: how far the box's bottom edge (the footprint's near
    edge, :mod:`eyesky.factors.extent_footpoint`) lies from the ground point under the
    object's centre.  A rectangle L x W seen from a random heading has a mean half-extent along
    the view of (2/π)(L/2 + W/2); the defaults are that for a class's typical size (car
    4.5 x 1.8 m, van 5 x 2, truck 7 x 2.5, bus 12 x 2.55, motor 2 x 0.8, bicycle 1.8 x 0.6,
    tricycles 2.5 x 1.2) and a 0.25 m disc for people; ``other``: classes not named."""

    pedestrian: float = 0.25
    people: float = 0.25
    bicycle: float = 0.76
    car: float = 2.0
    van: float = 2.23
    truck: float = 3.02
    tricycle: float = 1.18
    awning_tricycle: float = 1.18
    bus: float = 4.63
    motor: float = 0.89
    other: float = 0.0

    def __post_init__(self) -> None:
        non_negative(self, *(f for f in self.__dataclass_fields__))

    def radius(self, label: str) -> float:
        """The radius of a VisDrone class name (``awning-tricycle`` etc.)."""
        return float(getattr(self, label.replace("-", "_"), self.other))


@dataclass(frozen=True)
class EstimatorConfig:
    """The joint estimator (:mod:`eyesky.backend.estimator`): noise models and the window."""

    lag_s: float = 3.0
    marginalize_every_s: float = 1.0
    keyframe_interval_s: float = 0.1
    sigma_baro: float = 0.2
    sigma_baro_bias: float = 0.3
    baro_bias_rate: float = 0.05
    sigma_tilt_deg: float = 0.5
    sigma_yaw_deg: float = 5.0  # the heading prior per keyframe without a yaw-bias state
    # The compass's yaw bias as one state for the flight (eyesky.factors.compass): each
    # keyframe's heading is then measured about the bias, with the compass's white noise.
    # "auto": from the first VO step on (what makes the bias observable, with GPS velocity).
    yaw_bias: bool | Literal["auto"] = "auto"
    sigma_yaw_bias_deg: float = 10.0  # prior on the bias
    sigma_yaw_white_deg: float = 1.0  # heading noise per keyframe about the bias
    # GPS velocity between keyframes (eyesky.factors.gps_velocity), each fix used once: with
    # VO it sees the camera's heading, so the yaw bias.
    gps_velocity: bool = True
    gps_velocity_sigma: float = 0.15  # [m/s] horizontal
    gps_velocity_sigma_vertical: float = 0.3  # [m/s]
    gps_velocity_span_s: float = 1.0  # [s] between the keyframes about each fix
    gps_velocity_accel: float = 2.0  # [m/s²]: the fix is not at the interval's middle
    gps_velocity_robust_k: float = 2.0  # Huber threshold [whitened σ]
    # The GPS error [m]: with gps_bias, the σ of its Gauss-Markov offset (a state,
    # eyesky.factors.gps_bias) of time constant gps_bias_tau_s, each fix adding white noise.
    gps_sigma_horizontal: float = 2.5
    gps_sigma_vertical: float = 5.0
    gps_bias: bool = True
    gps_bias_tau_s: float = 20.0
    gps_sigma_white_horizontal: float = 0.5
    gps_sigma_white_vertical: float = 1.0
    telemetry_delta_rot: float = 0.01
    telemetry_delta_trans: float = 0.1
    telemetry_delta_vertical: float = 0.3
    vo_gate_m: float = 1.0
    vo_gate_rel: float = 0.5
    vo_gate_deg: float = 3.0
    drone_max_speed: float = 15.0
    drone_max_turn_rate: float = 1.5
    footpoint_sigma_px: float = 2.0
    # The box's bottom edge is the footprint's near edge (eyesky.factors.extent_footpoint),
    # with the class radii of ``footprint``; false: the paper's point footpoint.
    footpoint_extent: bool = True
    footprint: FootprintConfig = field(default_factory=FootprintConfig)
    # Measured: box bottom edges against the true footprint edge's projection scatter by
    # 0.05-0.20 box heights (simulated detector, TNT tracks; pedestrians, cars, buses).
    footpoint_sigma_box: float = 0.1
    footpoint_robust_k: float = 2.0
    # A box the tracker interpolated into a gap (no detection behind it): "predict" steps the
    # object's motion model through it and outputs the smoothed state there, no footpoint
    # (a straight line between two detections measures nothing new, and taking it as
    # independent made the ellipses too tight); "measure": a footpoint like any other.  The
    # per-track smoother (object_smoother) does this; in-window object states always measure.
    interpolated_boxes: Literal["predict", "measure"] = "predict"
    on_ground_sigma: float = 0.1
    # "one-way": each object is localised given the camera and the ground, which it does not
    # inform (eyesky.factors.standing_footpoint): coupled, the objects' constant-velocity
    # residuals shrink with the scene's scale, so least squares raised the planes and sank
    # the camera by metres. "joint": the fully coupled model.
    object_coupling: Literal["one-way", "joint"] = "one-way"
    # One-way objects online: smoothed outside the iSAM2 window, one linear chain per track
    # (eyesky.backend.objects; the same posterior, the objects no longer 99 % of the window's
    # variables). False: object states in the window, as before (the speed baseline).
    object_smoother: bool = True
    # The terrain: an unmeasured cell's plane is level at the take-off datum within these;
    # with terrain_continuity each cell also continues its neighbours' planes (a Cauchy
    # kernel lets a terrace step).  Off: on the plateau flights it raised the level ground's
    # error (seed 0: 1.80 -> 2.85 m, seed 1: 3.02 -> 3.39 m) and changed nothing on the ramp.
    terrain_sigma_tilt_deg: float = 5.0
    terrain_sigma_height: float = 2.0
    terrain_continuity: bool = False
    terrain_continuity_sigma_tilt_deg: float = 2.0
    terrain_continuity_sigma_height: float = 0.3
    terrain_continuity_robust_k: float = 1.0
    ground_sigma_normal: float = 0.02
    ground_sigma_height: float = 0.1
    ground_robust_k: float = 2.0
    ground_max_tilt_deg: float = 20.0
    ground_gate_deg: float = 5.0
    ground_gate_m: float = 0.5
    ground_gate_rel: float = 0.03
    gauge_sigma_heading: float = 0.01
    gauge_sigma_along: float = 0.1
    home_ground_sigma_tilt_deg: float = 0.05
    home_ground_sigma_height: float = 0.05
    birth_velocity_sigma: float = 5.0
    max_link_gap_s: float = 2.0
    vertical_q: float = 1.0
    link_gate_m: float = 2.0
    link_gate_range: float = 0.05
    relinearize_threshold: float = 0.1
    relinearize_skip: int = 1
    partial_relinearization: bool = True
    factorization: Literal["QR", "CHOLESKY"] = "CHOLESKY"
    reuse_factor_slots: bool = True
    covariances: bool = True
    covariance_every_s: float = 0.5

    def __post_init__(self) -> None:
        # noise sigmas, rates and scales: 0 makes a factor singular, < 0 or NaN fails mid-run
        positive(
            self,
            "lag_s",  # <= 0: every state leaves the window at once (0 % 3D coverage)
            "sigma_baro",
            "sigma_baro_bias",
            "baro_bias_rate",
            "sigma_tilt_deg",
            "sigma_yaw_deg",
            "gps_sigma_horizontal",
            "gps_sigma_vertical",
            "gps_bias_tau_s",
            "gps_sigma_white_horizontal",
            "gps_sigma_white_vertical",
            "telemetry_delta_rot",
            "telemetry_delta_trans",
            "telemetry_delta_vertical",
            "vo_gate_m",
            "vo_gate_deg",
            "drone_max_speed",
            "drone_max_turn_rate",
            "footpoint_sigma_px",
            "footpoint_robust_k",
            "on_ground_sigma",
            "terrain_sigma_tilt_deg",
            "terrain_sigma_height",
            "terrain_continuity_sigma_tilt_deg",
            "terrain_continuity_sigma_height",
            "terrain_continuity_robust_k",
            "ground_sigma_normal",
            "ground_sigma_height",
            "ground_robust_k",
            "ground_gate_deg",
            "ground_gate_m",
            "gauge_sigma_heading",
            "gauge_sigma_along",
            "home_ground_sigma_tilt_deg",
            "home_ground_sigma_height",
            "birth_velocity_sigma",
            "vertical_q",
            "link_gate_m",
            "relinearize_threshold",
        )
        # 0 is meaningful: marginalise at every update, every frame a keyframe, no relative
        # slack, no link across a gap, covariances at every frame
        non_negative(
            self,
            "marginalize_every_s",
            "keyframe_interval_s",
            "vo_gate_rel",
            "footpoint_sigma_box",
            "ground_gate_rel",
            "max_link_gap_s",
            "link_gate_range",
            "covariance_every_s",
        )
        in_range(self, "ground_max_tilt_deg", 0.0, 90.0)
        at_least(self, "relinearize_skip", 1)
        if self.lag_s < self.keyframe_interval_s:
            raise ValueError(
                f"lag_s ({self.lag_s}) must be >= keyframe_interval_s ({self.keyframe_interval_s}):"
                " the window must hold a keyframe"
            )
