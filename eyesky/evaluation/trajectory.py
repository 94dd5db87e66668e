"""Camera trajectory error against ground truth, computed with evo.

- :func:`trajectory_error`: absolute pose error (APE / ATE).  The two trajectories are
  associated by timestamp (``evo.core.sync.associate_trajectories``, nearest stamp within
  ``max_time_diff`` [s]), the estimate is optionally aligned to the reference by Umeyama's
  method (``"se3"``: rotation + translation, ``"sim3"``: also scale; ``"none"``), then
  ``e_i = |world_p_cam_est,i - world_p_cam_gt,i|`` [m] (evo ``APE`` translation part) and
  the rotation angle of ``gt_R_i^T · est_R_i`` [deg] (evo ``APE`` rotation_angle_deg).
- :func:`relative_pose_error`: RPE over pose pairs ``delta`` apart (metres of travelled path,
  frames, or degrees/radians of rotation; pairs chosen on the estimate's path, consecutive
  unless ``all_pairs``): translation norm of ``(gt_i^-1 gt_j)^-1 (est_i^-1 est_j)`` [m] and its
  rotation angle [deg].

Inputs are :class:`eyesky.records.Trajectory` (``world_T_cam``, quaternions x y z w); the
inputs are never modified (evo's ``align`` works in place, on our own copies).  Statistics
are evo's: rmse, mean, median, std (population, ``ddof=0``), min, max.

Readers for two reference formats used by evo's test data live here too:
:func:`read_kitti_poses` (KITTI odometry: 12 floats per line, row-major 3×4 ``[R|t]``) and
:func:`read_euroc_groundtruth` (EuRoC MAV ``state_groundtruth_estimate0/data.csv``).  TUM
files are read by :func:`eyesky.io.outputs.read_tum`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from eyesky.errors import EyeskyError
from eyesky.records import Trajectory

Array = NDArray[np.float64]

__all__ = [
    "TrajectoryError",
    "read_euroc_groundtruth",
    "read_kitti_poses",
    "relative_pose_error",
    "trajectory_error",
]

ALIGNMENTS = ("none", "se3", "sim3")
DELTA_UNITS = ("m", "frames", "deg", "rad")


@dataclass(frozen=True, eq=False)
class TrajectoryError:
    """Pose error statistics of an estimated camera trajectory.

    Translation [m]: ``rmse``, ``mean``, ``median``, ``std``, ``min``, ``max`` over ``n``
    associated poses (APE) or pose pairs (RPE).  Rotation [deg]: ``rot_rmse_deg`` ...
    ``rot_max_deg``.  ``align``: the alignment used; ``scale``: its scale (1 unless
    ``sim3``); ``gt_T_est``: the 4×4 similarity applied to the estimate (``[s·R | t]``,
    identity for ``"none"``).  ``t``: (n,) reference times [s] of the poses (APE) or of the
    second pose of each pair (RPE); ``errors_m`` / ``errors_deg``: (n,) per-pose errors.
    ``kind``: "APE" or "RPE"; ``delta`` / ``delta_unit`` for RPE.
    """

    kind: str
    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    n: int
    rot_rmse_deg: float
    rot_mean_deg: float
    rot_median_deg: float
    rot_std_deg: float
    rot_min_deg: float
    rot_max_deg: float
    align: str
    scale: float
    gt_T_est: Array
    t: Array
    errors_m: Array
    errors_deg: Array
    delta: float | None = None
    delta_unit: str | None = None

    def as_dict(self) -> dict[str, float | int | str | None]:
        """The scalar fields (for JSON summaries)."""
        keys = ["kind", "rmse", "mean", "median", "std", "min", "max", "n", "rot_rmse_deg"]
        keys += ["rot_mean_deg", "rot_median_deg", "rot_std_deg", "rot_min_deg", "rot_max_deg"]
        keys += ["align", "scale", "delta", "delta_unit"]
        return {k: getattr(self, k) for k in keys}

    def to_markdown(self, title: str = "Camera trajectory error") -> str:
        """A small Markdown table: translation [m] and rotation [deg] statistics."""
        cols = ("rmse", "mean", "median", "std", "min", "max")
        head = "| | " + " | ".join(cols) + " | n |"
        t_row = "| translation [m] | " + " | ".join(f"{getattr(self, c):.3f}" for c in cols)
        r_row = "| rotation [deg] | " + " | ".join(
            f"{getattr(self, 'rot_' + c + '_deg'):.3f}" for c in cols
        )
        what = f"{self.kind}, alignment {self.align}"
        if self.align == "sim3":
            what += f" (scale {self.scale:.4f})"
        if self.kind == "RPE":
            what += f", delta {self.delta:g} {self.delta_unit}"
        lines = [f"### {title}", "", what, "", head, "|---|" + "---|" * (len(cols) + 1)]
        lines += [f"{t_row} | {self.n} |", f"{r_row} | {self.n} |"]
        return "\n".join(lines) + "\n"


def _to_evo(traj: Trajectory, what: str) -> Any:
    """Validate a Trajectory and convert it to an evo PoseTrajectory3D (quaternions w x y z)."""
    from evo.core.trajectory import PoseTrajectory3D

    if not isinstance(traj, Trajectory):
        raise EyeskyError(None, f"{what} must be eyesky.records.Trajectory")
    t = np.asarray(traj.t, dtype=float).reshape(-1)
    p = np.asarray(traj.world_p_cam, dtype=float)
    q = np.asarray(traj.world_q_cam, dtype=float)
    n = len(t)
    if n == 0:
        raise EyeskyError(None, f"{what} trajectory is empty")
    if p.shape != (n, 3) or q.shape != (n, 4):
        raise EyeskyError(
            None,
            f"{what} trajectory has {n} times but positions {p.shape} and quaternions {q.shape}",
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise EyeskyError(None, f"{what} trajectory has non-finite values")
    # Repeated stamps occur in real logs (TUM fr2_desk, EuRoC V102); evo copes with them.
    if n > 1 and np.any(np.diff(t) < 0):
        k = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
        raise EyeskyError(None, f"{what} trajectory time goes backwards at pose {k} ({t[k]:.6f} s)")
    norm = np.linalg.norm(q, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-3):
        raise EyeskyError(None, f"{what} trajectory has non-unit quaternions")
    q = q / norm[:, None]
    return PoseTrajectory3D(
        positions_xyz=p, orientations_quat_wxyz=q[:, [3, 0, 1, 2]], timestamps=t
    )


def _associate_align(
    gt: Trajectory, est: Trajectory, align: str, max_time_diff: float
) -> tuple[Any, Any, float, Array]:
    """Associated (and aligned) evo copies, the scale and the 4×4 applied to the estimate."""
    from evo.core import sync
    from evo.core.geometry import GeometryException

    if align not in ALIGNMENTS:
        raise ValueError(f"align must be one of {ALIGNMENTS}, not {align!r}")
    if not max_time_diff >= 0.0:
        raise ValueError(f"max_time_diff must be >= 0, not {max_time_diff!r}")
    ref, est_e = _to_evo(gt, "gt"), _to_evo(est, "est")
    try:
        ref, est_e = sync.associate_trajectories(ref, est_e, max_diff=float(max_time_diff))
    except sync.SyncException:
        raise EyeskyError(
            None,
            f"gt ({gt.t[0]:.3f}..{gt.t[-1]:.3f} s) and est ({est.t[0]:.3f}..{est.t[-1]:.3f} s) "
            f"share no timestamps within {max_time_diff} s",
        ) from None
    est_e = copy.deepcopy(est_e)  # evo's align() transforms in place
    T = np.eye(4)
    scale = 1.0
    if align != "none":
        if ref.num_poses < 3:
            raise EyeskyError(
                None, f"{align} alignment needs >= 3 associated poses, got {ref.num_poses}"
            )
        try:
            r_a, t_a, s = est_e.align(ref, correct_scale=(align == "sim3"))
        except GeometryException as e:
            raise EyeskyError(None, f"{align} alignment failed: {e}") from None
        scale = float(s)
        T[:3, :3] = scale * np.asarray(r_a)
        T[:3, 3] = np.asarray(t_a)
    return ref, est_e, scale, T


def _stats(errors: Array) -> tuple[float, float, float, float, float, float]:
    """evo's statistics: rmse, mean, median, std, min, max."""
    e = np.asarray(errors, dtype=float)
    return (
        math.sqrt(float(np.mean(e**2))),
        float(np.mean(e)),
        float(np.median(e)),
        float(np.std(e)),
        float(np.min(e)),
        float(np.max(e)),
    )


