"""The paper's ``Det+Flat_Ground_Asmp`` localiser: footpoints back-projected onto flat ground.

Paper Sec. 3.4: the bottom-centre pixel of a box is the image of the object's ground point.
With the camera pose from telemetry — orientation from the logged attitude and the mount,
horizontal position from GPS, height from the barometer — the viewing ray of that pixel meets
the ground plane ``z = ground_height`` at the object:

    world_d = world_R_cam · ray(u, v),   s = (g − world_p_cam.z) / world_d.z,
    world_p_obj = world_p_cam + s · world_d      (s > 0, ray below the horizon)

This is the weakest honest baseline (the ground is not flat, the barometer drifts, attitude is
noisy): every later stage is measured against it.
"""

from __future__ import annotations

import math

import numpy as np

from eyesky.config import LocalizerConfig
from eyesky.records import Array, Camera, CameraState


def backproject_flat(
    camera: Camera, state: CameraState, uv: Array, config: LocalizerConfig
) -> tuple[Array, Array]:
    """Footpoint pixels (N, 2) -> world points (N, 3) on ``z = ground_height`` and ranges (N,).

    Rows whose ray does not meet the ground ahead (at or above the horizon, beyond
    ``max_range``) or with an invalid camera state are NaN.
    """
    n = len(uv)
    out = np.full((n, 3), np.nan)
    rng = np.full(n, np.nan)
    if n == 0 or not state.valid:
        return out, rng
    d = camera.rays(uv) @ state.world_R_cam.T  # (N, 3) world directions
    c = state.world_p_cam
    min_down = math.sin(math.radians(config.min_depression_deg))
    ok = d[:, 2] < -min_down
    s = np.where(ok, (config.ground_height - c[2]) / np.where(ok, d[:, 2], -1.0), np.nan)
    ok &= s > 0
    ok &= s <= config.max_range
    out[ok] = c + s[ok, None] * d[ok]
    rng[ok] = s[ok]
    return out, rng
