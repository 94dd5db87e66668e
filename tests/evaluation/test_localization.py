"""Localisation table (paper Table 2) on synthetic cases with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eyesky.errors import EyeskyError
from eyesky.evaluation.localization import LocalizationResult, evaluate_localization
from eyesky.records import Boxes, Trajectory

FPS = 10.0


def _static_camera(position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Trajectory:
    t = np.arange(0.0, 10.0, 0.1)
    p = np.tile(np.asarray(position, float), (len(t), 1))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    return Trajectory(t, p, q)


def _box(left: float) -> list[float]:
    return [left, 0.0, 10.0, 10.0]


def _gt(world: list[list[float]], frames: list[int] | None = None) -> Boxes:
    """One 10x10 box per object at left = 20 * i, in frame 1 (or the given frames)."""
    n = len(world)
    frames = frames or [1] * n
    return Boxes.from_arrays(
        frame=frames, id=np.arange(n), ltwh=[_box(20.0 * i) for i in range(n)], world=world
    )


def test_exact_errors_and_bins() -> None:
    # Camera at the origin; objects at 5 m, 20 m and 30 m range; errors 1, 2, 3 m.
    gt = _gt([[5.0, 0.0, 0.0], [0.0, 20.0, 0.0], [30.0, 0.0, 0.0]])
    pred = Boxes.from_arrays(
        frame=[1, 1, 1],
        ltwh=gt.ltwh,
        world=[[5.0, 1.0, 0.0], [0.0, 22.0, 0.0], [30.0, 0.0, 3.0]],
    )
    r = evaluate_localization(gt, pred, _static_camera(), None, FPS)
    assert r.absolute.overall.mean == pytest.approx(2.0)
    assert r.absolute.overall.std == pytest.approx(math.sqrt(2.0 / 3.0))
    assert r.absolute.overall.count == 3
    assert [s.mean for s in r.absolute.bins()[1:]] == pytest.approx([1.0, 2.0, 3.0])
    assert [s.std for s in r.absolute.bins()[1:]] == pytest.approx([0.0, 0.0, 0.0])
    assert r.coverage == pytest.approx((1.0, 1.0, 1.0, 1.0))
    assert r.num_gt == (3, 1, 1, 1)
    np.testing.assert_allclose(r.range_m, [5.0, 20.0, 30.0])
    # No estimated camera: the camera-relative error is the absolute one.
    np.testing.assert_allclose(r.relative_error_m, r.error_m)


def test_bin_edges_are_disjoint_and_closed_above() -> None:
    # Exactly 10 m falls in (0, 10], exactly 25 m in (10, 25].
    gt = _gt([[10.0, 0.0, 0.0], [25.0, 0.0, 0.0], [25.001, 0.0, 0.0]])
    pred = Boxes.from_arrays(frame=[1, 1, 1], ltwh=gt.ltwh, world=gt.world + [0.0, 0.0, 1.0])
    r = evaluate_localization(gt, pred, _static_camera(), None, FPS)
    assert r.num_gt == (3, 1, 1, 1)
    assert (r.absolute.near.count, r.absolute.mid.count, r.absolute.far.count) == (1, 1, 1)


def test_range_uses_true_camera_at_video_time() -> None:
    # The camera moves 1 m/s east; frame 11 is at t = 1 s, camera at (1, 0, 0).
    t = np.arange(0.0, 5.0, 0.5)
    p = np.column_stack([t, np.zeros_like(t), np.zeros_like(t)])
    cam = Trajectory(t, p, np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1)))
    gt = _gt([[12.0, 0.0, 0.0]], frames=[11])  # 11 m from the camera at t = 1 s
    pred = Boxes.from_arrays(frame=[11], ltwh=gt.ltwh, world=[[12.0, 0.5, 0.0]])
    r = evaluate_localization(gt, pred, cam, None, FPS)
    assert r.range_m == pytest.approx([11.0])
    assert r.absolute.mid.mean == pytest.approx(0.5)
    # Interpolated between samples: frame 14 -> t = 1.3 s -> camera at 1.3 m.
    gt = _gt([[12.0, 0.0, 0.0]], frames=[14])
    pred = Boxes.from_arrays(frame=[14], ltwh=gt.ltwh, world=gt.world)
    assert evaluate_localization(gt, pred, cam, None, FPS).range_m == pytest.approx([10.7])


def test_relative_error_with_estimated_camera() -> None:
    # Estimated camera 1 m east of the truth and the object estimate shifted the same way:
    # absolute error 1 m, camera-relative error 0.
    gt = _gt([[5.0, 0.0, 0.0]])
    pred = Boxes.from_arrays(frame=[1], ltwh=gt.ltwh, world=[[6.0, 0.0, 0.0]])
    r = evaluate_localization(gt, pred, _static_camera(), _static_camera((1.0, 0.0, 0.0)), FPS)
    assert r.absolute.overall.mean == pytest.approx(1.0)
    assert r.relative.overall.mean == pytest.approx(0.0)
    # An estimated camera that does not cover the frame: no relative error, absolute kept.
    late = Trajectory(np.array([5.0, 6.0]), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))
    r = evaluate_localization(gt, pred, _static_camera(), late, FPS)
    assert r.absolute.overall.count == 1 and r.relative.overall.count == 0


def test_hungarian_picks_best_overall_assignment() -> None:
    # 10x10 boxes in a row: gt A at left 0, gt B at 3.4; pred P at 1.5, pred Q at -1.6.
    # IoU(P, A) = 8.5/11.5 = 0.739 is the best single pair, but taking it leaves Q (which only
    # overlaps A: IoU 8.4/11.6 = 0.724) and B unmatched.  The maximum-IoU assignment is
    # Q-A + P-B (IoU(P, B) = 8.1/11.9 = 0.681): two matches; greedy would find one.
    gt = Boxes.from_arrays(
        frame=[1, 1],
        id=[1, 2],
        ltwh=[_box(0.0), _box(3.4)],
        world=[[5.0, 0.0, 0.0], [0.0, 5.0, 0.0]],
    )
    pred = Boxes.from_arrays(
        frame=[1, 1],
        ltwh=[_box(1.5), _box(-1.6)],  # P, Q
        world=[[0.0, 5.5, 0.0], [5.25, 0.0, 0.0]],
    )
    r = evaluate_localization(gt, pred, _static_camera(), None, FPS)
    pairs = dict(zip(r.gt_index.tolist(), r.pred_index.tolist(), strict=True))
    assert pairs == {0: 1, 1: 0}
    np.testing.assert_allclose(r.iou[np.argsort(r.gt_index)], [8.4 / 11.6, 8.1 / 11.9])
    np.testing.assert_allclose(r.error_m[np.argsort(r.gt_index)], [0.25, 0.5])


def test_iou_below_threshold_is_unmatched() -> None:
    gt = _gt([[5.0, 0.0, 0.0]])
    pred = Boxes.from_arrays(frame=[1], ltwh=[_box(4.0)], world=[[5.0, 0.0, 0.0]])  # IoU 6/14
    r = evaluate_localization(gt, pred, _static_camera(), None, FPS)
    assert r.num_matched == (0, 0, 0, 0) and r.coverage[0] == 0.0
    assert math.isnan(r.absolute.overall.mean)
    r = evaluate_localization(gt, pred, _static_camera(), None, FPS, iou_threshold=0.4)
    assert r.num_matched[0] == 1 and r.absolute.overall.mean == pytest.approx(0.0)
    # Boxes in another frame never match.
    other = Boxes.from_arrays(frame=[2], ltwh=gt.ltwh, world=gt.world)
    assert evaluate_localization(gt, other, _static_camera(), None, FPS).num_matched[0] == 0


def test_nan_estimates_count_in_coverage_only() -> None:
    gt = _gt([[5.0, 0.0, 0.0], [8.0, 0.0, 0.0], [0.0, 30.0, 0.0], [0.0, 40.0, 0.0]])
    world = [[6.0, 0.0, 0.0], [np.nan] * 3, [np.nan] * 3, [0.0, 40.0, 2.0]]
    pred = Boxes.from_arrays(frame=[1] * 4, ltwh=gt.ltwh, world=world)
    r = evaluate_localization(gt, pred, _static_camera(), None, FPS)
    assert r.num_matched == (4, 2, 0, 2)
    assert r.num_estimated == (2, 1, 0, 1)
    assert r.coverage[0] == pytest.approx(0.5)
    assert r.coverage[1] == pytest.approx(0.5) and math.isnan(r.coverage[2])
    assert r.absolute.overall.mean == pytest.approx(1.5)
    assert r.absolute.mid.count == 0
    assert np.isnan(r.error_m).sum() == 2


def test_empty_inputs() -> None:
    cam = _static_camera()
    gt = _gt([[5.0, 0.0, 0.0]])
    r = evaluate_localization(gt, Boxes.empty(), cam, None, FPS)
    assert r.num_gt == (1, 1, 0, 0) and r.coverage[0] == 0.0 and len(r.error_m) == 0
    r = evaluate_localization(Boxes.empty(), Boxes.empty(), cam, None, FPS)
    assert r.num_gt == (0, 0, 0, 0) and math.isnan(r.coverage[0])
    assert "–" in r.to_markdown("empty")


def test_bad_input() -> None:
    cam = _static_camera()
    gt = _gt([[5.0, 0.0, 0.0]])
    empty_cam = Trajectory(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4)))
    with pytest.raises(EyeskyError, match="empty"):
        evaluate_localization(gt, gt, empty_cam, None, FPS)
    with pytest.raises(EyeskyError, match="covers"):
        evaluate_localization(_gt([[5.0, 0.0, 0.0]], frames=[500]), gt, cam, None, FPS)
    with pytest.raises(EyeskyError, match="gt world position missing"):
        evaluate_localization(gt.with_world([[np.nan] * 3]), gt, cam, None, FPS)
    bad = Trajectory(np.array([0.0, 1.0]), np.zeros((3, 3)), np.zeros((2, 4)))
    with pytest.raises(EyeskyError, match="2 times but 3 positions"):
        evaluate_localization(gt, gt, bad, None, FPS)
    with pytest.raises(ValueError, match="fps"):
        evaluate_localization(gt, gt, cam, None, 0.0)


def test_markdown_table() -> None:
    gt = _gt([[5.0, 0.0, 0.0], [0.0, 20.0, 0.0]])
    pred = Boxes.from_arrays(frame=[1, 1], ltwh=gt.ltwh, world=gt.world + [1.0, 0.0, 0.0])
    r: LocalizationResult = evaluate_localization(gt, pred, _static_camera(), None, FPS)
    md = r.to_markdown("Table 2")
    lines = md.splitlines()
    assert lines[0] == "### Table 2"
    assert lines[2] == "| | overall | ≤10 m | ≤25 m | >25 m | level | raised |"
    assert lines[3] == "|---|---|---|---|---|---|---|"
    assert (
        lines[4] == "| error [m] | 1.00 (0.00) | 1.00 (0.00) | 1.00 (0.00) | – | 1.00 (0.00) | – |"
    )
    assert "| coverage | 100.0 % | 100.0 % | 100.0 % | – | 100.0 % | – |" in lines
    assert "(10, 25]" in md and "within 0.3 m of the take-off ground" in md


def test_level_and_raised_ground_split() -> None:
    # Objects on the take-off ground (0 m), within the tolerance (+0.3 m, -0.2 m), on a
    # terrace (+2.5 m) and in a hollow (-1.0 m); errors 1, 2, 3, 4, 5 m.
    gt = _gt([[5.0, 0.0, 0.0], [20.0, 0.0, 0.3], [0.0, 30.0, -0.2], [12.0, 0.0, 2.5],
              [0.0, 40.0, -1.0]])  # fmt: skip
    est = gt.world + np.array([[1.0, 0, 0], [0, 2.0, 0], [3.0, 0, 0], [0, 0, 4.0], [5.0, 0, 0]])
    est[2] = np.nan  # an unestimated level object: in the level coverage only
    pred = Boxes.from_arrays(frame=[1] * 5, ltwh=gt.ltwh, world=est)
    r = evaluate_localization(gt, pred, _static_camera(), None, FPS)
    np.testing.assert_allclose(r.ground_up_m, [0.0, 0.3, -0.2, 2.5, -1.0])
    assert (r.absolute_ground.level.count, r.absolute_ground.raised.count) == (2, 2)
    assert r.absolute_ground.level.mean == pytest.approx(1.5)
    assert r.absolute_ground.raised.mean == pytest.approx(4.5)
    assert r.relative_ground.raised.mean == pytest.approx(4.5)  # no estimated camera
    assert r.num_gt_ground == (3, 2) and r.num_estimated_ground == (2, 2)
    assert r.coverage_ground == pytest.approx((2 / 3, 1.0))
    # the split partitions the pairs the range bins hold
    assert sum(r.num_gt_ground) == r.num_gt[0]
    assert r.absolute.overall.count == sum(s.count for s in r.absolute_ground.split())
    md = r.to_markdown()
    row = next(x for x in md.splitlines() if x.startswith("| error [m]"))
    assert row.endswith("| 1.50 (0.50) | 4.50 (0.50) |")
    assert "| estimated / GT | 4 / 5 |" in md and md.rstrip().count("2 / 3 | 2 / 2 |") == 1
    # a wider tolerance takes the hollow for level ground
    r = evaluate_localization(gt, pred, _static_camera(), None, FPS, level_tolerance_m=1.0)
    assert r.num_gt_ground == (4, 1) and "within 1 m" in r.to_markdown()
    with pytest.raises(ValueError, match="level_tolerance_m"):
        evaluate_localization(gt, pred, _static_camera(), None, FPS, level_tolerance_m=-0.1)
