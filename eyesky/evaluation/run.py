"""Score a run folder against a flight's ground truth (``eyesky eval``).

MOT metrics of ``tracks.txt`` against ``gt/gt.txt`` (or any MOTChallenge ground-truth file),
its ignored rows taken out first (:func:`eyesky.evaluation.mot.drop_ignored`); where the flight
has the 3D ground truth too (``gt/objects_3d.csv``, ``gt/camera.tum``: simulated or surveyed
flights), the paper's Table-2 localisation error of the world positions in ``tracks.txt`` (by
range bin, and on level and on raised true ground: :mod:`eyesky.evaluation.localization`) and
the camera trajectory ``camera.tum`` against ``gt/camera.tum`` (absolute and SE(3)-aligned).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eyesky.errors import EyeskyError
from eyesky.evaluation.localization import LocalizationResult, evaluate_localization
from eyesky.evaluation.mot import MotMetrics, drop_ignored, mot_metrics
from eyesky.evaluation.trajectory import TrajectoryError, trajectory_error
from eyesky.io.detections import read_ground_truth, read_tracks
from eyesky.io.flight import MANIFEST, load_manifest
from eyesky.io.outputs import attach_world, read_objects, read_objects_3d, read_summary, read_tum
from eyesky.io.video import open_frames

logger = logging.getLogger(__name__)

__all__ = ["EllipseCoverage", "RunReport", "check_run_flight", "evaluate_run"]

# chi-square quantile, 2 degrees of freedom, 95 %: the horizontal 95 % ellipse.
_CHI2_2_95 = 5.991464547107979


@dataclass(frozen=True)
class EllipseCoverage:
    """How often the truth lies inside the run's own 95 % horizontal ellipses
    (``objects.csv``'s east/north sigmas, no cross terms): ``coverage`` of the ``n`` matched
    estimates with sigmas (honest uncertainty: about 0.95; the issue's band 0.90-0.98), and
    ``without_sigma`` matched estimates that had none."""

    coverage: float
    n: int
    without_sigma: int

    def as_dict(self) -> dict[str, Any]:
        return {"coverage": self.coverage, "n": self.n, "without_sigma": self.without_sigma}


def ellipse_coverage(
    objects_csv: Path, localization: LocalizationResult, gt_world: np.ndarray, pred_ids: np.ndarray
) -> EllipseCoverage:
    """The share of matched object-frames whose true (east, north) is inside the estimate's
    95 % ellipse: ``(Δe/σe)² + (Δn/σn)² ≤ χ²₂(0.95)``."""
    rows = {(o.frame, o.id): o for o in read_objects(objects_csv)}
    inside = n = without = 0
    for f, g, p in zip(
        localization.frame, localization.gt_index, localization.pred_index, strict=True
    ):
        o = rows.get((int(f), int(pred_ids[p])))
        if o is None or not np.all(np.isfinite(o.world_p_obj)):
            continue
        s = o.sigma[:2]
        if not np.all(np.isfinite(s)) or np.any(s <= 0.0):
            without += 1
            continue
        d = (o.world_p_obj[:2] - gt_world[g, :2]) / s
        n += 1
        inside += float(d @ d) <= _CHI2_2_95
    return EllipseCoverage(inside / n if n else float("nan"), n, without)


@dataclass(frozen=True)
class RunReport:
    """Everything ``eyesky eval`` measures for one run.

    ``localization`` is None and ``trajectory`` empty where the ground truth is 2-D only;
    ``gt_ignored`` / ``pred_ignored``: ground-truth rows and tracker boxes not scored (ignored
    rows and what they cover).
    """

    mot: MotMetrics
    localization: LocalizationResult | None
    trajectory: dict[str, TrajectoryError] = field(default_factory=dict)
    gt_ignored: int = 0
    pred_ignored: int = 0
    ellipses: EllipseCoverage | None = None

    def to_markdown(self, title: str = "eyesky run") -> str:
        lines = []
        if self.localization is not None:
            lines += [self.localization.to_markdown(f"{title}: 3D localisation error [m]"), ""]
        if self.ellipses is not None and self.ellipses.n:
            e = self.ellipses
            lines += [
                f"95 % horizontal ellipses (objects.csv sigmas) hold the truth for "
                f"{100.0 * e.coverage:.1f} % of {e.n} matched estimates"
                + (f" ({e.without_sigma} had no sigma)" if e.without_sigma else "")
                + ".",
                "",
            ]
        lines.append(self.mot.to_markdown(f"{title}: MOT metrics"))
        if self.gt_ignored:
            lines.append(
                f"Not scored: {self.gt_ignored} ignored ground-truth rows (conf 0, VisDrone "
                f"class 0/11) and {self.pred_ignored} tracker boxes on them.\n"
            )
        if self.trajectory:
            lines += ["", f"### {title}: camera trajectory error [m]", ""]
            lines.append("| alignment | RMSE | mean | max | rot. RMSE [deg] | poses |")
            lines.append("|---|---|---|---|---|---|")
            for name, e in self.trajectory.items():
                lines.append(
                    f"| {name} | {e.rmse:.3f} | {e.mean:.3f} | {e.max:.3f} | "
                    f"{e.rot_rmse_deg:.3f} | {e.n} |"
                )
        return "\n".join(lines).rstrip("\n") + "\n"

    def to_json(self) -> dict[str, Any]:
        """``eyesky eval --json``'s object (FORMATS.md): ``mot``, ``localization`` (or null),
        ``trajectory`` (alignment -> statistics), ``ignored``.  NaN figures are written as null
        by :func:`eyesky.io.outputs.clean_json`."""
        return {
            "mot": self.mot.as_dict(),
            "localization": None if self.localization is None else self.localization.as_dict(),
            "trajectory": {k: e.as_dict() for k, e in self.trajectory.items()},
            "ignored": {"gt_rows": self.gt_ignored, "pred_boxes": self.pred_ignored},
            "ellipses": None if self.ellipses is None else self.ellipses.as_dict(),
        }


def _fingerprint(flight: Path) -> tuple[bytes, list[tuple[str, int]]]:
    """A flight folder's manifest and the names and sizes of its files (log, video,
    detections): equal for a copy, different for another flight."""
    files = sorted((p.name, p.stat().st_size) for p in flight.iterdir() if p.is_file())
    return (flight / MANIFEST).read_bytes(), files


def _same_flight(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return _fingerprint(a) == _fingerprint(b)
    except OSError:
        return False


def _has_3d(gt_dir: Path) -> bool:
    return (gt_dir / "objects_3d.csv").is_file() and (gt_dir / "camera.tum").is_file()


def check_run_flight(run_dir: str | Path, flight_dir: str | Path) -> Path | None:
    """The flight ``run_dir/summary.json`` names (None without a summary), checked against
    ``flight_dir``: another flight is an :class:`EyeskyError` (scoring a run against the wrong
    ground truth gives figures that look real).  A flight folder moved since the run (the one
    named is gone) is accepted with a warning, as is a copy (the same ``flight.yaml``, files
    of the same names and sizes)."""
    summary_path = Path(run_dir) / "summary.json"
    if not summary_path.is_file():
        return None
    named = Path(read_summary(summary_path).flight)
    flight = Path(flight_dir)
    if _same_flight(named, flight):
        return named
    if not named.exists():
        logger.warning(
            "%s: the run was made from %s, which is gone; scoring it against %s",
            summary_path,
            named,
            flight,
        )
        return named
    raise EyeskyError(
        summary_path,
        f"the run was made from the flight {named}, not {flight}: give --flight {named} "
        "(or leave --flight out)",
    )


def evaluate_run(
    out_dir: str | Path, flight_dir: str | Path | None = None, gt: str | Path | None = None
) -> RunReport:
    """Score the run ``out_dir`` against a flight's ground truth.

    ``flight_dir``: the flight with ``gt/`` (default: the one the run's ``summary.json``
    names; another flight than that is an error).  ``gt``: a MOTChallenge ground-truth file to
    use instead of ``flight_dir/gt/gt.txt``.  MOT metrics always; the localisation table and
    the camera error where ``gt/objects_3d.csv`` and ``gt/camera.tum`` exist (and ``gt`` is not
    given: another file's ids need not be ``objects_3d.csv``'s).
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise EyeskyError(out, "run folder not found")
    if flight_dir is None:
        summary = out / "summary.json"
        if gt is None and not summary.is_file():
            raise EyeskyError(out, "no summary.json naming the flight: give --flight or --gt")
        flight = Path(read_summary(summary).flight) if summary.is_file() else None
    else:
        flight = Path(flight_dir)
        check_run_flight(out, flight)
    gt_dir = flight / "gt" if flight is not None else None
    if gt is not None:
        gt_path = Path(gt)
    elif gt_dir is not None and gt_dir.is_dir():
        gt_path = gt_dir / "gt.txt"
    else:
        raise EyeskyError(gt_dir, "no ground truth: eval needs a flight with a gt/ folder, or --gt")
    kept = drop_ignored(read_ground_truth(gt_path), read_tracks(out / "tracks.txt"))
    if kept.gt_dropped:
        logger.info(
            "%s: %d ignored rows (conf 0, VisDrone class 0/11) and %d tracker boxes on them "
            "not scored",
            gt_path,
            kept.gt_dropped,
            kept.pred_dropped,
        )
    mot = mot_metrics(kept.gt, kept.pred)
    if gt is not None or flight is None or gt_dir is None or not _has_3d(gt_dir):
        return RunReport(mot, None, {}, kept.gt_dropped, kept.pred_dropped)
    m = load_manifest(flight)
    fps = m.fps if m.fps is not None else open_frames(flight / m.video).fps
    gt_boxes = attach_world(kept.gt, read_objects_3d(gt_dir / "objects_3d.csv"))
    gt_cam = read_tum(gt_dir / "camera.tum")
    est_cam = read_tum(out / "camera.tum")
    trajectory = {}
    if len(est_cam):
        trajectory = {
            "none": trajectory_error(gt_cam, est_cam, align="none"),
            "se3": trajectory_error(gt_cam, est_cam, align="se3"),
        }
    localization = evaluate_localization(
        gt_boxes, kept.pred, gt_cam, est_cam if len(est_cam) else None, fps
    )
    ellipses = None
    if (out / "objects.csv").is_file():
        ellipses = ellipse_coverage(out / "objects.csv", localization, gt_boxes.world, kept.pred.id)
    return RunReport(mot, localization, trajectory, kept.gt_dropped, kept.pred_dropped, ellipses)
