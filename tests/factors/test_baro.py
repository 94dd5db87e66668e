"""Barometer factor: the built-in BarometricFactor fed a height through its own ISA formula."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import baro
from eyesky.factors._testing import assert_jacobians, assert_matches_builtin, random_pose


def _values(T: gtsam.Pose3, b: float) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, T)
    v.insert(1, b)  # the bias is a double key
    return v


@pytest.mark.parametrize("h", [-80.0, 0.0, 1.5, 120.0, 3000.0])
def test_pressure_round_trip(h: float) -> None:
    f = baro.make_baro_factor(0, 1, h, 1.0)
    assert f.heightOut(baro.pressure_kpa_for_height(h)) == pytest.approx(h, abs=1e-9)
    # the factor stores heightOut(pressure): our height, to round-off
    assert f.measurementIn() == pytest.approx(h, abs=1e-9)


def test_zero_at_truth_and_sign(rng: np.random.Generator) -> None:
    T = random_pose(rng)
    b = 0.7
    h = T.translation()[2] + b
    r, _ = baro.residual(T, b, h)
    assert r == pytest.approx([0.0], abs=1e-12)
    f = baro.make_baro_factor(0, 1, h, 0.5)
    assert isinstance(f, gtsam.BarometricFactor)
    assert f.unwhitenedError(_values(T, b))[0] == pytest.approx(0.0, abs=1e-8)
    # z + b − h: one metre too high reads +1
    assert f.unwhitenedError(_values(T, b + 1.0))[0] == pytest.approx(1.0, abs=1e-8)


def test_jacobians(rng: np.random.Generator) -> None:
    nadir = gtsam.Pose3(gtsam.Rot3(np.diag([1.0, -1.0, -1.0])), np.array([3.0, 4.0, 50.0]))
    cases = [(random_pose(rng), float(rng.normal()), float(rng.normal() * 30)) for _ in range(12)]
    cases.append((nadir, 0.0, 50.0))
    for T, b, h in cases:
        assert_jacobians(baro.residual, (T, b), (h,))


def test_agrees_with_builtin(rng: np.random.Generator) -> None:
    for _ in range(10):
        T, b, h = random_pose(rng), float(rng.normal()), float(rng.uniform(-10, 200))
        f = baro.make_baro_factor(0, 1, h, 0.8)
        r, jac = baro.residual(T, b, h)
        assert_matches_builtin(f, _values(T, b), r, jac, np.array([[1 / 0.8]]), atol=1e-7)


def test_bias_factors() -> None:
    v = gtsam.Values()
    v.insert(1, 0.3)
    v.insert(2, 0.5)
    prior = baro.make_bias_prior(1, 0.1)
    assert prior.error(v) == pytest.approx(0.5 * (0.3 / 0.1) ** 2)
    walk = baro.make_bias_walk(1, 2, dt=4.0, sigma_rate=0.05)
    assert walk.error(v) == pytest.approx(0.5 * (0.2 / (0.05 * 2.0)) ** 2)
    with pytest.raises(ValueError):
        baro.make_bias_walk(1, 2, dt=0.0, sigma_rate=0.05)
    with pytest.raises(ValueError):
        baro.make_baro_factor(0, 1, 1.0, 0.0)