def _result(
    kind: str,
    trans: Array,
    rot: Array,
    align: str,
    scale: float,
    T: Array,
    t: Array,
    delta: float | None = None,
    delta_unit: str | None = None,
) -> TrajectoryError:
    rmse, mean, median, std, mn, mx = _stats(trans)
    r_rmse, r_mean, r_median, r_std, r_min, r_max = _stats(rot)
    return TrajectoryError(
        kind=kind,
        rmse=rmse,
        mean=mean,
        median=median,
        std=std,
        min=mn,
        max=mx,
        n=len(trans),
        rot_rmse_deg=r_rmse,
        rot_mean_deg=r_mean,
        rot_median_deg=r_median,
        rot_std_deg=r_std,
        rot_min_deg=r_min,
        rot_max_deg=r_max,
        align=align,
        scale=scale,
        gt_T_est=T,
        t=np.asarray(t, dtype=float),
        errors_m=np.asarray(trans, dtype=float),
        errors_deg=np.asarray(rot, dtype=float),
        delta=delta,
        delta_unit=delta_unit,
    )


def trajectory_error(
    gt: Trajectory, est: Trajectory, align: str = "none", max_time_diff: float = 0.01
) -> TrajectoryError:
    """Absolute pose error (APE) of ``est`` against ``gt`` after optional alignment.

    ``align``: ``"none"``, ``"se3"`` (Umeyama, rotation + translation) or ``"sim3"`` (also
    scale, for scale-free monocular estimates).  Poses are associated by nearest timestamp
    within ``max_time_diff`` [s].  Raises :class:`EyeskyError` for empty or malformed
    trajectories and when no timestamps associate.
    """
    from evo.core import metrics

    ref, est_e, scale, T = _associate_align(gt, est, align, max_time_diff)
    ape_t = metrics.APE(metrics.PoseRelation.translation_part)
    ape_t.process_data((ref, est_e))
    ape_r = metrics.APE(metrics.PoseRelation.rotation_angle_deg)
    ape_r.process_data((ref, est_e))
    return _result("APE", ape_t.error, ape_r.error, align, scale, T, ref.timestamps)


