"""Camera trajectory error: evo's KITTI reference figures, evo cross-checks, synthetic cases."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyesky.errors import EyeskyError
from eyesky.evaluation.trajectory import (
    read_euroc_groundtruth,
    read_kitti_poses,
    relative_pose_error,
    trajectory_error,
)
from eyesky.records import Trajectory

STATS = ("rmse", "mean", "median", "max", "min", "std")


def _read_tum(path: Path) -> Trajectory:
    """TUM ``t x y z qx qy qz qw`` (test-only; the package reader is eyesky.io.outputs)."""
    a = np.loadtxt(path, comments="#", ndmin=2)
    return Trajectory(a[:, 0], a[:, 1:4], a[:, 4:8])


@pytest.fixture(scope="module")
def evo_ref(shared_data: Path) -> Path:
    """evo's reference folder; the real-data tests fail (not skip) when it is missing."""
    return shared_data / "evo_trajectory_reference"


def _stats(evo_ref: Path, name: str) -> dict[str, float]:
    with open(evo_ref / "res_files" / name / "stats.json") as f:
        return json.load(f)


@pytest.fixture(scope="module")
def kitti(evo_ref: Path) -> dict[str, Trajectory]:
    times = evo_ref / "KITTI_00_gt_times.txt"
    names = ("gt", "ORB", "SPTAM")
    return {n: read_kitti_poses(evo_ref / f"KITTI_00_{n}.txt", times) for n in names}


@pytest.mark.parametrize("name", ["ORB", "SPTAM"])
def test_kitti_ape_se3_reference(kitti: dict[str, Trajectory], evo_ref: Path, name: str) -> None:
    r = trajectory_error(kitti["gt"], kitti[name], align="se3")
    ref = _stats(evo_ref, f"{name.lower()}_ape")
    for s in STATS:
        assert getattr(r, s) == pytest.approx(ref[s], abs=1e-5), s
    assert r.n == 4541 and r.scale == 1.0
    np.testing.assert_allclose(
        r.errors_m,
        np.load(evo_ref / "res_files" / f"{name.lower()}_ape" / "error_array.npz"),
        atol=1e-9,
    )


@pytest.mark.parametrize("name", ["ORB", "SPTAM"])
def test_kitti_rpe_10m_reference(kitti: dict[str, Trajectory], evo_ref: Path, name: str) -> None:
    r = relative_pose_error(kitti["gt"], kitti[name], delta=10.0, delta_unit="m")
    ref_errors = np.load(evo_ref / "res_files" / f"{name.lower()}_rpe" / "error_array.npz")
    # The stored reference was made by an older evo whose consecutive-pair path filter did not
    # anchor the first pair at pose 0; evo 1.38 does, giving one extra leading pair.  Without
    # it, every pair error is the reference's.
    assert r.n == len(ref_errors) + 1
    # KITTI's rotation matrices are printed to ~9 digits and are not exactly orthonormal;
    # our Trajectory holds quaternions (scipy's nearest rotation), which moves pair errors by
    # up to ~1.2e-6 m.
    np.testing.assert_allclose(r.errors_m[1:], ref_errors, rtol=0, atol=5e-6)
    ref = _stats(evo_ref, f"{name.lower()}_rpe")
    e = r.errors_m[1:]
    got = {"rmse": np.sqrt(np.mean(e**2)), "mean": e.mean(), "median": np.median(e)}
    got |= {"max": e.max(), "min": e.min(), "std": e.std()}
    for s in STATS:
        assert got[s] == pytest.approx(ref[s], abs=1e-5), s


def test_kitti_rpe_equals_evo_directly(kitti: dict[str, Trajectory], evo_ref: Path) -> None:
    """Through our Trajectory (quaternions) and straight from evo's own KITTI reader agree."""
    from evo.core import metrics
    from evo.tools import file_interface

    ref = file_interface.read_kitti_poses_file(str(evo_ref / "KITTI_00_gt.txt"))
    est = file_interface.read_kitti_poses_file(str(evo_ref / "KITTI_00_ORB.txt"))
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, 10.0, metrics.Unit.meters)
    rpe.process_data((ref, est))
    r = relative_pose_error(kitti["gt"], kitti["ORB"], delta=10.0)
    np.testing.assert_allclose(r.errors_m, rpe.error, rtol=0, atol=5e-6)  # see above


