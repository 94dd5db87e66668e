"""Score a run folder against a flight's ground truth (``eyesky eval``).

MOT metrics of ``tracks.txt`` against ``gt/gt.txt``; the paper's Table-2 localisation error of
the world positions in ``tracks.txt`` against ``gt/objects_3d.csv`` (by range bin, and on level
and on raised true ground: :mod:`eyesky.evaluation.localization`); the camera trajectory
``camera.tum`` against ``gt/camera.tum`` (absolute and SE(3)-aligned).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from eyesky.errors import EyeskyError
from eyesky.evaluation.localization import LocalizationResult, evaluate_localization
from eyesky.evaluation.mot import MotMetrics, mot_metrics
from eyesky.evaluation.trajectory import TrajectoryError, trajectory_error
from eyesky.io.detections import read_ground_truth, read_tracks
from eyesky.io.flight import load_manifest
from eyesky.io.outputs import attach_world, read_objects_3d, read_tum
from eyesky.io.video import open_frames


@dataclass(frozen=True)
class RunReport:
    """Everything ``eyesky eval`` measures for one run."""

    mot: MotMetrics
    localization: LocalizationResult
    trajectory: dict[str, TrajectoryError]

    def to_markdown(self, title: str = "eyesky run") -> str:
        lines = [self.localization.to_markdown(f"{title}: 3D localisation error [m]"), ""]
        lines.append(self.mot.to_markdown(f"{title}: MOT metrics"))
        lines.append("")
        lines.append(f"### {title}: camera trajectory error [m]")
        lines.append("")
        lines.append("| alignment | RMSE | mean | max | rot. RMSE [deg] | poses |")
        lines.append("|---|---|---|---|---|---|")
        for name, e in self.trajectory.items():
            lines.append(
                f"| {name} | {e.rmse:.3f} | {e.mean:.3f} | {e.max:.3f} | "
                f"{e.rot_rmse_deg:.3f} | {e.n} |"
            )
        return "\n".join(lines) + "\n"


def evaluate_run(out_dir: str | Path, flight_dir: str | Path) -> RunReport:
    """Score ``out_dir`` (a run) against ``flight_dir/gt`` (a simulated or surveyed flight)."""
    out = Path(out_dir)
    flight = Path(flight_dir)
    gt_dir = flight / "gt"
    if not gt_dir.is_dir():
        raise EyeskyError(gt_dir, "no ground truth: eval needs a flight with a gt/ folder")
    m = load_manifest(flight)
    fps = m.fps if m.fps is not None else open_frames(flight / m.video).fps
    gt = attach_world(
        read_ground_truth(gt_dir / "gt.txt"), read_objects_3d(gt_dir / "objects_3d.csv")
    )
    pred = read_tracks(out / "tracks.txt")
    gt_cam = read_tum(gt_dir / "camera.tum")
    est_cam = read_tum(out / "camera.tum")
    trajectory = {}
    if len(est_cam):
        trajectory = {
            "none": trajectory_error(gt_cam, est_cam, align="none"),
            "se3": trajectory_error(gt_cam, est_cam, align="se3"),
        }
    return RunReport(
        mot=mot_metrics(gt, pred),
        localization=evaluate_localization(
            gt, pred, gt_cam, est_cam if len(est_cam) else None, fps
        ),
        trajectory=trajectory,
    )
