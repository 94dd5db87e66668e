from __future__ import annotations

import numpy as np
import pytest

from eyesky.errors import DetectionsError
from eyesky.io.detections import (
    read_detections,
    read_ground_truth,
    read_tracks,
    write_detections,
    write_ground_truth,
    write_tracks,
)
from eyesky.records import Boxes


def _boxes(rng, n=50):
    return Boxes.from_arrays(
        frame=rng.integers(1, 20, n),
        ltwh=np.c_[rng.uniform(0, 900, (n, 2)), rng.uniform(5, 80, (n, 2))],
        id=rng.integers(1, 9, n),
        score=rng.uniform(0, 1, n),
        category=rng.choice([1, 4, 9], n),
        visibility=rng.uniform(0, 1, n),
    )


@pytest.mark.parametrize("fmt", ["mot", "visdrone"])
def test_detections_round_trip(tmp_path, rng, fmt):
    b = _boxes(rng)
    write_detections(tmp_path / "d.txt", b, fmt)
    r = read_detections(tmp_path / "d.txt", fmt)
    order = np.lexsort((np.arange(len(b)), b.frame))
    np.testing.assert_allclose(r.ltwh, b.ltwh[order], atol=0.006)
    np.testing.assert_array_equal(r.frame, b.frame[order])
    np.testing.assert_allclose(r.score, b.score[order], atol=1e-4)
    assert np.all(r.id == -1)
    if fmt == "visdrone":
        np.testing.assert_array_equal(r.category, b.category[order])


def test_visdrone_ignored_regions_dropped(tmp_path):
    p = tmp_path / "d.txt"
    p.write_text("1,-1,10,10,5,5,0.9,4,0,0\n1,-1,0,0,50,50,1,0,0,0\n2,-1,1,1,3,3,0.5,11,0,0\n")
    r = read_detections(p, "visdrone")
    assert len(r) == 1 and r.category[0] == 4


def test_gt_and_tracks_round_trip(tmp_path, rng):
    b = _boxes(rng)
    write_ground_truth(tmp_path / "gt.txt", b)
    g = read_ground_truth(tmp_path / "gt.txt")
    order = np.lexsort((b.id, b.frame))
    np.testing.assert_array_equal(g.id, b.id[order])
    np.testing.assert_allclose(g.visibility, b.visibility[order], atol=6e-4)
    w = rng.normal(size=(len(b), 3))
    w[::3] = np.nan
    write_tracks(tmp_path / "t.txt", b.with_world(w))
    t = read_tracks(tmp_path / "t.txt")
    np.testing.assert_allclose(t.world, w[order], atol=6e-4)  # NaN where NaN
    write_tracks(tmp_path / "t2.txt", b.with_world(w), no_world="-1")
    assert ",-1,-1,-1" in (tmp_path / "t2.txt").read_text()
    assert np.isnan(read_tracks(tmp_path / "t2.txt").world).sum() == np.isnan(w).sum()


@pytest.mark.parametrize(
    "content, problem",
    [
        ("", "no rows"),
        ("1,-1,10,10,5\n", "at least 7 columns"),
        ("1,-1,10,abc,5,5,0.9\n", "not a number"),
        ("0,-1,10,10,5,5,0.9\n", "1-based"),
        ("1,-1,10,10,-5,5,0.9\n", "positive"),
        ("1,-1,nan,10,5,5,0.9\n", "NaN"),
    ],
)
def test_bad_detection_files(tmp_path, content, problem):
    p = tmp_path / "bad.txt"
    p.write_text(content)
    with pytest.raises(DetectionsError, match=problem) as e:
        read_detections(p, "mot")
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_missing_file_and_format(tmp_path):
    with pytest.raises(DetectionsError, match="not found"):
        read_detections(tmp_path / "nope.txt")
    with pytest.raises(DetectionsError, match="unknown detection format"):
        read_detections(tmp_path / "nope.txt", "kitti")
    (tmp_path / "empty.txt").write_text("")
    assert len(read_detections(tmp_path / "empty.txt", allow_empty=True)) == 0


def test_reads_real_motchallenge_files(shared_data):
    gt = read_ground_truth(shared_data / "motmetrics_tud_reference" / "TUD-Campus" / "gt.txt")
    assert len(gt) == 359 and len(np.unique(gt.id)) == 8 and gt.frames.max() == 71
    mdmt = read_ground_truth(shared_data / "mdmt_multidrone_mot_gt" / "gt_mot" / "26-1.txt")
    assert len(mdmt) > 1000 and set(np.unique(mdmt.visibility)) <= {0.5, 1.0}