def test_euroc_reader_and_association(evo_ref: Path) -> None:
    from evo.tools import file_interface

    gt = read_euroc_groundtruth(evo_ref / "V102_groundtruth.csv")
    evo_gt = file_interface.read_euroc_csv_trajectory(str(evo_ref / "V102_groundtruth.csv"))
    np.testing.assert_allclose(gt.t, evo_gt.timestamps)
    np.testing.assert_allclose(gt.world_p_cam, evo_gt.positions_xyz)
    np.testing.assert_allclose(gt.world_q_cam[:, [3, 0, 1, 2]], evo_gt.orientations_quat_wxyz)
    est = _read_tum(evo_ref / "V102.txt")
    r = trajectory_error(gt, est, align="se3")
    # The same through evo's own readers, association, alignment and APE.
    from evo.core import metrics, sync

    evo_est = file_interface.read_tum_trajectory_file(str(evo_ref / "V102.txt"))
    ref_s, est_s = sync.associate_trajectories(evo_gt, evo_est, max_diff=0.01)
    est_s.align(ref_s)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref_s, est_s))
    assert r.n == len(ape.error) == 798  # of 807: the estimate has repeated stamps and gaps
    np.testing.assert_allclose(r.errors_m, ape.error, rtol=0, atol=1e-9)


def test_monocular_needs_sim3(evo_ref: Path) -> None:
    gt = _read_tum(evo_ref / "fr2_desk_groundtruth.txt")
    est = _read_tum(evo_ref / "fr2_desk_ORB.txt")
    se3 = trajectory_error(gt, est, align="se3")
    sim3 = trajectory_error(gt, est, align="sim3")
    assert sim3.rmse < se3.rmse and sim3.scale != 1.0
    # Scaling the estimate by 3 changes nothing after Sim(3) but the scale.
    scaled = Trajectory(est.t, 3.0 * est.world_p_cam, est.world_q_cam)
    again = trajectory_error(gt, scaled, align="sim3")
    assert again.rmse == pytest.approx(sim3.rmse, rel=1e-9)
    assert again.scale == pytest.approx(sim3.scale / 3.0, rel=1e-9)


# ---- synthetic -------------------------------------------------------------------------------


def _circle(n: int = 50, t0: float = 0.0) -> Trajectory:
    t = t0 + np.arange(n) * 0.1
    a = np.linspace(0.0, 1.5 * np.pi, n)
    p = np.column_stack([10.0 * np.cos(a), 10.0 * np.sin(a), 0.2 * a])
    q = Rotation.from_euler("z", a[:, None]).as_quat()
    return Trajectory(np.asarray(t, dtype=np.float64), p, q)


def _transform(tr: Trajectory, R: np.ndarray, t: np.ndarray, s: float = 1.0) -> Trajectory:
    p = s * tr.world_p_cam @ R.T + t
    q = (Rotation.from_matrix(R) * Rotation.from_quat(tr.world_q_cam)).as_quat()
    return Trajectory(tr.t.copy(), p, q)


def test_identity_and_offset() -> None:
    gt = _circle()
    r = trajectory_error(gt, gt)
    assert r.rmse == pytest.approx(0.0, abs=1e-12) and r.rot_max_deg == pytest.approx(0.0, abs=1e-6)
    shifted = Trajectory(gt.t, gt.world_p_cam + [3.0, 4.0, 0.0], gt.world_q_cam)
    r = trajectory_error(gt, shifted, align="none")
    for s in ("rmse", "mean", "median", "min", "max"):
        assert getattr(r, s) == pytest.approx(5.0), s
    assert r.std == pytest.approx(0.0, abs=1e-12) and r.n == len(gt)
    # A rigid offset disappears with SE(3) alignment; the applied transform undoes it.
    r = trajectory_error(gt, shifted, align="se3")
    assert r.rmse == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(r.gt_T_est[:3, 3], [-3.0, -4.0, 0.0], atol=1e-9)
    assert "APE, alignment se3" in r.to_markdown()


def test_rotation_error_degrees() -> None:
    gt = _circle()
    R = Rotation.from_euler("x", 2.0, degrees=True)
    est = Trajectory(gt.t, gt.world_p_cam, (Rotation.from_quat(gt.world_q_cam) * R).as_quat())
    r = trajectory_error(gt, est)
    assert r.rmse == pytest.approx(0.0, abs=1e-12)
    assert r.rot_mean_deg == pytest.approx(2.0) and r.rot_std_deg == pytest.approx(0.0, abs=1e-9)


