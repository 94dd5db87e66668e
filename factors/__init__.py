"""GTSAM factors of eyesky, one module per factor (importable as ``eyesky.factors``).

Each module has a pure ``residual(...) -> (r, jacobians)`` with analytic Jacobians ``res_D_x``
on gtsam's tangent spaces, and a ``make_..._factor`` constructor.  Most return gtsam
built-ins (C++, no Python callback):

=====================  ========================================  ===========================
module                 factor                                    keys
=====================  ========================================  ===========================
``vo``                 ``BetweenFactorPose3``                    Pose3, Pose3
``baro``               ``BarometricFactor`` (+ bias priors)      Pose3, double
``attitude``           ``PriorFactorPose3``, rank-3 noise        Pose3
``compass``            ``BetweenFactorPose3``, rank-3 noise      Pose3 (compass frame), Pose3
                       (attitude with a yaw-bias state)
``gps_velocity``       ``CustomFactor``                          Pose3, Pose3
``gps``                ``GPSFactor``, robust noise               Pose3
``plane``              ``OrientedPlane3Factor``                  Pose3, OrientedPlane3
``footpoint``          ``GenericProjectionFactorCal3_S2``        Pose3, Point3
``extent_footpoint``   ``CustomFactor`` (the footprint's near     Pose3, Point3
                       edge; radius 0: ``footpoint``)
``motion``             ``WnoaMotionFactorPoint3``                Point3 ×4 (p, v, p', v')
``point_on_plane``     ``CustomFactor`` (or a linearised         Point3, OrientedPlane3
                       ``LinearContainerFactor``)
``ground_frame``       ``CustomFactor`` (plane observation),     Pose3, Pose3 (ground frame);
                       built-ins for objects on the ground       Point3, Pose3, Point3
=====================  ========================================  ===========================

Pose keys are ``world_T_cam``: rotation optical → ENU world, translation the camera centre [m].

Example::

    from eyesky import factors
    graph.add(factors.make_footpoint_factor(X(k), P(j), uv, factors.calibration(fx, fy, cx, cy)))
    graph.add(factors.make_point_on_plane_factor(P(j), G(0), sigma=0.2))
"""

from __future__ import annotations

from .attitude import make_attitude_factor
from .baro import make_baro_factor, make_bias_prior, make_bias_walk, pressure_kpa_for_height
from .compass import (
    compass_frame,
    make_compass_attitude_factor,
    make_compass_prior,
    yaw_bias_of,
)
from .extent_footpoint import make_extent_footpoint_factor
from .footpoint import calibration, make_footpoint_factor
from .gps import make_gps_factor
from .gps_bias import make_biased_gps_factor, make_gps_bias_prior, make_gps_bias_step
from .gps_velocity import make_gps_velocity_factor
from .ground_frame import (
    make_gauge_prior,
    make_ground_observation_factor,
    make_on_ground_factors,
    make_plane_seen_factor,
    make_terrain_continuity,
    make_terrain_prior,
)
from .motion import Q_DEFAULTS, make_motion_factor, process_covariance, q_for
from .plane import make_plane_factor
from .point_on_plane import make_linear_point_on_plane_factor, make_point_on_plane_factor
from .standing_footpoint import (
    hit_sensitivities,
    hit_sensitivity,
    make_standing_footpoint_factor,
    observed_points,
)
from .vo import make_vo_factor

__all__ = [
    "Q_DEFAULTS",
    "calibration",
    "compass_frame",
    "make_attitude_factor",
    "make_gauge_prior",
    "make_ground_observation_factor",
    "make_plane_seen_factor",
    "make_on_ground_factors",
    "make_terrain_continuity",
    "make_terrain_prior",
    "make_baro_factor",
    "make_bias_prior",
    "make_bias_walk",
    "make_compass_attitude_factor",
    "make_compass_prior",
    "make_extent_footpoint_factor",
    "make_standing_footpoint_factor",
    "observed_points",
    "make_biased_gps_factor",
    "make_gps_bias_prior",
    "make_gps_bias_step",
    "hit_sensitivities",
    "hit_sensitivity",
    "make_footpoint_factor",
    "make_gps_factor",
    "make_gps_velocity_factor",
    "make_linear_point_on_plane_factor",
    "make_motion_factor",
    "make_plane_factor",
    "make_point_on_plane_factor",
    "make_vo_factor",
    "pressure_kpa_for_height",
    "process_covariance",
    "q_for",
    "yaw_bias_of",
]
