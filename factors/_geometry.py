"""Small Lie-group and sphere helpers shared by the factor residuals (numpy + gtsam only).

Tangent conventions are gtsam's: a ``Pose3`` is perturbed on the right (in its own, body,
frame) as ``T · Exp([ω; v])`` with the rotation first; a ``Rot3`` as ``R · Exp(ω)``; a
``Unit3`` ``n`` as ``n.retract(ξ) ≈ n + B(n) ξ`` with gtsam's basis ``B(n)`` (3×2).
"""

from __future__ import annotations

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def skew(w: ArrayLike) -> Array:
    """The cross-product matrix ``[w]×`` with ``[w]× x = w × x`` (gtsam's ``SO3.Hat``)."""
    return np.asarray(gtsam.SO3.Hat(np.asarray(w, dtype=float).reshape(3)))


def as_rot3(R: gtsam.Rot3 | ArrayLike) -> gtsam.Rot3:
    """A ``gtsam.Rot3`` from a Rot3 or a (3, 3) rotation matrix."""
    if isinstance(R, gtsam.Rot3):
        return R
    M = np.asarray(R, dtype=float)
    if M.shape != (3, 3) or not np.allclose(M @ M.T, np.eye(3), atol=1e-6):
        raise ValueError(f"expected a (3, 3) rotation matrix, got shape {M.shape}")
    return gtsam.Rot3(M)


def as_plane(plane: gtsam.OrientedPlane3 | ArrayLike) -> gtsam.OrientedPlane3:
    """A ``gtsam.OrientedPlane3`` from one, or from coefficients ``(a, b, c, d)``.

    gtsam's plane is ``n · x + d = 0`` with unit ``n``; the coefficients are normalised here.
    """
    if isinstance(plane, gtsam.OrientedPlane3):
        return plane
    c = np.asarray(plane, dtype=float)
    if c.shape != (4,):
        raise ValueError(f"plane coefficients must be (a, b, c, d), got shape {c.shape}")
    s = float(np.linalg.norm(c[:3]))
    if not np.isfinite(s) or s < 1e-12:
        raise ValueError(f"plane normal must be non-zero and finite, got {c[:3]}")
    return gtsam.OrientedPlane3(c / s)


def unit3_basis(n: ArrayLike, jacobian: bool = False) -> tuple[Array, Array | None]:
    """gtsam's tangent basis ``B(n) = [b1 b2]`` of the unit vector ``n`` and its Jacobian.

    ``b1 = normalise(n × a)`` with ``a`` the coordinate axis of ``n``'s smallest component
    (ties to the first), ``b2 = n × b1`` (``Unit3::basis``).  The Jacobian is ``(db1/dn,
    db2/dn)``, each 3×3, in ambient coordinates.  The basis jumps where the choice of ``a``
    changes: anything built on it is discontinuous there (a gtsam property, not ours).
    """
    n = np.asarray(n, dtype=float)
    m = np.abs(n)
    if m[0] <= m[1] and m[0] <= m[2]:
        a = np.array([1.0, 0.0, 0.0])
    elif m[1] <= m[0] and m[1] <= m[2]:
        a = np.array([0.0, 1.0, 0.0])
    else:
        a = np.array([0.0, 0.0, 1.0])
    c = np.cross(n, a)
    s = float(np.linalg.norm(c))
    b1 = c / s
    b2 = np.cross(n, b1)
    B = np.stack([b1, b2], axis=1)
    if not jacobian:
        return B, None
    db1 = (np.eye(3) - np.outer(b1, b1)) / s @ (-skew(a))
    db2 = -skew(b1) + skew(n) @ db1
    return B, np.stack([db1, db2])


def so3_log_derivative(w: ArrayLike) -> Array:
    """``J_r^{-1}(w)``: derivative of ``Log(R · Exp(δ))`` w.r.t. ``δ`` at ``R = Exp(w)``."""
    return np.asarray(gtsam.Rot3.LogmapDerivative(np.asarray(w, dtype=float)))


def se3_log_derivative(xi: ArrayLike) -> Array:
    """``J_r^{-1}(ξ)`` of SE(3), [rot; trans] order, as gtsam's ``Pose3::LogmapDerivative``."""
    return np.asarray(gtsam.Pose3.LogmapDerivative(np.asarray(xi, dtype=float)))