def relative_pose_error(
    gt: Trajectory,
    est: Trajectory,
    delta: float,
    delta_unit: str = "m",
    all_pairs: bool = False,
    align: str = "none",
    max_time_diff: float = 0.01,
    rel_delta_tol: float = 0.1,
) -> TrajectoryError:
    """Relative pose error (RPE, drift) over pose pairs ``delta`` apart.

    ``delta_unit``: ``"m"`` (travelled path length, pairs accepted within ``delta *
    rel_delta_tol``), ``"frames"`` (associated pose index), ``"deg"``/``"rad"`` (rotation).
    Pairs are chosen on the estimate's path, consecutive (non-overlapping) unless
    ``all_pairs``; ``align`` as in :func:`trajectory_error` (scale matters for "m" deltas).
    Raises :class:`EyeskyError` when no pair is ``delta`` apart.
    """
    from evo.core import filters, metrics

    units = {
        "m": metrics.Unit.meters,
        "frames": metrics.Unit.frames,
        "deg": metrics.Unit.degrees,
        "rad": metrics.Unit.radians,
    }
    if delta_unit not in units:
        raise ValueError(f"delta_unit must be one of {DELTA_UNITS}, not {delta_unit!r}")
    if not (math.isfinite(delta) and delta > 0):
        raise ValueError(f"delta must be a positive number, not {delta!r}")
    if delta_unit == "frames" and float(delta) != int(delta):
        raise ValueError(f"delta must be an integer number of frames, not {delta!r}")
    ref, est_e, scale, T = _associate_align(gt, est, align, max_time_diff)
    errors = []
    ids: list[int] = []
    for relation in (
        metrics.PoseRelation.translation_part,
        metrics.PoseRelation.rotation_angle_deg,
    ):
        rpe = metrics.RPE(
            relation,
            delta=int(delta) if delta_unit == "frames" else float(delta),
            delta_unit=units[delta_unit],
            rel_delta_tol=rel_delta_tol,
            all_pairs=all_pairs,
        )
        try:
            rpe.process_data((ref, est_e))
        except (filters.FilterException, metrics.MetricsException):
            raise EyeskyError(
                None,
                f"RPE: no pose pairs {delta:g} {delta_unit} apart among {ref.num_poses} poses",
            ) from None
        errors.append(rpe.error)
        ids = rpe.delta_ids
    # delta_ids holds the second index of each pair; report the time where each pair ends.
    t = ref.timestamps[np.asarray(ids, dtype=int)]
    return _result("RPE", errors[0], errors[1], align, scale, T, t, float(delta), delta_unit)


