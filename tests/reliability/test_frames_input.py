"""Issue 14: a folder of frames is numbered by its file names, never renumbered silently."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from eyesky.errors import FlightError
from eyesky.io.video import open_frames


def _folder(tmp_path, rng, names):
    d = tmp_path / "frames"
    d.mkdir()
    for name in names:
        cv2.imwrite(str(d / name), rng.integers(0, 255, (24, 32, 3), dtype=np.uint8))
    return d


def test_a_missing_frame_file_is_an_error_naming_the_gap(tmp_path, rng):
    d = _folder(tmp_path, rng, [f"{k:06d}.png" for k in (1, 2, 3, 5, 6)])
    with pytest.raises(FlightError, match="1 frame files missing: numbers jump from 3") as e:
        open_frames(d, fps=10.0)
    assert "000003.png" in str(e.value) and "\n" not in str(e.value)


def test_a_stray_thumbnail_is_ignored_with_a_warning(tmp_path, rng, caplog):
    d = _folder(tmp_path, rng, [f"{k:06d}.png" for k in (1, 2, 3)] + ["thumbnail.png"])
    with caplog.at_level(logging.WARNING):
        src = open_frames(d, fps=10.0)
    assert len(src) == 3 and [p.name for p in src.files][-1] == "000003.png"
    assert "thumbnail.png" in caplog.text and "ignored" in caplog.text


def test_frames_counted_from_zero_or_with_a_prefix(tmp_path, rng):
    d = _folder(tmp_path, rng, [f"img_{k:04d}.png" for k in range(0, 4)])
    src = open_frames(d, fps=10.0)
    assert len(src) == 4 and src.files[0].name == "img_0000.png"


def test_numbers_not_zero_padded_sort_numerically(tmp_path, rng):
    d = _folder(tmp_path, rng, [f"{k}.png" for k in range(1, 12)])
    src = open_frames(d, fps=10.0)
    assert [p.name for p in src.files][8:] == ["9.png", "10.png", "11.png"]


def test_a_frame_number_given_twice_is_an_error(tmp_path, rng):
    d = _folder(tmp_path, rng, ["000001.png", "000002.png", "000002.jpg"])
    with pytest.raises(FlightError, match="are both frame file number 2"):
        open_frames(d, fps=10.0)


def test_no_numbered_image_is_an_error(tmp_path, rng):
    d = _folder(tmp_path, rng, ["cover.png", "thumbnail.png"])
    with pytest.raises(FlightError, match="no numbered frame images"):
        open_frames(d, fps=10.0)


def test_a_late_first_number_is_warned_about(tmp_path, rng, caplog):
    d = _folder(tmp_path, rng, [f"{k:06d}.png" for k in (50, 51)])
    with caplog.at_level(logging.WARNING):
        assert len(open_frames(d, fps=10.0)) == 2
    assert "first frame file is number 50" in caplog.text