def test_sim3_recovers_scale() -> None:
    gt = _circle()
    R = Rotation.from_euler("zyx", [30.0, 10.0, -5.0], degrees=True).as_matrix()
    est = _transform(gt, R, np.array([1.0, -2.0, 0.5]), s=0.25)
    se3 = trajectory_error(gt, est, align="se3")
    sim3 = trajectory_error(gt, est, align="sim3")
    assert se3.rmse > 1.0
    assert sim3.rmse == pytest.approx(0.0, abs=1e-9)
    assert sim3.scale == pytest.approx(4.0)
    assert sim3.rot_max_deg == pytest.approx(0.0, abs=1e-5)


def test_time_association() -> None:
    gt = _circle(50)
    # Every other pose, stamped 5 ms late: all 25 associate at 10 ms, none at 1 ms.
    est = Trajectory(gt.t[::2] + 0.005, gt.world_p_cam[::2], gt.world_q_cam[::2])
    r = trajectory_error(gt, est, max_time_diff=0.01)
    assert r.n == 25 and r.rmse == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(r.t, gt.t[::2])
    with pytest.raises(EyeskyError, match="share no timestamps"):
        trajectory_error(gt, est, max_time_diff=0.001)
    with pytest.raises(EyeskyError, match="share no timestamps"):
        trajectory_error(gt, _circle(50, t0=100.0))


def test_rpe_synthetic() -> None:
    gt = _circle(50)
    r = relative_pose_error(gt, gt, delta=5, delta_unit="frames")
    assert r.n == 9 and r.rmse == pytest.approx(0.0, abs=1e-9) and r.kind == "RPE"
    # A constant offset has no relative error; a scaled path has.
    shifted = Trajectory(gt.t, gt.world_p_cam + 7.0, gt.world_q_cam)
    assert relative_pose_error(gt, shifted, 5.0).rmse == pytest.approx(0.0, abs=1e-9)
    big = Trajectory(gt.t, 2.0 * gt.world_p_cam, gt.world_q_cam)
    assert relative_pose_error(gt, big, 5, "frames").mean > 0.5
    with pytest.raises(EyeskyError, match="no pose pairs"):
        relative_pose_error(gt, gt, delta=1e4, delta_unit="m")
    with pytest.raises(ValueError, match="delta_unit"):
        relative_pose_error(gt, gt, delta=1.0, delta_unit="s")


def test_bad_input(tmp_path: Path) -> None:
    gt = _circle()
    empty = Trajectory(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4)))
    with pytest.raises(EyeskyError, match="empty"):
        trajectory_error(gt, empty)
    mismatched = Trajectory(gt.t, gt.world_p_cam[:-1], gt.world_q_cam)
    with pytest.raises(EyeskyError, match="positions"):
        trajectory_error(mismatched, gt)
    with pytest.raises(EyeskyError, match="non-unit"):
        trajectory_error(gt, Trajectory(gt.t, gt.world_p_cam, 2.0 * gt.world_q_cam))
    with pytest.raises(EyeskyError, match="needs >= 3"):
        trajectory_error(gt, Trajectory(gt.t[:2], gt.world_p_cam[:2], gt.world_q_cam[:2]), "se3")
    with pytest.raises(ValueError, match="align"):
        trajectory_error(gt, gt, align="sim2")
    bad = tmp_path / "poses.txt"
    bad.write_text("1 2 3\n")
    with pytest.raises(EyeskyError, match="12 numbers"):
        read_kitti_poses(bad)
    with pytest.raises(EyeskyError, match="cannot read"):
        read_kitti_poses(tmp_path / "missing.txt")
    ok = tmp_path / "ok.txt"
    ok.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 3)
    assert len(read_kitti_poses(ok)) == 3
    with pytest.raises(EyeskyError, match="3 poses but 2 timestamps"):
        read_kitti_poses(ok, times=[0.0, 1.0])


def test_time_going_backwards() -> None:
    gt = _circle()
    t = gt.t.copy()
    t[10] = t[8]
    with pytest.raises(EyeskyError, match="goes backwards at pose 10"):
        trajectory_error(Trajectory(t, gt.world_p_cam, gt.world_q_cam), gt)
