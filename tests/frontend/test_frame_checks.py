"""Issue 14: the frames' own faults (``eyesky.frontend.frame_checks``)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from eyesky.frontend.frame_checks import FrameChecks

FPS = 10.0


def _textured(rng: np.random.Generator, shift: int) -> np.ndarray:
    """A 160x96 ground-like texture (the same each call), moved ``shift`` px (a flying
    camera), with fresh sensor noise from ``rng``."""
    tex = np.random.default_rng(1).uniform(0, 255, (120, 200)).astype(np.float32)
    base = cv2.normalize(cv2.GaussianBlur(tex, (0, 0), 1.5), None, 40, 200, cv2.NORM_MINMAX)
    img = base[10:106, shift : shift + 160] + rng.normal(0, 1.5, (96, 160))
    return np.clip(img, 0, 255).astype(np.uint8)


def test_blur_white_frozen_and_vo_lost(rng) -> None:
    checks = FrameChecks()
    prev = None
    for k in range(40):
        img = _textured(rng, k % 30)
        if 10 <= k < 14:  # motion blur
            img = cv2.filter2D(img, -1, np.full((1, 9), 1 / 9, np.float32))
        if 20 <= k < 23:  # white-out
            img = np.clip(img.astype(float) * 5, 0, 255).astype(np.uint8)
        if 30 <= k < 33 and prev is not None:  # a stall: the frame before, again
            img = prev
        prev = img
        checks.image(img)
        checks.vo("init" if k < 3 else "lost" if k == 25 else "init" if 25 < k < 28 else "ok")
    faults = checks.faults(np.arange(40) / FPS)
    got = [(f.kind, round(f.start_s * FPS), round(f.end_s * FPS)) for f in faults]
    assert got == [
        ("low_detail", 10, 13),
        ("overexposed", 20, 22),
        ("vo_lost", 25, 27),
        ("frozen", 30, 32),
    ]
    assert all(f.sensor == "camera" for f in faults)


def test_a_still_camera_is_not_frozen_and_a_steady_flight_has_no_fault(rng) -> None:
    checks = FrameChecks()
    for _ in range(30):  # the same view, with fresh sensor noise each frame
        checks.image(_textured(rng, 0))
        checks.vo("ok")
    assert checks.faults(np.arange(30) / FPS) == []


def _yawed(yaw_deg: float) -> np.ndarray:
    """world_R_cam of a camera 45 deg down, its heading turned by ``yaw_deg`` (ENU, optical)."""
    y, p = np.radians(yaw_deg), np.radians(45.0)
    fwd = np.array([np.sin(y) * np.cos(p), np.cos(y) * np.cos(p), -np.sin(p)])
    right = np.array([np.cos(y), -np.sin(y), 0.0])
    return np.column_stack([right, np.cross(fwd, right), fwd])


def _no_baseline(speed: float, yaw_rate: float, depth: float = 35.0, fps: float = 30.0):
    """The no_baseline stretches of 4 s flown at ``speed`` [m/s] turning at ``yaw_rate``
    [deg/s] for 2 s from 1 s, then straight on at 2 m/s."""
    checks = FrameChecks()
    n = int(6 * fps)
    times = np.arange(n) / fps
    for t in times:
        v = np.array([speed if t < 4.0 else 2.0, 0.0, 0.0])
        yaw = yaw_rate * (min(max(t, 1.0), 3.0) - 1.0)
        checks.motion(float(t), _yawed(yaw), v, depth)
    return [f for f in checks.faults(times) if f.kind == "no_baseline"]


def test_a_hover_while_yawing_has_no_baseline_until_it_flies_on() -> None:
    (f,) = _no_baseline(speed=0.0, yaw_rate=20.0)
    assert f.sensor == "camera" and "turning without moving" in f.detail
    # from the first second that turned 5 deg (0.25 s into the turn, the window full at 1 s)
    # to the second after the flight resumes at 4 s that moved 1 deg at 35 m (0.6 m)
    assert f.start_s == pytest.approx(1.25, abs=0.05)
    assert 4.0 < f.end_s < 4.5


def test_a_turn_in_flight_or_a_still_hover_has_baseline() -> None:
    assert _no_baseline(speed=2.0, yaw_rate=30.0) == []  # 3.3 deg of parallax a second
    assert _no_baseline(speed=0.0, yaw_rate=0.0) == []  # nothing new comes into view
    assert _no_baseline(speed=0.0, yaw_rate=20.0, depth=float("nan")) == []  # unknown
