"""Ground-plane observation: OrientedPlane3Factor conventions, residual, Jacobians."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from eyesky.factors import plane
from eyesky.factors._geometry import unit3_basis
from eyesky.factors._testing import (
    assert_jacobians,
    assert_matches_builtin,
    random_pose,
    random_unit,
)

NADIR = np.diag([1.0, -1.0, -1.0])
GROUND = gtsam.OrientedPlane3(gtsam.Unit3(np.array([0.0, 0.0, 1.0])), -2.0)  # z = 2


def _values(T: gtsam.Pose3, P: gtsam.OrientedPlane3) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(0, T)
    v.insert(1, P)
    return v


def _safe(n: np.ndarray, margin: float = 1e-4) -> bool:
    """Away from the surfaces where gtsam's Unit3 basis switches axis."""
    m = np.sort(np.abs(n))
    return m[1] - m[0] > margin


def test_basis_matches_gtsam(rng: np.random.Generator) -> None:
    for _ in range(20):
        n = random_unit(rng)
        np.testing.assert_allclose(unit3_basis(n)[0], gtsam.Unit3(n).basis(), atol=1e-12)


def test_convention_camera_height(rng: np.random.Generator) -> None:
    """Normal up: the camera-frame plane has d = camera height, n = Rᵀ·up."""
    T = gtsam.Pose3(gtsam.Rot3(gtsam.Rot3.Ry(-0.6).matrix() @ NADIR), np.array([5.0, 3.0, 32.0]))
    cam = GROUND.transform(T)
    assert cam.distance() == pytest.approx(30.0)
    np.testing.assert_allclose(cam.normal().point3(), T.rotation().matrix().T @ [0, 0, 1])
    f = plane.make_plane_factor(0, 1, cam, 0.02, 0.1)
    assert isinstance(f, gtsam.OrientedPlane3Factor)
    assert f.error(_values(T, GROUND)) == pytest.approx(0.0, abs=1e-20)
    r, _ = plane.residual(T, GROUND, cam.planeCoefficients())
    np.testing.assert_allclose(r, 0.0, atol=1e-12)


def _cases(
    rng: np.random.Generator,
) -> list[tuple[gtsam.Pose3, gtsam.OrientedPlane3, gtsam.OrientedPlane3]]:
    out = []
    while len(out) < 12:
        T = random_pose(rng)
        P = gtsam.OrientedPlane3(gtsam.Unit3(random_unit(rng)), float(rng.normal() * 5))
        meas = P.transform(T).retract(rng.normal(size=3) * 0.2)
        if _safe(P.transform(T).normal().point3()):
            out.append((T, P, meas))
    # near nadir over level ground, just off the basis switch; and a grazing view
    for T in (
        gtsam.Pose3(gtsam.Rot3(gtsam.Rot3.Rx(1e-3).matrix() @ NADIR), np.array([0, 0, 50.0])),
        gtsam.Pose3(gtsam.Rot3(gtsam.Rot3.Ry(-1.55).matrix() @ NADIR), np.array([0, 0, 2.5])),
    ):
        out.append((T, GROUND, GROUND.transform(T).retract(np.array([0.01, -0.02, 0.3]))))
    return out


def test_jacobians(rng: np.random.Generator) -> None:
    for T, P, meas in _cases(rng):
        assert_jacobians(plane.residual, (T, P), (meas,), atol=1e-5)


def test_agrees_with_builtin(rng: np.random.Generator) -> None:
    for T, P, meas in _cases(rng):
        f = plane.make_plane_factor(0, 1, meas, 0.05, 0.2)
        r, jac = plane.residual(T, P, meas)
        np.testing.assert_allclose(f.unwhitenedError(_values(T, P)), r, atol=1e-9)
        # gtsam differentiates errorVector numerically
        assert_matches_builtin(f, _values(T, P), r, jac, np.diag([20.0, 20.0, 5.0]), atol=1e-5)


def test_nadir_basis_switch_is_harmless() -> None:
    """At nadir the predicted normal sits on a basis switch: the two normal components
    rotate between neighbouring poses, but the cost and normal equations are continuous."""
    meas = GROUND.transform(gtsam.Pose3(gtsam.Rot3(NADIR), np.array([0, 0, 50.0])))
    f = plane.make_plane_factor(0, 1, meas.retract(np.array([0.01, 0.02, 0.0])), 0.05, 0.2)
    out = []
    for eps in (np.array([1e-7, 2e-7, 0]), np.array([2e-7, 1e-7, 0])):
        T = gtsam.Pose3(gtsam.Rot3(gtsam.Rot3.Expmap(eps).matrix() @ NADIR), np.array([0, 0, 50.0]))
        A, b = f.linearize(_values(T, GROUND)).jacobian()
        out.append(
            (f.error(_values(T, GROUND)), A.T @ A, A.T @ b, f.unwhitenedError(_values(T, GROUND)))
        )
    assert out[0][0] == pytest.approx(out[1][0], rel=1e-4)
    np.testing.assert_allclose(out[0][1], out[1][1], atol=1e-2)
    np.testing.assert_allclose(out[0][2], out[1][2], atol=1e-2)
    assert not np.allclose(out[0][3], out[1][3], atol=1e-3)  # the components did jump


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        plane.make_plane_factor(0, 1, [0.0, 0.0, 0.0, 1.0], 0.1, 0.1)
    with pytest.raises(ValueError):
        plane.make_plane_factor(0, 1, [0.0, 0.0, 1.0, 1.0], 0.0, 0.1)
