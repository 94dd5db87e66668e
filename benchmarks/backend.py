"""The joint estimator against the paper's per-frame pipeline, on simulated flights.

    .venv/bin/python -m benchmarks.backend [--scenes campus grass basketball] [--seeds 0 1]
                                           [--frames 300] [--work DIR]
                                           [--ablation yaw|model|smoother|default|noise]
                                           [--no-crb] [--no-offline] [--no-covariances]

Per scene and seed: simulate; run the flat-ground pipeline on the TNT tracks (``Det+Trk+Flat``,
which also records the measurements; not the paper's ``Det+Flat_Ground_Asmp``, which is on raw
detections: that row is in ``eyesky bench localization``); add the oracle frontend's VO and
ground-plane observations (:mod:`eyesky.sim.oracle`, known noise); then, on the same tracks:

- ``Det+Trk+Our_Ground_Est``: each footpoint back-projected, frame by frame, through the
  (noisy) observed plane of the ground cell it stands in, with the telemetry camera pose;
- ``Joint online``: :class:`eyesky.backend.estimator.Estimator` (iSAM2 fixed-lag);
- ``Joint offline``: :func:`eyesky.backend.estimator.batch_estimate` (LM, whole flight).

Prints the Table-2 errors per range bin, each with its coverage (the share of the bin's
ground-truth object-frames that got a finite estimate: an error is only comparable between
rows at similar coverage), the ratio of the joint estimates to
``Det+Trk+Our_Ground_Est`` (target ≤ 0.6 in every bin), and the online update time per frame
(median, p99; target 10 / 50 ms) against one batch solve of the same flight.

``--ablation yaw``: the joint rows twice in the same run, on the same measurements: ``old``
(``yaw_bias`` and ``gps_velocity`` off: a zero-mean heading prior per keyframe) and ``new``
(both on), with each one's camera heading error, its yaw-bias error after 10 s of flight
(against ``gt/scene.json``'s ``telemetry_truth.yaw_bias_rad``) and its update time; a table
pooled over every scene and seed ends the report.  ``--ablation model``: the same for the
object coupling and the GPS offset state (``old``: objects coupled to the camera and ground,
GPS white; ``new``: the defaults), with the update times of both (the speed target).
``--ablation smoother``: one-way objects as states in the iSAM2 window (``old``) against the
per-track smoother outside it (``new``, :mod:`eyesky.backend.objects`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
import time
from pathlib import Path

import gtsam
import numpy as np

from eyesky.backend.estimator import (
    Estimator,
    batch_estimate,
    batch_graph,
)
from eyesky.backend.keys import C, G, P, Q, V, X
from eyesky.config import EstimatorConfig, FrontendConfig, PipelineConfig
from eyesky.evaluation.localization import LocalizationResult, evaluate_localization
from eyesky.evaluation.table2 import (
    estimates_to_boxes,
    estimates_to_trajectory,
    per_frame_localize,
)
from eyesky.factors import compass_frame
from eyesky.factors.ground_frame import plane_measurement
from eyesky.io.detections import read_ground_truth, read_tracks
from eyesky.io.flight import load_flight
from eyesky.io.outputs import attach_world, read_frame_measurements, read_objects_3d, read_tum
from eyesky.pipeline import run_flight
from eyesky.records import Boxes, FrameEstimate, Trajectory
from eyesky.sim import simulate_flight
from eyesky.sim.oracle import add_oracle_observations, cell_of, cell_plane, match_to_truth
from eyesky.sim.terrain import Terrain

BINS = ("overall", "near", "mid", "far")


def crb_ratios(
    camera, meas, cfg: EstimatorConfig, flight: Path, online, offline, gt: Boxes, fps: float
) -> tuple[float, float, int]:
    """RMSE / Cramér–Rao bound of the object positions, online and offline.

    The bound: the marginal covariance of the batch problem (same measurements, same noise
    models) linearised at the truth — true cameras, object points and velocities (each state
    matched to its ground-truth box by IoU), true cell planes; the barometer bias, which the
    simulator does not record, at its batch estimate.  Only states matched to the truth count.
    """
    import json

    bg = batch_graph(camera, meas, cfg)
    est = gtsam.LevenbergMarquardtOptimizer(bg.graph, bg.initial).optimize()
    truth = gtsam.Values(est)
    cams = read_tum(flight / "gt" / "camera.tum")
    for m in meas:
        if not truth.exists(X(m.frame)):  # not a keyframe
            continue
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = cams.world_R_cam[m.frame - 1], cams.world_p_cam[m.frame - 1]
        truth.update(X(m.frame), gtsam.Pose3(T))
    scene = json.loads((flight / "gt" / "scene.json").read_text())
    if truth.exists(C()):  # the compass frame at the true yaw bias
        truth.update(C(), compass_frame(scene["telemetry_truth"]["yaw_bias_rad"]))
    terrain = Terrain.from_dict(scene["terrain"])
    for r in bg.regions:
        if r == 0:
            continue
        n, p0 = cell_plane(terrain, *cell_of(r), 12.0)
        W = est.atPose3(G(r))
        Z = plane_measurement(n, float(-(n @ p0)), W)  # the true plane, the estimate's gauge
        truth.update(G(r), Z)
    by_frame = gt.by_frame()
    pos = {(int(f), int(i)): w for f, i, w in zip(gt.frame, gt.id, gt.world, strict=True)}
    on = {(f.frame, o.id): o.world_p for f in online for o in f.objects}
    off = {(f.frame, o.id): o.world_p for f in offline for o in f.objects}
    region = {(m.frame, o.id): o.region for m in meas for o in m.tracks}
    box = {(m.frame, o.id): o.ltwh for m in meas for o in m.tracks}
    matched = []
    for (frame, tid), n in bg.state_of.items():
        g = by_frame.get(frame)
        j = match_to_truth(box[(frame, tid)], g)
        if j is None:
            continue
        gid = int(g.id[j])
        p = g.world[j]
        nxt, prv = pos.get((frame + 1, gid)), pos.get((frame - 1, gid))
        v = (
            ((nxt if nxt is not None else p) - (prv if prv is not None else p))
            * fps
            / ((nxt is not None) + (prv is not None) or 1)
        )
        truth.update(P(n), p)
        truth.update(V(n), v)
        truth.update(Q(n), truth.atPose3(G(region[(frame, tid)])).transformTo(p))
        matched.append(((frame, tid), n, p))
    marg = gtsam.Marginals(bg.graph, truth)
    bound2 = np.array([np.trace(marg.marginalCovariance(P(n))) for _, n, _ in matched])
    e_on = np.array([np.sum((on[k] - p) ** 2) for k, _, p in matched if k in on])
    e_off = np.array([np.sum((off[k] - p) ** 2) for k, _, p in matched if k in off])
    b = math.sqrt(float(np.mean(bound2)))
    return (
        math.sqrt(float(np.nanmean(e_on))) / b,
        math.sqrt(float(np.nanmean(e_off))) / b,
        len(matched),
    )


def _cells(r: LocalizationResult, relative: bool = False) -> list[str]:
    """Per bin: ``mean (std) [coverage %]``."""
    e = r.relative if relative else r.absolute
    return [
        "–" if not b.count else f"{b.mean:.2f} ({b.std:.2f}) [{100.0 * c:.0f} %]"
        for b, c in zip((e.overall, e.near, e.mid, e.far), r.coverage, strict=True)
    ]


def cover95(frames: list[FrameEstimate], r: LocalizationResult, gt: Boxes) -> float:
    """The share of matched estimates with a covariance whose true (east, north) lies inside
    their 95 % horizontal ellipse (full 2x2 covariance; χ²₂(0.95) = 5.991).  ``r`` scored
    ``estimates_to_boxes(frames)``, whose rows are the frames' objects in order."""
    covs = [o.covariance for f in frames for o in f.objects]
    est = np.array([o.world_p for f in frames for o in f.objects]).reshape(-1, 3)
    inside = n = 0
    for g, p in zip(r.gt_index, r.pred_index, strict=True):
        c = covs[p]
        if c is None or not np.all(np.isfinite(est[p])):
            continue
        d = est[p, :2] - gt.world[g, :2]
        n += 1
        inside += float(d @ np.linalg.solve(c[:2, :2], d)) <= 5.991464547107979
    return inside / n if n else math.nan


