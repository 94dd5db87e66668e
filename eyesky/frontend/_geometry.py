"""Small SE(3) helpers shared by the VO and depth frontends (numpy only).

Tangent vectors follow gtsam's Pose3 order ``ξ = [ω; v]`` (rotation [rad], translation [m]).
``make_T`` is :func:`eyesky.frames.make_T`; a rotation's log is ``gtsam.Rot3.Logmap``.  What
is here is what gtsam does not do on arrays (``[w]×`` of (N, 3) vectors, points (N, 3) through
a pose) and the exponential map the VO's Gauss–Newton steps take: ``gtsam.Pose3.Expmap`` is
the same map (to 1e-15) and 15× faster, but not bit for bit, and a switch would change every
VO pose of a run in its last digits.
"""

from __future__ import annotations

import numpy as np

from eyesky.records import Array


def skew(w: Array) -> Array:
    """(..., 3) -> (..., 3, 3) cross-product matrices ``[w]×``."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def so3_exp(w: Array) -> Array:
    """Rodrigues: rotation vector (3,) [rad] -> (3, 3)."""
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-10:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / th**2 * (K @ K)


def se3_exp(xi: Array) -> Array:
    """``Exp([ω; v])`` -> (4, 4), exact (with the left Jacobian on v)."""
    w, v = np.asarray(xi[:3], float), np.asarray(xi[3:], float)
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-10:
        V = np.eye(3) + 0.5 * K
    else:
        V = np.eye(3) + (1.0 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * (K @ K)
    T = np.eye(4)
    T[:3, :3] = so3_exp(w)
    T[:3, 3] = V @ v
    return T


def inv_T(T: Array) -> Array:
    """Inverse of a rigid (4, 4) transform."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def transform(T: Array, p: Array) -> Array:
    """Apply (4, 4) ``a_T_b`` to points (N, 3) in b -> (N, 3) in a."""
    return p @ T[:3, :3].T + T[:3, 3]


def rotation_angle_deg(R: Array) -> float:
    """Angle of a rotation matrix [deg]."""
    # atan2 of the skew and symmetric parts: exact near 0 where arccos loses all digits.
    s = 0.5 * float(np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]))
    return float(np.degrees(np.arctan2(s, (np.trace(R) - 1.0) / 2.0)))


def triangulate_depth(ref_f: Array, cur_f: Array, cur_T_ref: Array) -> tuple[Array, Array]:
    """Depth along each reference bearing from two bearings and the relative pose.

    ``ref_f``, ``cur_f``: (N, 3) unit bearings; solves ``d_c · cur_f = R · d_r · ref_f + t`` in
    least squares for ``(d_r, d_c)`` (SVO ``depthFromTriangulation``).  Returns the depths
    along ``ref_f`` (N,) [m] and a validity mask (well conditioned, both in front).
    """
    R, t = cur_T_ref[:3, :3], cur_T_ref[:3, 3]
    a = ref_f @ R.T  # (N, 3) R · f_ref
    b = -cur_f
    # Normal equations of the 3×2 system [a b] [d_r d_c]^T = -t, vectorised.
    aa = np.einsum("ij,ij->i", a, a)
    ab = np.einsum("ij,ij->i", a, b)
    bb = np.einsum("ij,ij->i", b, b)
    at = -(a @ t)
    bt = -(b @ t)
    det = aa * bb - ab * ab
    ok = det > 1e-12
    det = np.where(ok, det, 1.0)
    d_r = (bb * at - ab * bt) / det
    d_c = (aa * bt - ab * at) / det
    return d_r, ok & (d_r > 0) & (d_c > 0)
