"""One colour per track id, the same in the overlay video and in the 3D map.

Hues step by the golden ratio so that consecutive ids get far-apart hues; saturation and
value are fixed high, so no track colour is close to the grey ground, the white background
or the dark camera path.
"""

from __future__ import annotations

import colorsys

_GOLDEN = 0.6180339887498949

#: Colours that are not a track: camera path and frustums (RGB in [0, 1]).
CAMERA_RGB: tuple[float, float, float] = (0.10, 0.10, 0.12)
GROUND_RGB: tuple[float, float, float] = (0.78, 0.78, 0.76)
GRID_RGB: tuple[float, float, float] = (0.60, 0.60, 0.58)


def track_colour(track_id: int) -> tuple[float, float, float]:
    """RGB in [0, 1] for a track id; stable across runs and processes."""
    hue = (0.11 + int(track_id) * _GOLDEN) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 0.95)
    return (r, g, b)


def track_colour_bgr(track_id: int) -> tuple[int, int, int]:
    """The same colour as 8-bit BGR, for OpenCV drawing."""
    r, g, b = track_colour(track_id)
    return (round(b * 255), round(g * 255), round(r * 255))


__all__ = ["CAMERA_RGB", "GRID_RGB", "GROUND_RGB", "track_colour", "track_colour_bgr"]
