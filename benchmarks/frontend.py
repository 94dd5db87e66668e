"""The VO and ground-plane frontend on simulated flights, against a frame-to-frame baseline.

    .venv/bin/python -m benchmarks.frontend [--scenes grass basketball campus] [--frames 150]
                                            [--seed 0] [--work DIR]

Per scene (simulated into ``WORK/<scene>-<seed>/flight`` unless already there):

- **VO** (:class:`eyesky.frontend.vo.VisualOdometry`, attitude + barometer) and the
  **baseline**: ``cv2.findEssentialMat`` + ``recoverPose`` between consecutive frames (LK
  tracks), each step's scale from the barometer the same way the VO initialises (camera height
  above the densest ground height of the triangulated points), orientation from the first
  attitude.  Both are anchored at the first true camera position (a stand-in for GPS at
  home) and scored with evo without alignment (:func:`eyesky.evaluation.trajectory`):
  translation ATE rmse as % of the distance flown, rotation rmse [deg] (this includes the
  simulated compass's 1–3° yaw bias, which fixes the VO's world yaw), and RPE per frame
  (the VO's own drift).  ``cover``: frames with a pose.  ``VO ATE se3``: after an SE(3)
  alignment, a diagnostic only (what the VO's drift costs without the compass bias).
- **Speed**: VO frames per CPU-second on one thread at the flight's resolution (960×540),
  and its ratio to real time (30 fps); frame decoding excluded.
- **Ground** (:class:`eyesky.frontend.ground.GroundEstimator`) under the ground-truth boxes,
  with the VO's poses and with the true poses: the error of each plane observation's normal
  [deg] and of the camera's height above it [m] against the least-squares plane of the true
  terrain over the region's cell (the oracle's plane), median and p90; its CPU ms per frame.
  Then the same with the semi-dense depth over the image on (``frontend.ground.semidense``),
  its CPU ms per frame against the per-box MVS's measured in the same run.

Targets (issue 4): ATE ≤ 1 % of distance, rotation ≤ 0.5°, normal ≤ 1.5°, height ≤ 0.2 m,
VO ≥ 30 fps.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core (before numpy loads BLAS)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from eyesky.evaluation.trajectory import relative_pose_error, trajectory_error  # noqa: E402
from eyesky.frames import make_T  # noqa: E402
from eyesky.frontend._flight import FlightFrames, flight_frames  # noqa: E402
from eyesky.frontend._geometry import inv_T  # noqa: E402
from eyesky.frontend.config import GroundConfig, SemiDenseConfig  # noqa: E402
from eyesky.frontend.ground import GroundEstimator  # noqa: E402
from eyesky.frontend.vo import VisualOdometry, _ground_height, to_gray  # noqa: E402
from eyesky.io.detections import read_ground_truth  # noqa: E402
from eyesky.io.video import open_frames  # noqa: E402
from eyesky.records import Boxes, Trajectory  # noqa: E402
from eyesky.sim import simulate_flight  # noqa: E402
from eyesky.sim.oracle import cell_of, cell_plane  # noqa: E402
from eyesky.sim.terrain import Terrain  # noqa: E402


@dataclass
class TrajScore:
    ate_pct: float
    ate_se3_pct: float
    rot_deg: float
    rpe_mm: float
    rpe_deg: float
    cover: float


def baseline_essential(ff: FlightFrames, images: list[np.ndarray]) -> list[np.ndarray | None]:
    """Frame-to-frame essential-matrix VO with barometric scale; world_T_cam per frame."""
    cam = ff.flight.camera
    K = cam.K
    out: list[np.ndarray | None] = [None] * len(images)
    T = make_T(ff.world_R_cam[0], [0.0, 0.0, ff.baro_alt[0]])
    out[0] = T
    prev = to_gray(images[0])
    uv = cv2.goodFeaturesToTrack(prev, 600, 0.01, 10).reshape(-1, 2)
    scale = None
    for k in range(1, len(images)):
        cur = to_gray(images[k])
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, uv.astype(np.float32), None)
        ok = st.ravel() == 1
        p0, p1 = uv[ok].astype(float), nxt.reshape(-1, 2)[ok].astype(float)
        step = None
        if len(p0) >= 30:
            E, m = cv2.findEssentialMat(p0, p1, K, cv2.RANSAC, 0.999, 1.0)
            if E is not None and E.shape == (3, 3):
                _, R, t, m = cv2.recoverPose(E, p0, p1, K, mask=m)
                inl = m.ravel() > 0
                X = cv2.triangulatePoints(K @ np.eye(3, 4), K @ np.c_[R, t], p0[inl].T, p1[inl].T)
                X = (X[:3] / X[3]).T
                up = T[:3, :3].T @ np.array([0.0, 0.0, 1.0])
                hs = -(X[X[:, 2] > 0] @ up)
                h = _ground_height(hs, 0.01)
                if h is None and np.sum(hs > 0) >= 10:  # too few for a mode: the median
                    h = float(np.median(hs[hs > 0]))
                if h is not None and math.isfinite(ff.baro_alt[k]) and inl.sum() >= 30:
                    scale = ff.baro_alt[k - 1] / h
                if scale is not None:  # else the last step's scale (tiny parallax)
                    step = inv_T(make_T(R, t.ravel() * scale))  # prev_T_cur
        if step is not None and np.all(np.isfinite(step)):
            T = T @ step
            out[k] = T
        else:
            out[k] = None
            T = out[k - 1] if out[k - 1] is not None else T
        prev = cur
        uv = p1 if len(p1) >= 300 else cv2.goodFeaturesToTrack(cur, 600, 0.01, 10).reshape(-1, 2)
    return out


def score(ff: FlightFrames, poses: list[np.ndarray | None]) -> TrajScore:
    gt = ff.gt_world_T_cam
    idx = [k for k, p in enumerate(poses) if p is not None]
    if len(idx) < 3:
        return TrajScore(math.nan, math.nan, math.nan, math.nan, math.nan, len(idx) / len(poses))
    est = np.array([poses[k] for k in idx])
    est[:, :3, 3] += gt[idx[0]][:3, 3] - est[0][:3, 3]  # anchored at home (GPS stand-in)
    t = ff.times[idx]
    g = Trajectory.from_matrices(t, gt[idx][:, :3, :3], gt[idx][:, :3, 3])
    e = Trajectory.from_matrices(t, est[:, :3, :3], est[:, :3, 3])
    ape = trajectory_error(g, e, align="none")
    ape_se3 = trajectory_error(g, e, align="se3")
    rpe = relative_pose_error(g, e, 1, "frames")
    dist = float(np.sum(np.linalg.norm(np.diff(gt[idx][:, :3, 3], axis=0), axis=1)))
    return TrajScore(
        100.0 * ape.rmse / max(dist, 1e-9),
        100.0 * ape_se3.rmse / max(dist, 1e-9),
        ape.rot_rmse_deg,
        1000.0 * rpe.rmse,
        rpe.rot_rmse_deg,
        len(idx) / len(poses),
    )


def ground_errors(
    ff: FlightFrames,
    images: list[np.ndarray],
    poses: list[np.ndarray | None],
    gt_boxes: dict[int, Boxes],
    terrain: Terrain,
    config: GroundConfig | None = None,
) -> tuple[list[float], list[float], float]:
    cam = ff.flight.camera
    ge = GroundEstimator(cam, config)
    en, eh = [], []
    planes: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    tic = time.process_time()
    for k, img in enumerate(images):
        obs, _ = ge.observe(img, poses[k], gt_boxes.get(k + 1, Boxes.empty()))
        T = ff.gt_world_T_cam[k]
        for g in obs:
            cell = cell_of(g.region)
            if cell not in planes:
                planes[cell] = cell_plane(terrain, *cell, ge.config.cell_m)
            n_w, p0 = planes[cell]
            cam_n = T[:3, :3].T @ n_w
            en.append(math.degrees(math.acos(min(1.0, float(cam_n @ g.cam_n)))))
            eh.append(abs(g.height - float(n_w @ (T[:3, 3] - p0))))
    return en, eh, 1000.0 * (time.process_time() - tic) / len(images)


def run_scene(scene: str, seed: int, n_frames: int, work: Path) -> dict:
    flight = work / f"{scene}-{seed}" / "flight"
    if not (flight / "frames").is_dir() or len(list((flight / "frames").glob("*.jpg"))) < n_frames:
        simulate_flight(flight, scene=scene, seed=seed, frames=n_frames)
    ff = flight_frames(flight, n_frames)
    frames = open_frames(flight / "frames", fps=30.0)
    images = [frames.read(k + 1) for k in range(len(ff.times))]
    cv2.setNumThreads(1)
    vo = VisualOdometry(ff.flight.camera)
    tic = time.process_time()
    outs = [
        vo.track(images[k], ff.times[k], ff.world_R_cam[k], float(ff.baro_alt[k]))
        for k in range(len(images))
    ]
    vo_cpu = time.process_time() - tic
    vo_poses = [o.world_T_cam for o in outs]
    base = baseline_essential(ff, images)
    s_vo, s_base = score(ff, vo_poses), score(ff, base)
    # Ground with the VO's poses (anchored as scored) and with the true poses.
    idx = [k for k, p in enumerate(vo_poses) if p is not None]
    anchored: list[np.ndarray | None] = [None] * len(images)
    if idx:
        off = ff.gt_world_T_cam[idx[0]][:3, 3] - vo_poses[idx[0]][:3, 3]
        for k in idx:
            anchored[k] = vo_poses[k].copy()
            anchored[k][:3, 3] += off
    gt_boxes = read_ground_truth(flight / "gt" / "gt.txt").by_frame()
    terrain = Terrain.from_dict(json.loads((flight / "gt" / "scene.json").read_text())["terrain"])
    en_vo, eh_vo, ms_vo = ground_errors(ff, images, anchored, gt_boxes, terrain)
    en_gt, eh_gt, _ = ground_errors(ff, images, list(ff.gt_world_T_cam), gt_boxes, terrain)
    # The same with the semi-dense depth over the image on (issue 11), in the same run.
    sd_cfg = GroundConfig(semidense=SemiDenseConfig(enabled=True))
    en_sd, eh_sd, ms_sd = ground_errors(ff, images, anchored, gt_boxes, terrain, sd_cfg)
    return {
        "scene": scene,
        "vo": s_vo,
        "base": s_base,
        "fps": len(images) / vo_cpu,
        "lost": sum(o.status == "lost" for o in outs),
        "ground_vo": (en_vo, eh_vo),
        "ground_gt": (en_gt, eh_gt),
        "ground_ms": ms_vo,
        "ground_sd": (en_sd, eh_sd),
        "ground_sd_ms": ms_sd,
    }


def _mp(x: list[float]) -> str:
    return "—" if not x else f"{np.median(x):.2f}/{np.percentile(x, 90):.2f} (n={len(x)})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks.frontend", description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", nargs="+", default=["grass", "basketball", "campus"])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", type=Path, default=None)
    args = ap.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="eyesky-frontend-"))
    rows = [run_scene(s, args.seed, args.frames, work) for s in args.scenes]
    print(f"\n### Frontend on simulated flights ({args.frames} frames, seed {args.seed})\n")
    print(
        "| scene | VO ATE %dist | base ATE %dist | VO / base ATE se3 %dist | VO rot° | base rot° "
        "| VO RPE mm/° per frame | base RPE mm/° | cover VO/base | lost | VO fps (1 core) | ×RT |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        v, b = r["vo"], r["base"]
        print(
            f"| {r['scene']} | {v.ate_pct:.2f} | {b.ate_pct:.2f} | "
            f"{v.ate_se3_pct:.2f} / {b.ate_se3_pct:.2f} | {v.rot_deg:.2f} | {b.rot_deg:.2f} | "
            f"{v.rpe_mm:.1f}/{v.rpe_deg:.3f} | {b.rpe_mm:.1f}/{b.rpe_deg:.3f} | "
            f"{v.cover:.2f}/{b.cover:.2f} | {r['lost']} | {r['fps']:.0f} | {r['fps'] / 30:.1f} |"
        )
    print("| target | ≤ 1 | | | ≤ 0.5 | | | | | | ≥ 30 | ≥ 1 |\n")
    print(
        "| scene | normal err° med/p90 (VO poses) | height err m med/p90 (VO poses) "
        "| normal° (true poses) | height m (true poses) | ground ms/frame |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        (nv, hv), (ng, hg) = r["ground_vo"], r["ground_gt"]
        print(
            f"| {r['scene']} | {_mp(nv)} | {_mp(hv)} | {_mp(ng)} | {_mp(hg)} | "
            f"{r['ground_ms']:.0f} |"
        )
    print("| target | ≤ 1.5 | ≤ 0.2 | ≤ 1.5 | ≤ 0.2 | |\n")
    print(
        "| scene | semi-dense on: normal° (VO poses) | height m (VO poses) | ground ms/frame "
        "| per-box ms/frame | ratio |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        nv, hv = r["ground_sd"]
        ratio = r["ground_sd_ms"] / max(r["ground_ms"], 1e-9)
        print(
            f"| {r['scene']} | {_mp(nv)} | {_mp(hv)} | {r['ground_sd_ms']:.0f} | "
            f"{r['ground_ms']:.0f} | {ratio:.2f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
