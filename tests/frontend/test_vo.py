"""Semi-direct VO: its parts on synthetic data with known answers, then real and simulated video.

Real data (``../shared/data``): the static EuRoC V1_01 segment (the MAV sits on the floor:
ground truth moves < 2 mm) and the Oxford ``graf`` pair with its ground-truth homography.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import gtsam
import numpy as np
import pytest

from eyesky.evaluation.trajectory import trajectory_error
from eyesky.frontend._depthfilter import Seeds, inverse_depth_tau2
from eyesky.frontend._flight import flight_frames
from eyesky.frontend._geometry import inv_T, rotation_angle_deg, se3_exp, transform
from eyesky.frontend.vo import (
    VisualOdometry,
    VoConfig,
    VoStatus,
    _pyramid,
    detect_features,
    match_sift,
    refine_matches,
    refine_pose,
    sparse_image_alignment,
)
from eyesky.io.video import open_frames
from eyesky.records import Camera, Trajectory
from eyesky.sim import simulate_flight

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
EUROC = DATA / "euroc_v101_micro_static" / "mav0" / "cam0"
OPENCV = DATA / "opencv_samples_debian"


def _apply_h(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    q = np.c_[uv, np.ones(len(uv))] @ H.T
    return q[:, :2] / q[:, 2:]


def _textured(rng: np.random.Generator, w: int = 640, h: int = 480) -> np.ndarray:
    """A real aerial photo (aero1) as texture, cropped to ``w × h``."""
    img = cv2.imread(str(OPENCV / "aero1.jpg"), cv2.IMREAD_GRAYSCALE)
    assert img is not None, OPENCV / "aero1.jpg"
    return np.ascontiguousarray(img[:h, :w])


# --- parts -------------------------------------------------------------------------------


def test_sparse_image_alignment_recovers_a_known_motion_over_a_plane(rng):
    """A real image warped by the homography of a known SE(3) motion over a plane at 10 m."""
    img = _textured(rng)
    cam = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)
    xi = np.array([0.004, -0.003, 0.002, 0.05, -0.03, 0.08])  # [rad; m]
    cur_T_ref = se3_exp(xi)
    R, t = cur_T_ref[:3, :3], cur_T_ref[:3, 3]
    H = cam.K @ (R + np.outer(t, [0.0, 0.0, 1.0]) / 10.0) @ np.linalg.inv(cam.K)
    cur = cv2.warpPerspective(img, H, (640, 480))
    uv = detect_features(img, 24, 12, 300)
    uv = uv[(uv[:, 0] > 60) & (uv[:, 0] < 580) & (uv[:, 1] > 60) & (uv[:, 1] < 420)]
    rays = cam.rays(uv)
    p = rays / rays[:, 2:] * 10.0
    T, mean_abs, n = sparse_image_alignment(
        _pyramid(img, 5), _pyramid(cur, 5), uv, p, np.eye(4), cam, VoConfig(align_min_level=0)
    )
    E = T @ inv_T(cur_T_ref)
    assert n > 50 and mean_abs < 3.0
    # measured: 0.009° and 1.7 mm
    assert np.degrees(np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(E[:3, :3])))) < 0.02
    assert np.linalg.norm(E[:3, 3]) < 0.004  # of an 0.1 m motion


def test_refine_pose_converges_and_its_covariance_matches_monte_carlo(rng):
    cam = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)
    world_p = np.c_[rng.uniform(-8, 8, (150, 2)), rng.uniform(8, 20, 150)]
    cam_T_world = se3_exp(np.array([0.02, -0.01, 0.03, 0.3, -0.2, 0.5]))
    uv_true = cam.project(transform(cam_T_world, world_p))
    start = se3_exp(np.array([0.01, 0.01, -0.01, 0.05, 0.05, -0.05])) @ cam_T_world
    errs = []
    for _ in range(40):
        uv = uv_true + rng.normal(0.0, 1.0, uv_true.shape)
        T, res, Hinv = refine_pose(world_p, uv, start, cam, iterations=10, huber_px=10.0)
        E = T @ inv_T(cam_T_world)
        errs.append(np.r_[gtsam.Rot3.Logmap(gtsam.Rot3(E[:3, :3])), E[:3, 3]])
    errs = np.array(errs)
    assert np.median(res) < 1.5
    # Exp(ξ)·T with ξ = [ω; v]: for small errors ξ ≈ [log R; t] of E.
    ratio = errs.std(axis=0) / np.sqrt(np.diag(Hinv))
    assert np.all((ratio > 0.6) & (ratio < 1.5)), ratio


def test_depth_filter_converges_through_outliers(rng):
    """Vogiatzis–Hernández update: 30 % uniform outliers, 60 measurements, 1/ρ = 12 m."""
    seeds = Seeds.new(np.full(20, 5.0), np.full(20, 1.0))
    rho_true = 1.0 / 12.0
    for _ in range(60):
        x = rho_true + rng.normal(0, 0.004, 20)
        out = rng.random(20) < 0.3
        x[out] = rng.uniform(0.0, 1.0, out.sum())
        seeds.update(x, np.full(20, 0.004**2))
    assert np.all(np.abs(1.0 / seeds.mu - 12.0) < 0.3)
    assert np.all(seeds.converged(200.0))
    assert np.all(seeds.inlier_ratio() > 0.5)


def test_tau_shrinks_with_baseline():
    f = np.array([[0.0, 0.0, 1.0]])
    small = inverse_depth_tau2(f, np.array([10.0]), np.array([0.1, 0, 0]), 0.002)
    large = inverse_depth_tau2(f, np.array([10.0]), np.array([1.0, 0, 0]), 0.002)
    assert large[0] < small[0] / 50


# --- real images -------------------------------------------------------------------------


def test_graf_homography_from_features_matches_the_ground_truth():
    """Oxford graf 1→3 (a ~40° viewpoint change) against H1to3p: SIFT + RANSAC + LK."""
    g1 = cv2.imread(str(OPENCV / "graf1.png"), cv2.IMREAD_GRAYSCALE)
    g3 = cv2.imread(str(OPENCV / "graf3.png"), cv2.IMREAD_GRAYSCALE)
    fs = cv2.FileStorage(str(OPENCV / "H1to3p.xml"), cv2.FILE_STORAGE_READ)
    H_gt = fs.getFirstTopLevelNode().mat()
    uv0, uv1 = match_sift(g1, g3)
    H, mask = cv2.findHomography(uv0, uv1, cv2.RANSAC, 2.0)
    inl = mask.ravel() > 0
    h, w = g1.shape
    xs, ys = np.meshgrid(np.linspace(0, w - 1, 12), np.linspace(0, h - 1, 12))
    grid = np.c_[xs.ravel(), ys.ravel()]
    err = np.linalg.norm(_apply_h(H, grid) - _apply_h(H_gt, grid), axis=1)
    assert inl.sum() >= 150
    assert err.mean() < 1.5 and err.max() < 5.0  # measured: 0.74 mean, 2.9 max [px]
    transfer = np.linalg.norm(_apply_h(H_gt, uv0[inl]) - uv1[inl], axis=1)
    assert np.median(transfer) < 1.0


def test_feature_alignment_recovers_a_known_homography_on_a_real_aerial_image(rng):
    """aero1 warped by a known homography (rotation, zoom, perspective): FAST + LK from a
    prediction 3 px off recover the true positions; the homography refit is within 0.6 px."""
    img = cv2.imread(str(OPENCV / "aero1.jpg"), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    c, s = np.cos(0.1), np.sin(0.1)
    H = np.array([[1.05 * c, -s, 20.0], [s, 1.05 * c, -15.0], [2e-5, -1e-5, 1.0]])
    warped = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_CUBIC)
    uv0 = detect_features(img, 24, 20, 400)
    uv_true = _apply_h(H, uv0)
    inside = np.all((uv_true > 20) & (uv_true < [w - 20, h - 20]), axis=1)
    uv0, uv_true = uv0[inside], uv_true[inside]
    guess = uv_true + rng.normal(0, 3.0, uv_true.shape)
    uv, ok = refine_matches(img, warped, uv0, guess)
    err = np.linalg.norm(uv - uv_true, axis=1)
    assert ok.mean() > 0.9 and np.median(err[ok]) < 0.35  # LK models no rotation: 0.25 px
    He, _ = cv2.findHomography(uv0[ok], uv[ok], cv2.RANSAC, 1.0)
    xs, ys = np.meshgrid(np.linspace(0, w - 1, 8), np.linspace(0, h - 1, 8))
    grid = np.c_[xs.ravel(), ys.ravel()]
    # measured: 0.45 px at worst (the image corners, extrapolated)
    assert np.linalg.norm(_apply_h(He, grid) - _apply_h(H, grid), axis=1).max() < 0.6


@pytest.fixture(scope="module")
def euroc() -> tuple[Camera, list[np.ndarray]]:
    files = sorted(EUROC.glob("data/*.png"))
    assert len(files) == 40, EUROC
    imgs = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
    # cam0/sensor.yaml: pinhole fu fv cu cv and radial-tangential distortion.
    cam = Camera(
        752, 480, 458.654, 457.296, 367.215, 248.375, (-0.28340811, 0.07395907, 0.00019359, 1.76e-5)
    )
    return cam, imgs


def test_euroc_static_vo_reports_no_motion(euroc):
    """The real MAV sits still for 40 frames: the tracker must not invent motion.

    Scale: the map is seeded at a constant 3 m depth (the V1 room's walls are 2-4 m away), a
    stand-in for the barometer; a static camera has no baseline to measure depth from.
    """
    cam, imgs = euroc
    vo = VisualOdometry(cam)
    first = vo.seed_map(imgs[0], 3.0)
    assert first.n_tracked > 100
    T = np.eye(4)
    for img in imgs[1:]:
        out = vo.track(img, 0.0)
        assert out.status == "ok" and out.relative is not None
        T = T @ out.relative.prev_T_cur
    assert np.linalg.norm(T[:3, 3]) < 0.01  # [m]
    assert rotation_angle_deg(T[:3, :3]) < 0.1
    assert np.allclose(out.world_T_cam, T, atol=1e-9)


def test_euroc_static_two_view_init_does_not_start_without_parallax(euroc):
    cam, imgs = euroc
    vo = VisualOdometry(cam)
    outs = [vo.track(img, 0.05 * k, baro_alt=1.0) for k, img in enumerate(imgs)]
    assert all(o.status == "init" and o.relative is None for o in outs)
    assert all(o.n_tracked > 100 for o in outs)  # the corners are tracked, just not moving


def test_two_view_init_does_not_start_on_a_pure_rotation(rng, monkeypatch):
    """A camera turning in place (a hovering drone yawing): every corner shifts, by up to 4x
    the init threshold, but the turn the attitude explains is taken off and no two-view
    start is tried on it (an essential matrix of a pure rotation is degenerate)."""
    img = _textured(rng)
    cam = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)
    world_R_cam0 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # level
    tried = []
    two_view = VisualOdometry._two_view
    monkeypatch.setattr(
        VisualOdometry, "_two_view", lambda self, *a: tried.append(1) or two_view(self, *a)
    )
    vo = VisualOdometry(cam)
    shifts = []
    for k in range(40):
        yaw = np.radians(0.25 * k)  # about the camera's y axis: the image pans
        cam_R_cam0 = np.array(
            [[np.cos(yaw), 0.0, -np.sin(yaw)], [0.0, 1.0, 0.0], [np.sin(yaw), 0.0, np.cos(yaw)]]
        )
        H = cam.K @ cam_R_cam0 @ np.linalg.inv(cam.K)
        frame = cv2.warpPerspective(img, H, (640, 480), borderMode=cv2.BORDER_REFLECT)
        out = vo.track(frame, k / 30.0, world_R_cam0 @ cam_R_cam0.T, baro_alt=10.0)
        assert out.status == "init" and out.relative is None, k
        shifts.append(
            np.degrees(
                np.arctan(np.linalg.norm(_apply_h(H, [[319.5, 239.5]]) - [319.5, 239.5]) / cam.fx)
            )
        )
    assert max(shifts) > 4 * VoConfig().init_min_parallax_deg
    assert tried == []


# --- failure handling ----------------------------------------------------------------------


def test_blank_and_noise_frames_are_lost_not_raised(euroc, rng):
    cam, imgs = euroc
    vo = VisualOdometry(cam)
    vo.seed_map(imgs[0], 3.0)
    assert vo.track(imgs[1], 0.05).status == "ok"
    blank = vo.track(np.zeros_like(imgs[2]), 0.10)
    assert blank.status == "lost" and blank.relative is None and blank.world_T_cam is None
    assert blank.status is VoStatus.LOST and vo.state is VoStatus.INIT  # re-initialising
    noise = rng.integers(0, 256, imgs[3].shape, dtype=np.uint8)
    assert vo.track(noise, 0.15).relative is None
    assert vo.track(cv2.cvtColor(imgs[4], cv2.COLOR_GRAY2BGR), 0.2).status == "init"
    with pytest.raises(ValueError):
        vo.track(imgs[5].astype(np.float32), 0.25)
    with pytest.raises(ValueError):
        vo.track(imgs[5][:100], 0.25)


# --- a simulated flight --------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim_flight(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("vo_sim")
    simulate_flight(root, scene="grass", seed=1, frames=60, width=480, height=270)
    return root


def test_vo_on_a_simulated_flight_tracks_the_truth(sim_flight):
    """60 frames at 480×270 (grass, 13 m up, 2 m/s): barometric scale, attitude orientation.

    Per-frame motion (RPE) is the VO's own error; the absolute error (no alignment, first
    tracked position anchored, as GPS would) also carries the compass yaw bias (1–3°).
    """
    ff = flight_frames(sim_flight)
    frames = open_frames(sim_flight / "frames", fps=30.0)
    vo = VisualOdometry(ff.flight.camera)
    outs = [
        vo.track(frames.read(k + 1), ff.times[k], ff.world_R_cam[k], float(ff.baro_alt[k]))
        for k in range(len(ff.times))
    ]
    ok = [k for k, o in enumerate(outs) if o.status == "ok"]
    assert ok and ok[0] < 30 and len(ok) == len(outs) - ok[0]  # initialised, never lost
    gt = ff.gt_world_T_cam
    t_err, r_err = [], []
    for k in ok[1:]:
        rel_gt = inv_T(gt[k - 1]) @ gt[k]
        rel = outs[k].relative.prev_T_cur
        t_err.append(np.linalg.norm(rel[:3, 3] - rel_gt[:3, 3]))
        r_err.append(rotation_angle_deg(rel[:3, :3].T @ rel_gt[:3, :3]))
    assert np.median(t_err) < 0.005 and np.median(r_err) < 0.03  # of 6.7 cm, ~0.2° per frame
    est = np.array([outs[k].world_T_cam for k in ok])
    est[:, :3, 3] += gt[ok[0]][:3, 3] - est[0][:3, 3]
    ape = trajectory_error(
        Trajectory.from_matrices(ff.times[ok], gt[ok][:, :3, :3], gt[ok][:, :3, 3]),
        Trajectory.from_matrices(ff.times[ok], est[:, :3, :3], est[:, :3, 3]),
    )
    dist = np.sum(np.linalg.norm(np.diff(gt[ok][:, :3, 3], axis=0), axis=1))
    assert ape.max < 0.06 * dist + 0.05
    assert ape.rot_max_deg < 3.5  # the attitude's yaw bias is at most 3°


def test_two_view_init_takes_the_attitude_consistent_decomposition(sim_flight):
    """An early initialisation (2.75°: 15 px of disparity at 480×270) over near-planar ground: the
    essential matrix's mirrored solution has as many inliers; the attitude picks the right
    one (without that check this run initialised with the flight direction flipped: 13 cm
    per-frame errors)."""
    ff = flight_frames(sim_flight)
    frames = open_frames(sim_flight / "frames", fps=30.0)
    vo = VisualOdometry(ff.flight.camera, VoConfig(grid_cell=20, init_min_parallax_deg=2.75))
    gt = ff.gt_world_T_cam
    err = []
    for k in range(len(ff.times)):
        out = vo.track(frames.read(k + 1), ff.times[k], ff.world_R_cam[k], float(ff.baro_alt[k]))
        if out.relative is not None:
            rel_gt = inv_T(gt[k - 1]) @ gt[k]
            err.append(np.linalg.norm(out.relative.prev_T_cur[:3, 3] - rel_gt[:3, 3]))
    assert len(err) > 30 and np.median(err) < 0.008  # of 6.7 cm per frame


def test_two_view_init_without_attitude_takes_scale_from_the_ground_plane(sim_flight, monkeypatch):
    """No attitude: "up" and the camera's height come from the dominant plane through the
    triangulated points (the RANSAC fit the ground planes use), the scale from the barometer."""
    import eyesky.frontend.vo as vo_module

    real, fits = vo_module.fit_plane, []

    def spy(*args, **kwargs):
        fits.append(real(*args, **kwargs))
        return fits[-1]

    monkeypatch.setattr(vo_module, "fit_plane", spy)
    ff = flight_frames(sim_flight)
    frames = open_frames(sim_flight / "frames", fps=30.0)
    vo = VisualOdometry(ff.flight.camera)
    gt = ff.gt_world_T_cam
    ratio = []
    for k in range(len(ff.times)):
        out = vo.track(frames.read(k + 1), ff.times[k], None, float(ff.baro_alt[k]))
        if out.relative is not None:
            rel_gt = inv_T(gt[k - 1]) @ gt[k]
            ratio.append(
                np.linalg.norm(out.relative.prev_T_cur[:3, 3]) / np.linalg.norm(rel_gt[:3, 3])
            )
    assert fits and fits[-1] is not None and fits[-1][2].mean() > 0.3  # the plane was used
    assert len(ratio) > 20 and abs(np.median(ratio) - 1.0) < 0.08  # 4 % off on this flight


def test_vo_initialises_flying_forward_over_far_ground(tmp_path):
    """The ramp test bed (25 m up, pitch -25°, 2 m/s ahead, the ground 40-120 m out): corners
    near the focus of expansion barely move, so the median shift takes long to reach the
    init's 2.3° (~57 frames at 480×270; ~95 at 960×540, where the former restart after 90
    frames threw the tracks away each time and the VO started at frame ~265 of 300).  A
    restart shorter than that never starts; the default does, and tracks."""
    simulate_flight(tmp_path, scene="ramp", seed=0, frames=125, width=480, height=270)
    ff = flight_frames(tmp_path)
    frames = open_frames(tmp_path / "frames", fps=30.0)
    images = [frames.read(k + 1) for k in range(len(ff.times))]

    def run(config: VoConfig) -> list:
        vo = VisualOdometry(ff.flight.camera, config)
        return [
            vo.track(images[k], ff.times[k], ff.world_R_cam[k], float(ff.baro_alt[k]))
            for k in range(len(ff.times))
        ]

    assert all(o.status != "ok" for o in run(VoConfig(init_max_frames=45)))
    outs = run(VoConfig())
    ok = [k for k, o in enumerate(outs) if o.status == "ok"]
    assert ok and ok[0] < 80 and len(ok) == len(outs) - ok[0]
    gt = ff.gt_world_T_cam
    err = [
        np.linalg.norm(outs[k].relative.prev_T_cur[:3, 3] - (inv_T(gt[k - 1]) @ gt[k])[:3, 3])
        for k in ok[1:]
    ]
    assert np.median(err) < 0.01  # of 6.7 cm per frame
