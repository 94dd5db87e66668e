"""The paper's Table 2 on simulated flights: 3D localisation error by range, method by method.

Rows as in the paper, plus ours, all from one run's measurements (``measurements.jsonl``:
telemetry, tracks, VO and ground-plane observations), on the same flight:

- ``Det+Flat_Ground_Asmp``: every raw detection's footpoint back-projected, frame by frame,
  onto the flat ground z = 0 with the telemetry camera (the paper's first row);
- ``Det+Our_Ground_Est``: the same detections through the estimated ground: the latest plane
  observed of the ground region (12 m cell) the footpoint falls in;
- ``Det+Trk+Our_Ground_Est``: the tracker's boxes instead of raw detections (false positives
  gone, boxes smoothed), through the same planes;
- ``Joint online``: the sliding-window estimator (:class:`eyesky.backend.estimator.Estimator`);
- ``Joint offline``: batch LM over the whole flight (:func:`~eyesky.backend.estimator.
  batch_estimate`).

``ground="oracle"`` replaces the run's VO and ground observations by the simulator's oracle
(known noise, :mod:`eyesky.sim.oracle`), to measure the estimator apart from the frontend.
Errors are pooled over seeds per scene (every matched object-frame counts once), and given per
range bin and, next to the bins, on level and on raised true ground (the object's true ground
within 0.3 m of the take-off ground z = 0, or farther off it: :func:`~eyesky.evaluation.
localization.is_level`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eyesky.backend.estimator import Estimator, batch_estimate
from eyesky.config import PipelineConfig
from eyesky.evaluation.localization import (
    GROUND_NAMES,
    LEVEL_TOLERANCE_M,
    ErrorStats,
    LocalizationResult,
    evaluate_localization,
    is_level,
)
from eyesky.io.detections import read_ground_truth
from eyesky.io.flight import load_flight
from eyesky.io.outputs import attach_world, read_frame_measurements, read_objects_3d, read_tum
from eyesky.records import (
    Array,
    Boxes,
    Camera,
    Category,
    FrameEstimate,
    FrameMeasurements,
    ObjectState,
    TrackObservation,
    Trajectory,
)

logger = logging.getLogger(__name__)

METHODS: tuple[str, ...] = (
    "Det+Flat_Ground_Asmp",
    "Det+Our_Ground_Est",
    "Det+Trk+Our_Ground_Est",
    "Joint online",
    "Joint offline",
)
BIN_LABELS = ("overall", "≤10 m", "≤25 m", ">25 m")
COLUMNS = (*BIN_LABELS, *GROUND_NAMES)  # the range bins, then level / raised ground
CELL_M = 12.0  # ground regions: square world cells, as the ground frontend makes them


def region_of_point(world_xy: Array, cell_m: float = CELL_M) -> int:
    """The ground region (cell) holding a world point (east, north) [m]; ids as the frontend."""
    from eyesky.sim.oracle import region_of

    return region_of(math.floor(world_xy[0] / cell_m), math.floor(world_xy[1] / cell_m))


def _ray_hit(camera: Camera, R: Array, c: Array, uv: Array, n_w: Array, d: float) -> Array:
    ray = np.array([(uv[0] - camera.cx) / camera.fx, (uv[1] - camera.cy) / camera.fy, 1.0])
    r = R @ (ray / np.linalg.norm(ray))
    den = float(n_w @ r)
    s = (d - float(n_w @ c)) / den if den < -1e-3 else math.nan
    return c + s * r if s > 0 else np.full(3, math.nan)


def per_frame_localize(
    camera: Camera,
    frames: Iterable[FrameMeasurements],
    boxes: Callable[[FrameMeasurements], Sequence[TrackObservation]] | None = None,
    use_ground: bool = True,
) -> list[FrameEstimate]:
    """The paper's per-frame back-projection (Sec. 3.4), no filtering across frames.

    ``boxes(m)``: the boxes to localise at frame ``m`` (default: its tracks).  With
    ``use_ground``, each footpoint goes through the latest observed plane of its region (the
    track's region, or the cell its flat-ground footpoint falls in for a box with region -1);
    without, through the flat ground z = 0.  The camera: the logged attitude, GPS and barometer.
    """
    up = np.array([0.0, 0.0, 1.0])
    planes: dict[int, tuple[Array, float]] = {}  # region -> (world normal, d: n·x = d)
    out = []
    for m in frames:
        if m.world_R_cam is None or m.baro_alt is None:
            out.append(FrameEstimate(m.frame, m.time, None, ()))
            continue
        c = np.array([*(m.gps_enu[:2] if m.gps_enu is not None else (0.0, 0.0)), m.baro_alt])
        R = m.world_R_cam
        for g in m.ground:
            n_w = R @ g.cam_n
            planes[g.region] = (n_w, float(n_w @ c - g.height))
        objs = []
        for o in boxes(m) if boxes is not None else m.tracks:
            p = _ray_hit(camera, R, c, o.uv, up, 0.0)
            if use_ground and np.all(np.isfinite(p)):
                region = o.region if o.region >= 0 else region_of_point(p[:2])
                if region in planes:
                    p = _ray_hit(camera, R, c, o.uv, *planes[region])
            rng = float(np.linalg.norm(p - c)) if np.all(np.isfinite(p)) else math.nan
            objs.append(
                ObjectState(o.id, o.category, p, None, np.full(3, math.nan), rng, o.ltwh, o.score)
            )
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, c
        out.append(FrameEstimate(m.frame, m.time, T, tuple(objs)))
    return out


def estimates_to_boxes(frames: Sequence[FrameEstimate]) -> Boxes:
    """Every object of every frame as boxes with their world positions."""
    rows = [(f.frame, o.id, *o.ltwh, o.score, *o.world_p) for f in frames for o in f.objects]
    a = np.array(rows, dtype=float).reshape(-1, 10)
    return Boxes.from_arrays(
        frame=a[:, 0], id=a[:, 1], ltwh=a[:, 2:6], score=a[:, 6], world=a[:, 7:10]
    )


def estimates_to_trajectory(frames: Sequence[FrameEstimate]) -> Trajectory:
    poses = [f for f in frames if f.world_T_cam is not None]
    return Trajectory.from_matrices(
        [f.time for f in poses],
        np.array([f.world_T_cam[:3, :3] for f in poses]).reshape(-1, 3, 3),
        np.array([f.world_T_cam[:3, 3] for f in poses]).reshape(-1, 3),
    )


def _detections_as_observations(
    camera: Camera, dets: Boxes
) -> Callable[[FrameMeasurements], tuple[TrackObservation, ...]]:
    by_frame = dets.by_frame()

    def boxes(m: FrameMeasurements) -> tuple[TrackObservation, ...]:
        b = by_frame.get(m.frame)
        if b is None or len(b) == 0:
            return ()
        uv = camera.undistort_points(b.bottom_centre)
        return tuple(
            TrackObservation(
                -(j + 1), Category.of(b.category[j]), uv[j], b.ltwh[j], float(b.score[j]), -1
            )
            for j in range(len(b))
        )

    return boxes


def flight_table(
    flight_dir: str | Path,
    run_dir: str | Path,
    config: PipelineConfig | None = None,
    ground: str = "frontend",
    seed: int = 0,
) -> dict[str, LocalizationResult]:
    """Every method of Table 2 on one simulated flight (with ``gt/``); ``run_dir`` is made."""
    from eyesky.pipeline import run_flight

    config = config or PipelineConfig()
    flight_dir = Path(flight_dir)
    run_dir = Path(run_dir)
    # The run records the measurements (tracks, VO, ground); the flat localiser is enough.
    flat = dataclasses.replace(config.localizer, method="flat")
    run_flight(flight_dir, run_dir, dataclasses.replace(config, localizer=flat))
    fl = load_flight(flight_dir)
    fps = fl.manifest.fps or 30.0
    meas = read_frame_measurements(run_dir / "measurements.jsonl")
    if ground == "oracle":
        from eyesky.sim.oracle import add_oracle_observations

        meas = add_oracle_observations(flight_dir, meas, np.random.default_rng(seed))
    elif ground != "frontend":
        raise ValueError(f"ground must be 'frontend' or 'oracle', not {ground!r}")
    gt = attach_world(
        read_ground_truth(flight_dir / "gt" / "gt.txt"),
        read_objects_3d(flight_dir / "gt" / "objects_3d.csv"),
    )
    gt_cam = read_tum(flight_dir / "gt" / "camera.tum")

    def score(frames: list[FrameEstimate]) -> LocalizationResult:
        return evaluate_localization(
            gt, estimates_to_boxes(frames), gt_cam, estimates_to_trajectory(frames), fps
        )

    dets = _detections_as_observations(fl.camera, fl.detections)
    rows = {
        "Det+Flat_Ground_Asmp": score(per_frame_localize(fl.camera, meas, dets, False)),
        "Det+Our_Ground_Est": score(per_frame_localize(fl.camera, meas, dets, True)),
        "Det+Trk+Our_Ground_Est": score(per_frame_localize(fl.camera, meas, None, True)),
    }
    est = Estimator(fl.camera, config.estimator, keep_history=False)
    online: list[FrameEstimate] = []
    for m in meas:
        online += est.add_frame(m)
    online += est.finish()
    rows["Joint online"] = score(online)
    rows["Joint offline"] = score(batch_estimate(fl.camera, meas, config.estimator))
    return rows


@dataclass(frozen=True)
class PooledErrors:
    """Errors of one method on one scene, pooled over seeds: per matched object-frame.

    ``ground_up_m``: the true ground height under each object [m] (level within
    ``level_tolerance_m`` of z = 0).
    """

    range_m: Array
    error_m: Array
    relative_error_m: Array
    coverage: float
    ground_up_m: Array
    level_tolerance_m: float = LEVEL_TOLERANCE_M

    def stats(self, relative: bool = False) -> tuple[ErrorStats, ...]:
        """Per range bin: overall, ≤10 m, ≤25 m, >25 m."""
        e = self.relative_error_m if relative else self.error_m
        ok = np.isfinite(e)
        r, e = self.range_m[ok], e[ok]
        masks = (np.ones(len(r), bool), r <= 10.0, (r > 10.0) & (r <= 25.0), r > 25.0)
        return tuple(ErrorStats.of(e[mk]) for mk in masks)

    def ground_stats(self, relative: bool = False) -> tuple[ErrorStats, ErrorStats]:
        """On level and on raised true ground."""
        e = self.relative_error_m if relative else self.error_m
        ok = np.isfinite(e)
        level = is_level(self.ground_up_m, self.level_tolerance_m)
        return ErrorStats.of(e[ok & level]), ErrorStats.of(e[ok & ~level])

    def columns(self, relative: bool = False) -> tuple[ErrorStats, ...]:
        """Every column of the table (:data:`COLUMNS`): the range bins, level, raised."""
        return (*self.stats(relative), *self.ground_stats(relative))


def pool(results: Sequence[LocalizationResult]) -> PooledErrors:
    est = sum(r.num_estimated[0] for r in results)
    gt = sum(r.num_gt[0] for r in results)
    tols = {r.level_tolerance_m for r in results}
    if len(tols) > 1:
        raise ValueError(f"results split level ground at different tolerances: {sorted(tols)}")
    return PooledErrors(
        np.concatenate([r.range_m for r in results]),
        np.concatenate([r.error_m for r in results]),
        np.concatenate([r.relative_error_m for r in results]),
        est / gt if gt else math.nan,
        np.concatenate([r.ground_up_m for r in results]),
        tols.pop() if tols else LEVEL_TOLERANCE_M,
    )


@dataclass(frozen=True)
class Table2:
    """Per scene: method -> pooled errors; ``seeds`` and ``ground`` say how it was made."""

    scenes: dict[str, dict[str, PooledErrors]]
    seeds: tuple[int, ...]
    ground: str

    def to_markdown(self) -> str:
        lines = [
            f"# Table 2 on simulated flights (seeds {', '.join(map(str, self.seeds))}; "
            f"ground and VO: {self.ground})",
            "",
            "3D error [m], mean (std), by true camera–object range; bins disjoint as in the "
            "paper's columns: (0, 10], (10, 25], (25, ∞) m. Then by the true ground under the "
            f"object: level (within {LEVEL_TOLERANCE_M:g} m of the take-off ground, z = 0) and "
            "raised (farther off it).",
        ]
        rule = "|---" * (len(COLUMNS) + 1) + "|"
        for scene, rows in self.scenes.items():
            for relative in (False, True):
                what = "relative to the camera" if relative else "absolute"
                lines += ["", f"## {scene}: {what}", ""]
                lines.append("| method | " + " | ".join(COLUMNS) + " | coverage |")
                lines.append(rule + "---|")
                for name, pe in rows.items():
                    cells = [s.cell() for s in pe.columns(relative)]
                    lines.append(
                        f"| {name} | " + " | ".join(cells) + f" | {100 * pe.coverage:.1f} % |"
                    )
            lines += [
                "",
                f"## {scene}: ratios of the mean error (absolute; targets in brackets)",
                "",
            ]
            lines.append("| ratio | " + " | ".join(COLUMNS) + " |")
            lines.append(rule)
            for num, den, target in (
                ("Joint online", "Det+Trk+Our_Ground_Est", "≤ 0.60"),
                ("Joint online", "Det+Flat_Ground_Asmp", "≤ 0.30"),
                ("Joint offline", "Joint online", "≤ 1.00"),
            ):
                a, b = rows[num].columns(), rows[den].columns()
                cells = [
                    f"{x.mean / y.mean:.2f}" if x.count and y.count else "–"
                    for x, y in zip(a, b, strict=True)
                ]
                lines.append(f"| {num} / {den} ({target}) | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def plot(self, path: str | Path) -> Path:
        """Error against true range per method, one panel per scene (matplotlib, PNG)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        n = len(self.scenes)
        fig, axes = plt.subplots(1, n, figsize=(5.0 * n, 4.0), squeeze=False)
        for ax, (scene, rows) in zip(axes[0], self.scenes.items(), strict=True):
            for name, pe in rows.items():
                ok = np.isfinite(pe.error_m)
                r, e = pe.range_m[ok], pe.error_m[ok]
                if len(r) == 0:
                    continue
                edges = np.linspace(r.min(), r.max() + 1e-9, 9)
                idx = np.digitize(r, edges) - 1
                centres, means = [], []
                for b in range(len(edges) - 1):
                    sel = idx == b
                    if sel.sum() >= 5:
                        centres.append(0.5 * (edges[b] + edges[b + 1]))
                        means.append(float(np.mean(e[sel])))
                ax.plot(centres, means, marker="o", label=name)
            ax.set_title(scene)
            ax.set_xlabel("true range [m]")
            ax.set_ylabel("mean 3D error [m]")
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def run_table2(
    scenes: Sequence[str],
    seeds: Sequence[int],
    frames: int,
    work: str | Path,
    config: PipelineConfig | None = None,
    ground: str = "frontend",
    progress: Callable[[str], None] | None = None,
) -> Table2:
    """Simulate (once, kept in ``work``), run and score every scene × seed; pool per scene."""
    from eyesky.sim import simulate_flight

    work = Path(work)
    out: dict[str, dict[str, PooledErrors]] = {}
    for scene in scenes:
        per_method: dict[str, list[LocalizationResult]] = {m: [] for m in METHODS}
        for seed in seeds:
            flight = work / f"{scene}-{seed}-{frames}" / "flight"
            if not (flight / "flight.yaml").exists():
                if progress:
                    progress(f"simulating {scene} seed {seed} ({frames} frames)")
                simulate_flight(flight, scene=scene, seed=seed, frames=frames)
            if progress:
                progress(f"running {scene} seed {seed}")
            rows = flight_table(flight, flight.parent / "run", config, ground, seed)
            for m in METHODS:
                per_method[m].append(rows[m])
        out[scene] = {m: pool(rs) for m, rs in per_method.items()}
    return Table2(out, tuple(seeds), ground)
