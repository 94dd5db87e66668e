"""A tiny synthetic flight + run folder for the viz tests (no simulator).

The flight: ``N_FRAMES`` 160x120 PNG frames of a smooth pattern at 10 fps.  The run: two
tracks — id 3 with a range and σ in every frame, id 8 with neither (range "-") — a camera
flying north at 20 m looking down at 45°, and the flat ground model (up = 0) as
the pipeline writes it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyesky.io.outputs import GroundMap, ObjectEstimate, RunSummary, RunWriter, write_ground
from eyesky.records import Boxes, Camera

N_FRAMES = 6
W, H = 160, 120
FPS = 10.0
#: The box of track 3 in every frame: l, t, w, h [px] (large, so its edge survives mp4).
BOX3 = (20.0, 30.0, 60.0, 50.0)
BOX8 = (100.0, 20.0, 40.0, 30.0)


@dataclass(frozen=True)
class Synth:
    """The folders, and the constants the tests check against (conftest is not importable)."""

    flight: Path
    run: Path
    n_frames: ClassVar[int] = N_FRAMES
    width: ClassVar[int] = W
    height: ClassVar[int] = H
    fps: ClassVar[float] = FPS
    box3: ClassVar[tuple[float, float, float, float]] = BOX3
    box8: ClassVar[tuple[float, float, float, float]] = BOX8

    @staticmethod
    def frame_image(k: int) -> np.ndarray:
        return frame_image(k)


def frame_image(k: int) -> np.ndarray:
    """Frame k: a smooth grey-green gradient that moves a little (BGR uint8)."""
    x = np.linspace(0, 1, W)[None, :]
    y = np.linspace(0, 1, H)[:, None]
    g = 90 + 40 * np.sin(6 * x + 0.2 * k) * np.cos(4 * y)
    img = np.stack([g * 0.9, g, g * 0.8], axis=2)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_flight(root: Path, n_frames: int = N_FRAMES) -> Path:
    (root / "frames").mkdir(parents=True)
    for k in range(1, n_frames + 1):
        cv2.imwrite(str(root / "frames" / f"{k:06d}.png"), frame_image(k))
    (root / "flight.yaml").write_text(
        "video: frames/\n"
        f"fps: {FPS}\n"
        "telemetry: telemetry.tlog\n"
        "first_frame_time: 0.0\n"
        "detections: {path: detections.txt, format: visdrone}\n"
        f"camera: {{width: {W}, height: {H}, hfov_deg: 90.0}}\n"
        "mount: {mode: gimbal, pitch_deg: -45.0}\n"
    )
    return root


def write_run(out: Path, flight: Path, n_frames: int = N_FRAMES) -> Path:
    # Optical axis north and 45° down; x right = east.
    body_R_opt = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    ned_R_body = Rotation.from_euler("y", -45.0, degrees=True).as_matrix()
    enu_R_ned = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    q = Rotation.from_matrix(enu_R_ned @ ned_R_body @ body_R_opt).as_quat()
    with RunWriter(out) as w:
        write_ground(out / "ground.json", GroundMap.flat(0.0, 0.0, (n_frames - 1) / FPS))
        for k in range(1, n_frames + 1):
            t = (k - 1) / FPS
            cam = np.array([0.0, 2.0 * k, 20.0])
            p3 = np.array([-4.0 + 0.5 * k, 25.0 + k, 0.0])
            p8 = np.array([6.0, 30.0 - 0.5 * k, 0.0])
            tracks = Boxes.from_arrays(
                frame=[k, k],
                id=[3, 8],
                ltwh=[BOX3, BOX8],
                score=[0.9, 0.8],
                world=[p3, p8],
            )
            objects = [
                ObjectEstimate(
                    k, t, 3, "car", p3, np.array([0.5, 0.8, 0.1]), float(np.linalg.norm(p3 - cam))
                ),
                ObjectEstimate(k, t, 8, "pedestrian", p8, np.full(3, np.nan), np.nan),
            ]
            w.frame(tracks, objects, (t, cam, q), None)
        w.summary(
            RunSummary(
                flight=str(flight.resolve()),
                status="complete",
                mode="online",
                frames_done=n_frames,
                frames_total=n_frames,
                frames_written=n_frames,
                tracks=2,
                camera=Camera.from_hfov(W, H, 90.0),
                config={},
            )
        )
    return out


@pytest.fixture
def synth(tmp_path: Path) -> Synth:
    flight = write_flight(tmp_path / "flight")
    run = write_run(tmp_path / "run", flight)
    return Synth(flight=flight, run=run)