ABLATIONS = {
    "yaw": {
        "old": {"yaw_bias": False, "gps_velocity": False},
        "new": {"yaw_bias": True, "gps_velocity": True},
    },
    # This stop's estimator model against the one before it, in the same run.
    "model": {
        "old": {"object_coupling": "joint", "gps_bias": False},
        "new": {},
    },
    # The defaults alone, with the same per-variant table (coverage, yaw bias, timing).
    "default": {"default": {}},
    # The defaults against the GPS offset's sigma set to the simulator's own (1.2 m east/north,
    # 2 m up; the default 2.5 / 5 m is a consumer receiver's): is the model consistent when
    # its noise is the truth's?  (A check of the model, not a default.)
    "noise": {
        "default": {},
        "sim_gps_sigma": {"gps_sigma_horizontal": 1.2, "gps_sigma_vertical": 2.0},
    },
    # One-way objects as states in the iSAM2 window against the per-track smoother.
    "smoother": {
        "old": {"object_smoother": False},
        "new": {},
    },
}


def yaw_errors_deg(est: list[FrameEstimate], gt_cam: Trajectory) -> np.ndarray:
    """Per estimated frame, the camera's heading error [deg] about world up (signed)."""
    out = []
    for f in est:
        if f.world_T_cam is None or f.frame > len(gt_cam.t):
            continue
        R = f.world_T_cam[:3, :3] @ gt_cam.world_R_cam[f.frame - 1].T
        out.append(math.degrees(math.atan2(R[1, 0], R[0, 0])))
    return np.array(out)


