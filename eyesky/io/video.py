"""Frames from a folder of images or a video file (OpenCV), read lazily, with video times.

Frame ``k`` (1-based) has video time ``(k - 1) / fps`` (FORMATS.md).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eyesky.errors import FlightError

logger = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")


@dataclass(frozen=True)
class Frame:
    """One video frame: ``number`` (1-based), ``time`` [s] video time, ``image`` (H, W, 3) BGR."""

    number: int
    time: float
    image: np.ndarray


class FrameSource:
    """Lazy random and sequential access to a flight's frames."""

    def __init__(self, path: Path, fps: float, width: int, height: int, count: int) -> None:
        self.path = path
        self.fps = fps
        self.width = width
        self.height = height
        self._count = count

    def __len__(self) -> int:
        return self._count

    def time_of(self, number: int) -> float:
        """Video time of frame ``number`` [s]."""
        return (number - 1) / self.fps

    def read(self, number: int) -> np.ndarray:
        """The image of frame ``number`` (1-based), BGR uint8."""
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        for k in range(1, len(self) + 1):
            yield Frame(k, self.time_of(k), self.read(k))


_NUMBERED = re.compile(r"(\d+)$")


def numbered_frames(path: Path) -> list[Path]:
    """The frame images of a folder in frame order, numbered by their names.

    Each image's name ends in its number (``000001.jpg``, ``frame_0042.png``); the first
    number is frame 1 (files counted from 0 or 1 both start there).  Images whose names hold
    no number (``thumbnail.jpg``) are left out with a warning; a number missing between the
    first and the last, or given twice, is an error: renumbering the rest would pair every
    later frame with another frame's detections and telemetry.
    """
    images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise FlightError(path, "no images in the frames folder")
    numbered: dict[int, Path] = {}
    stray: list[str] = []
    for p in images:
        m = _NUMBERED.search(p.stem)
        if m is None:
            stray.append(p.name)
            continue
        n = int(m.group(1))
        if n in numbered:
            raise FlightError(
                path, f"{numbered[n].name} and {p.name} are both frame file number {n}"
            )
        numbered[n] = p
    if stray:
        logger.warning(
            "%s: %d images without a frame number in their name ignored (%s)",
            path,
            len(stray),
            ", ".join(stray[:3]) + (", ..." if len(stray) > 3 else ""),
        )
    if not numbered:
        raise FlightError(path, "no numbered frame images (name them 000001.jpg, 000002.jpg, ...)")
    numbers = sorted(numbered)
    first, last = numbers[0], numbers[-1]
    if last - first + 1 != len(numbers):
        gap = next(a for a, b in zip(numbers, numbers[1:], strict=False) if b != a + 1)
        missing = last - first + 1 - len(numbers)
        raise FlightError(
            path,
            f"{missing} frame files missing: numbers jump from {gap} ({numbered[gap].name}) "
            f"to {numbers[numbers.index(gap) + 1]} (frames are numbered by their file names)",
        )
    if first > 1:
        logger.warning(
            "%s: the first frame file is number %d (%s): it is frame 1",
            path,
            first,
            numbered[first].name,
        )
    return [numbered[n] for n in numbers]


class ImageFolder(FrameSource):
    """A folder of images numbered by their names (:func:`numbered_frames`)."""

    def __init__(self, path: Path, fps: float) -> None:
        files = numbered_frames(path)
        first = _imread(files[0])
        super().__init__(path, fps, first.shape[1], first.shape[0], len(files))
        self.files = files

    def read(self, number: int) -> np.ndarray:
        if not 1 <= number <= len(self):
            raise FlightError(self.path, f"frame {number} is outside 1..{len(self)}")
        img = _imread(self.files[number - 1])
        if img.shape[:2] != (self.height, self.width):
            raise FlightError(
                self.files[number - 1],
                f"image is {img.shape[1]}x{img.shape[0]}, "
                f"the first frame is {self.width}x{self.height}",
            )
        return img


class VideoFile(FrameSource):
    """A video file read with OpenCV; sequential reads do not seek."""

    def __init__(self, path: Path, fps: float | None) -> None:
        import cv2

        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise FlightError(path, "cannot open the video (unknown codec or not a video)")
        vfps = cap.get(cv2.CAP_PROP_FPS)
        w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.release()
        use_fps = fps if fps is not None else vfps
        if not use_fps or use_fps <= 0:
            raise FlightError(path, "the video has no frame rate; give fps in flight.yaml")
        if w <= 0 or h <= 0 or n <= 0:
            raise FlightError(path, "the video holds no frames")
        super().__init__(path, float(use_fps), w, h, n)
        self._cap = None
        self._next = 1

    def read(self, number: int) -> np.ndarray:
        import cv2

        if not 1 <= number <= len(self):
            raise FlightError(self.path, f"frame {number} is outside 1..{len(self)}")
        if self._cap is None or number != self._next:
            if self._cap is None:
                self._cap = cv2.VideoCapture(str(self.path))
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, number - 1)
        ok, img = self._cap.read()
        if not ok or img is None:
            raise FlightError(self.path, f"frame {number} cannot be decoded")
        self._next = number + 1
        return img


def _imread(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FlightError(path, "cannot read the image (missing, corrupt or not an image)")
    return img


def open_frames(path: str | Path, fps: float | None = None) -> FrameSource:
    """A folder of images (``fps`` required) or a video file."""
    path = Path(path)
    if not path.exists():
        raise FlightError(path, "video or frames folder not found")
    if path.is_dir():
        if fps is None:
            raise FlightError(path, "a folder of images needs fps in flight.yaml")
        return ImageFolder(path, fps)
    return VideoFile(path, fps)
