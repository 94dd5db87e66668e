"""Checks shared by the factor tests (numpy + gtsam only; not used by the library itself).

``numerical_jacobians`` differentiates a residual in each argument with gtsam's
``numericalDerivative11`` (central differences on the argument's own manifold: ``retract`` /
``localCoordinates`` for gtsam types, plain differences for arrays and floats).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gtsam
import numpy as np
from gtsam.utils.numerical_derivative import numericalDerivative11

from ._geometry import Array


def random_pose(rng: np.random.Generator, trans_scale: float = 20.0) -> gtsam.Pose3:
    """A pose with a uniformly random-ish rotation and a translation of ~``trans_scale`` [m]."""
    w = rng.normal(size=3)
    w *= rng.uniform(0.0, np.pi - 0.05) / np.linalg.norm(w)
    return gtsam.Pose3(gtsam.Rot3.Expmap(w), rng.normal(size=3) * trans_scale)


def random_unit(rng: np.random.Generator) -> Array:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def numerical_jacobians(
    fn: Callable[..., Array], args: Sequence[Any], delta: float = 1e-6
) -> list[Array]:
    """``∂fn/∂args[i]`` for every argument, by gtsam's central differences."""
    out = []
    for i, a in enumerate(args):

        def h(x: Any, i: int = i) -> Array:
            return np.asarray(fn(*args[:i], x, *args[i + 1 :]), dtype=float)

        out.append(numericalDerivative11(h, a, delta))
    return out


def assert_jacobians(
    residual: Callable[..., tuple[Array, Any]],
    args: Sequence[Any],
    extra: Sequence[Any] = (),
    atol: float = 1e-6,
    rtol: float = 1e-6,
) -> None:
    """Analytic Jacobians of ``residual(*args, *extra)`` equal the numerical ones."""
    r, jac = residual(*args, *extra)
    assert jac is not None and len(jac) == len(args)
    num = numerical_jacobians(lambda *a: residual(*a, *extra, compute_jacobians=False)[0], args)
    for k, (A, N) in enumerate(zip(jac, num, strict=True)):
        scale = max(1.0, float(np.abs(N).max()))
        np.testing.assert_allclose(A, N, atol=atol * scale, rtol=rtol, err_msg=f"argument {k}")
    r2, none = residual(*args, *extra, compute_jacobians=False)
    assert none is None
    np.testing.assert_array_equal(r, r2)


def assert_matches_builtin(
    factor: gtsam.NonlinearFactor,
    values: gtsam.Values,
    r: Array,
    jacobians: Sequence[Array],
    sqrt_info: Array,
    atol: float = 1e-8,
    up_to_rotation: bool = False,
) -> None:
    """A Gaussian built-in factor's error and linearisation equal ours.

    ``sqrt_info``: maps our ``r`` to the factor's whitened error.  ``up_to_rotation``: the
    built-in whitens with ``Q·sqrt_info`` for some orthogonal ``Q``: compare the normal
    equations ``AᵀA``, ``Aᵀb`` instead of ``A``, ``b``.
    """
    e = 0.5 * float(np.sum((sqrt_info @ r) ** 2))
    np.testing.assert_allclose(factor.error(values), e, rtol=1e-9, atol=1e-12)
    A, b = factor.linearize(values).jacobian()
    if up_to_rotation:
        J = sqrt_info @ np.hstack(jacobians)
        g = -(sqrt_info @ r)
        s = max(1.0, float(np.abs(J).max())) ** 2
        np.testing.assert_allclose(A.T @ A, J.T @ J, atol=atol * s)
        np.testing.assert_allclose(A.T @ b, J.T @ g, atol=atol * s * max(1.0, np.abs(g).max()))
        return
    np.testing.assert_allclose(
        A, sqrt_info @ np.hstack(jacobians), atol=atol * max(1, np.abs(A).max())
    )
    np.testing.assert_allclose(b, -(sqrt_info @ r), atol=atol * max(1.0, np.abs(b).max()))