def run_one(
    scene: str,
    seed: int,
    frames: int,
    work: Path,
    cfg: EstimatorConfig,
    variants: dict[str, dict[str, object]] | None = None,
    crb: bool = True,
    offline_too: bool = True,
) -> dict[str, object]:
    flight, run = work / f"{scene}-{seed}" / "flight", work / f"{scene}-{seed}" / "run"
    if not (flight / "flight.yaml").exists():
        simulate_flight(flight, scene=scene, seed=seed, frames=frames)
    # Det+Trk+Flat (TNT tracks, flat ground), and the tracks and telemetry the oracle adds to: the
    # flat-ground localiser, no image frontend (the oracle replaces VO and ground).
    base = PipelineConfig()
    run_flight(
        flight,
        run,
        dataclasses.replace(
            base,
            frontend=FrontendConfig(
                vo=dataclasses.replace(base.frontend.vo, enabled=False),
                ground=dataclasses.replace(base.frontend.ground, enabled=False),
            ),
            localizer=dataclasses.replace(base.localizer, method="flat"),
        ),
    )
    fl = load_flight(flight)
    gt = attach_world(
        read_ground_truth(flight / "gt" / "gt.txt"),
        read_objects_3d(flight / "gt" / "objects_3d.csv"),
    )
    gt_cam = read_tum(flight / "gt" / "camera.tum")
    fps = fl.manifest.fps or 30.0  # type: ignore[attr-defined]
    meas = read_frame_measurements(run / "measurements.jsonl")
    meas = add_oracle_observations(flight, meas, np.random.default_rng(seed))

    def score(pred: Boxes, cam: Trajectory) -> LocalizationResult:
        return evaluate_localization(gt, pred, gt_cam, cam, fps)

    rows: dict[str, LocalizationResult] = {
        "Det+Trk+Flat": score(read_tracks(run / "tracks.txt"), read_tum(run / "camera.tum"))
    }
    per_frame = per_frame_localize(fl.camera, meas)
    rows["Det+Trk+Our_Ground_Est"] = score(
        estimates_to_boxes(per_frame), estimates_to_trajectory(per_frame)
    )
    import json

    true_bias = json.loads((flight / "gt" / "scene.json").read_text())["telemetry_truth"][
        "yaw_bias_rad"
    ]
    ablation: dict[str, dict[str, float]] = {}
    for name, overrides in (variants or {"": {}}).items():
        vcfg = dataclasses.replace(cfg, **overrides)  # type: ignore[arg-type]
        tag = f" ({name})" if name else ""
        est = Estimator(fl.camera, vcfg)
        online: list[FrameEstimate] = []
        for m in meas:
            online += est.add_frame(m)
        online += est.finish()
        rows[f"Joint online{tag}"] = on = score(
            estimates_to_boxes(online), estimates_to_trajectory(online)
        )
        batch_s = math.nan
        offline: list[FrameEstimate] = []
        if offline_too:
            tic = time.perf_counter()
            offline = batch_estimate(fl.camera, meas, vcfg)
            batch_s = time.perf_counter() - tic
            rows[f"Joint offline{tag}"] = score(
                estimates_to_boxes(offline), estimates_to_trajectory(offline)
            )
        upd = np.array(est.stats.update_s) * 1e3
        per_frame = np.array(est.stats.frame_s) * 1e3
        bt, bv = np.asarray(est.stats.yaw_bias_t), np.asarray(est.stats.yaw_bias)
        at10 = bv[np.searchsorted(bt, min(10.0, bt[-1]))] if len(bt) else math.nan
        ablation[name] = {
            "cover95": cover95(online, on, gt),
            "off_cover95": cover95(offline, rows[f"Joint offline{tag}"], gt)
            if offline
            else math.nan,
            "rel": on.relative.overall.mean,
            "abs": on.absolute.overall.mean,
            "off_rel": rows[f"Joint offline{tag}"].relative.overall.mean if offline else math.nan,
            "off_abs": rows[f"Joint offline{tag}"].absolute.overall.mean if offline else math.nan,
            "yaw": float(np.mean(np.abs(yaw_errors_deg(online, gt_cam)))),
            "yaw_off": float(np.mean(np.abs(yaw_errors_deg(offline, gt_cam))))
            if offline
            else math.nan,
            "bias_err_10s": abs(math.degrees(at10 - true_bias)) if len(bt) else math.nan,
            "bias_err_end": abs(math.degrees(bv[-1] - true_bias)) if len(bt) else math.nan,
            "median_ms": float(np.median(upd)),
            "p99_ms": float(np.percentile(upd, 99)),
        }
    tel_yaw = float(np.mean(np.abs(yaw_errors_deg(per_frame_localize(fl.camera, meas), gt_cam))))
    crb_on, crb_off, n_crb = (
        crb_ratios(fl.camera, meas, vcfg, flight, online, offline, gt, fps)
        if crb and offline
        else (math.nan, math.nan, 0)
    )
    return {
        "ablation": ablation,
        "telemetry_yaw": tel_yaw,
        "true_bias_deg": math.degrees(true_bias),
        "rows": rows,
        "median_ms": float(np.median(upd)),
        "p99_ms": float(np.percentile(upd, 99)),
        "frame_mean_ms": float(np.mean(per_frame)),
        "frame_p99_ms": float(np.percentile(per_frame, 99)),
        "batch_s": batch_s,
        "frames": len(meas),
        "recoveries": est.stats.recoveries,
        "crb": (crb_on, crb_off, n_crb),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.backend")
    ap.add_argument("--scenes", nargs="+", default=["campus", "grass", "basketball"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument(
        "--work", default=None, help="folder for flights and runs (default: a temp dir)"
    )
    ap.add_argument("--ablation", choices=sorted(ABLATIONS), default=None)
    ap.add_argument("--no-crb", action="store_true", help="skip the Cramér–Rao bound")
    ap.add_argument("--no-offline", action="store_true", help="skip the batch solve")
    ap.add_argument(
        "--no-covariances",
        action="store_true",
        help="estimate without marginal covariances (faster; no ellipse coverage)",
    )
    args = ap.parse_args(argv)
    variants = ABLATIONS[args.ablation] if args.ablation else None
    pooled: dict[tuple[str, str], list[dict[str, float]]] = {}
    work = Path(args.work or tempfile.mkdtemp(prefix="eyesky-bench-"))
    # Covariances on, as eyesky run has them (the speed target counts them).
    cfg = dataclasses.replace(EstimatorConfig(), covariances=not args.no_covariances)
    print(f"# backend benchmark ({work})\n")
    for scene in args.scenes:
        for seed in args.seeds:
            r = run_one(
                scene, seed, args.frames, work, cfg, variants, not args.no_crb, not args.no_offline
            )
            rows: dict[str, LocalizationResult] = r["rows"]  # type: ignore[assignment]
            print(f"## {scene}, seed {seed}: 3D error [m], mean (std) [coverage], by true range\n")
            print("| method | overall | ≤10 m | 10–25 m | >25 m |\n|---|---|---|---|---|")
            for name, res in rows.items():
                print(f"| {name} | " + " | ".join(_cells(res)) + " |")
            print(
                "\nThe same, relative to the camera (|(obj − cam)_est − (obj − cam)_true|: "
                "the camera's own GPS error taken out):\n"
            )
            print("| method | overall | ≤10 m | 10–25 m | >25 m |\n|---|---|---|---|---|")
            for name, res in rows.items():
                print(f"| {name} | " + " | ".join(_cells(res, relative=True)) + " |")
            base = rows["Det+Trk+Our_Ground_Est"].absolute
            for name in [n for n in rows if n.startswith("Joint")]:
                j = rows[name].absolute
                ratios = [
                    f"{getattr(j, b).mean / getattr(base, b).mean:.2f}"
                    if getattr(base, b).count
                    else "–"
                    for b in BINS
                ]
                print(
                    f"| {name} / Det+Trk+Our_Ground_Est (absolute) | " + " | ".join(ratios) + " |"
                )
            per_frame_batch = 1e3 * float(r["batch_s"]) / int(r["frames"])  # type: ignore[arg-type]
            crb_on, crb_off, n_crb = r["crb"]  # type: ignore[misc]
            print(
                f"\nRMSE / Cramér–Rao bound over {n_crb} matched object states: online "
                f"{crb_on:.2f} (target ≤ 1.3), offline {crb_off:.2f} (target ≤ 1.1)"
            )
            med, p99 = float(r["median_ms"]), float(r["p99_ms"])  # type: ignore[arg-type]
            fmean, fp99 = float(r["frame_mean_ms"]), float(r["frame_p99_ms"])  # type: ignore[arg-type]
            print(
                f"\nonline: keyframe update median {med:.1f} ms, p99 {p99:.1f} ms; per video "
                f"frame mean {fmean:.1f} ms, p99 {fp99:.1f} ms (targets: median 10, p99 50 ms "
                f"per frame); batch LM over the whole flight {r['batch_s']:.1f} s "
                f"= {per_frame_batch:.1f} ms per frame (online mean per frame / batch per frame: "
                f"{fmean / per_frame_batch:.2f}); solver recoveries: {r['recoveries']}\n"
            )
            if variants:
                print(
                    f"camera heading error: telemetry {r['telemetry_yaw']:.2f}°; true yaw bias "
                    f"{r['true_bias_deg']:+.2f}°\n"
                )
                print(_ABLATION_HEADER)
                for name, a in r["ablation"].items():  # type: ignore[attr-defined]
                    print(_ablation_row(name, a))
                    pooled.setdefault((scene, name), []).append(a)
                    pooled.setdefault(("all", name), []).append(a)
                print()
    if variants:
        print("## pooled over seeds (mean; bias error also max)\n")
        print(
            _ABLATION_HEADER.replace("| variant |", "| scene | variant |").replace(
                "|---|", "|---|---|", 1
            )
        )
        for (scene, name), runs in pooled.items():
            mean = {k: float(np.nanmean([a[k] for a in runs])) for k in runs[0]}
            worst = max(a["bias_err_10s"] for a in runs)
            print(f"| {scene} ({len(runs)}) " + _ablation_row(name, mean, worst))


_ABLATION_HEADER = (
    "| variant | online rel [m] | online abs [m] | offline rel [m] | offline abs [m] | "
    "cam yaw err online [°] | offline [°] | |bias err| 10 s [°] | end [°] | "
    "update median / p99 [ms] | 95 % ellipse coverage online / offline |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|"
)


def _ablation_row(name: str, a: dict[str, float], worst: float | None = None) -> str:
    b10 = f"{a['bias_err_10s']:.2f}" + (f" (max {worst:.2f})" if worst is not None else "")
    return (
        f"| {name} | {a['rel']:.3f} | {a['abs']:.3f} | {a['off_rel']:.3f} | {a['off_abs']:.3f} | "
        f"{a['yaw']:.2f} | {a['yaw_off']:.2f} | {b10} | {a['bias_err_end']:.2f} | "
        f"{a['median_ms']:.1f} / {a['p99_ms']:.1f} | {a['cover95']:.2f} / {a['off_cover95']:.2f} |"
    )


if __name__ == "__main__":
    main()