def _loadtxt(path: str | Path, **kwargs: Any) -> Array:
    try:
        return np.loadtxt(path, ndmin=2, **kwargs)
    except OSError as e:
        raise EyeskyError(path, f"cannot read: {e.strerror or e}") from None
    except ValueError as e:
        raise EyeskyError(path, f"malformed numbers: {e}") from None


def read_kitti_poses(path: str | Path, times: ArrayLike | str | Path | None = None) -> Trajectory:
    """KITTI odometry poses (N lines of 12 floats, row-major 3×4 ``[R | t]``) -> Trajectory.

    ``times``: (N,) timestamps [s], or the path of a KITTI ``times.txt``; default: the pose
    index (0, 1, 2, ...).  KITTI stores camera-to-world poses of the left camera, so the
    result is ``world_T_cam`` in KITTI's camera-0 world frame (x right, y down, z forward).
    """
    a = _loadtxt(path)
    if a.shape[1] != 12 or len(a) == 0:
        raise EyeskyError(path, f"KITTI poses need 12 numbers per line, got {a.shape[1]}")
    if times is None:
        t = np.arange(len(a), dtype=float)
    elif isinstance(times, (str, Path)):
        t = _loadtxt(times)[:, 0]
    else:
        t = np.asarray(times, dtype=float).reshape(-1)
    if len(t) != len(a):
        raise EyeskyError(path, f"{len(a)} poses but {len(t)} timestamps")
    M = a.reshape(-1, 3, 4)
    return Trajectory.from_matrices(t, M[:, :, :3], M[:, :, 3])


def read_euroc_groundtruth(path: str | Path) -> Trajectory:
    """EuRoC MAV ground truth csv (``t[ns], p x y z [m], q w x y z, ...``) -> Trajectory.

    Times become seconds; quaternions are reordered to x y z w.
    """
    a = _loadtxt(path, delimiter=",", comments="#")
    if a.shape[1] < 8 or len(a) == 0:
        raise EyeskyError(path, f"EuRoC ground truth needs >= 8 columns, got {a.shape[1]}")
    return Trajectory(a[:, 0] * 1e-9, a[:, 1:4].copy(), a[:, [5, 6, 7, 4]].copy())
