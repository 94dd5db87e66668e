"""Patch sampling shared by the VO and the depth search (OpenCV's bilinear remap)."""

from __future__ import annotations

import cv2
import numpy as np

from eyesky.records import Array

_REMAP_MAX = 32767  # SHRT_MAX: cv2.remap's limit on the map's rows and columns


def patch_offsets(size: int) -> Array:
    """(size², 2) pixel offsets of a square patch centred on its point."""
    o = np.arange(size, dtype=float) - (size - 1) / 2.0
    ox, oy = np.meshgrid(o, o)
    return np.c_[ox.ravel(), oy.ravel()]


def sample(img: np.ndarray, x: Array, y: Array, outside: float | None = None) -> Array:
    """Bilinear samples of ``img`` at float coordinates (any equal shapes); outside the image
    the border pixel is repeated, or ``outside`` is returned when given."""
    border = cv2.BORDER_REPLICATE if outside is None else cv2.BORDER_CONSTANT
    if x.ndim == 2 and len(x) >= _REMAP_MAX:  # cv2.remap maps fewer than 2^15 rows at once
        return np.concatenate(
            [
                sample(img, x[i : i + _REMAP_MAX - 1], y[i : i + _REMAP_MAX - 1], outside)
                for i in range(0, len(x), _REMAP_MAX - 1)
            ]
        )
    return cv2.remap(
        img,
        x.astype(np.float32),
        y.astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=border,
        borderValue=0.0 if outside is None else float(outside),
    ).astype(float)
