"""Point-on-plane: the custom factor, its linearised C++ twin, Jacobians skipped when unasked."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import point_on_plane as pop
from eyesky.factors._testing import assert_jacobians, assert_matches_builtin, random_unit


def _values(p: np.ndarray, P: gtsam.OrientedPlane3) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, np.asarray(p, dtype=float))
    v.insert(1, P)
    return v


def _plane(rng: np.random.Generator) -> gtsam.OrientedPlane3:
    return gtsam.OrientedPlane3(gtsam.Unit3(random_unit(rng)), float(rng.normal() * 5))


def test_zero_at_truth(rng: np.random.Generator) -> None:
    P = _plane(rng)
    n = P.normal().point3()
    q = rng.normal(size=3) * 30
    p = q - (n @ q + P.distance()) * n  # q projected onto the plane
    r, _ = pop.residual(p, P)
    assert r == pytest.approx([0.0], abs=1e-12)
    f = pop.make_point_on_plane_factor(0, 1, 0.1)
    assert isinstance(f, gtsam.CustomFactor)
    assert f.error(_values(p, P)) == pytest.approx(0.0, abs=1e-20)
    # signed distance: one metre along the normal reads +1
    assert pop.residual(p + n, P)[0] == pytest.approx([1.0])


def test_jacobians(rng: np.random.Generator) -> None:
    cases = [(rng.normal(size=3) * 30, _plane(rng)) for _ in range(12)]
    level = gtsam.OrientedPlane3(gtsam.Unit3(np.array([0.0, 0.0, 1.0])), 0.0)
    cases.append((np.array([2000.0, -1500.0, 0.3]), level))  # far away on level ground
    for p, P in cases:
        assert_jacobians(pop.residual, (p, P), atol=1e-5)


def test_custom_factor_matches_residual(rng: np.random.Generator) -> None:
    for _ in range(10):
        p, P = rng.normal(size=3) * 30, _plane(rng)
        f = pop.make_point_on_plane_factor(0, 1, 0.25)
        r, jac = pop.residual(p, P)
        assert_matches_builtin(f, _values(p, P), r, jac, np.array([[4.0]]))


def test_jacobians_only_when_asked(
    monkeypatch: pytest.MonkeyPatch, rng: np.random.Generator
) -> None:
    calls: list[bool] = []
    real = pop.residual

    def spy(*args: object, compute_jacobians: bool = True) -> object:
        calls.append(compute_jacobians)
        return real(*args, compute_jacobians=compute_jacobians)  # type: ignore[arg-type]

    monkeypatch.setattr(pop, "residual", spy)
    f = pop.make_point_on_plane_factor(0, 1)
    v = _values(rng.normal(size=3), _plane(rng))
    f.error(v)
    assert calls == [False]
    f.linearize(v)
    assert calls == [False, True]


def test_linear_twin(rng: np.random.Generator) -> None:
    P = gtsam.OrientedPlane3(gtsam.Unit3(np.array([0.02, -0.01, 1.0])), -1.0)
    p = np.array([40.0, -25.0, 1.5])
    v0 = _values(p, P)
    lin = pop.make_linear_point_on_plane_factor(0, 1, v0, 0.2)
    assert isinstance(lin, gtsam.LinearContainerFactor)
    cust = pop.make_point_on_plane_factor(0, 1, 0.2)
    assert lin.error(v0) == pytest.approx(cust.error(v0), rel=1e-12)
    # away from the linearisation point: first order, error ≈ ‖δn‖·‖δp‖ in residual
    dp, dn = rng.normal(size=3) * 2.0, np.array([0.005, -0.004, 0.0])
    v1 = _values(p + dp, P.retract(dn))
    r_true = pop.residual(p + dp, P.retract(dn))[0][0]
    r_lin = np.sqrt(2 * lin.error(v1)) * 0.2 * np.sign(r_true)
    assert abs(r_lin - r_true) < 2 * np.linalg.norm(dn) * (
        np.linalg.norm(dp) + np.linalg.norm(p) * np.linalg.norm(dn)
    )
