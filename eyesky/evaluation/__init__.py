"""Evaluation against ground truth: MOT metrics, the localisation table, camera trajectory error.

- :func:`mot_metrics` / :func:`mot_metrics_combined`: HOTA, CLEAR-MOT and identity scores of
  2D tracks (TrackEval, with py-motmetrics' figures where the two libraries differ).
- :func:`evaluate_localization`: 3D object position error by camera range (paper Table 2),
  and split into level and raised true ground.
- :func:`trajectory_error` / :func:`relative_pose_error`: camera APE / RPE (evo).
"""

from eyesky.evaluation.localization import (
    BinnedErrors,
    ErrorStats,
    GroundErrors,
    LocalizationResult,
    evaluate_localization,
)
from eyesky.evaluation.mot import MotMetrics, box_iou, mot_metrics, mot_metrics_combined
from eyesky.evaluation.trajectory import (
    TrajectoryError,
    read_euroc_groundtruth,
    read_kitti_poses,
    relative_pose_error,
    trajectory_error,
)

__all__ = [
    "BinnedErrors",
    "ErrorStats",
    "GroundErrors",
    "LocalizationResult",
    "MotMetrics",
    "TrajectoryError",
    "box_iou",
    "evaluate_localization",
    "mot_metrics",
    "mot_metrics_combined",
    "read_euroc_groundtruth",
    "read_kitti_poses",
    "relative_pose_error",
    "trajectory_error",
]
