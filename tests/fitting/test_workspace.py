"""Workspace point sets and the exact matrices Jᵀ, B·J⁻¹."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.fitting.workspace import (
    PAPER_WORKSPACE,
    Workspace,
    exact_matrices,
    inputs_of,
    polar_grid,
    random_points,
    range_of,
    to_polar,
)
from hil_common.models import KinematicsError
from hil_common.robots import load_robot


@pytest.fixture(scope="module")
def arm():  # type: ignore[no-untyped-def]
    return load_robot("scara").arm


def test_paper_grid_is_the_5mm_lattice_of_the_closed_annulus() -> None:
    x, y = PAPER_WORKSPACE.cartesian_grid(0.005)
    assert x.size == 5003
    i, j = np.rint(x / 0.005).astype(int), np.rint(y / 0.005).astype(int)
    np.testing.assert_allclose(x, i * 0.005, atol=1e-15)
    np.testing.assert_allclose(y, j * 0.005, atol=1e-15)
    # Integer arithmetic: 59 <= sqrt(i² + j²) <= 99 in units of h, i, j >= 0.
    n2 = i * i + j * j
    assert np.all((i >= 0) & (j >= 0) & (n2 >= 59**2) & (n2 <= 99**2))
    expected = sum(1 for a in range(100) for b in range(100) if 59**2 <= a * a + b * b <= 99**2)
    assert x.size == expected
    points = set(zip(i.tolist(), j.tolist()))
    assert {(59, 0), (99, 0), (0, 59), (0, 99), (70, 70)} <= points  # boundary points are in


def test_polar_and_random_points_lie_in_the_workspace() -> None:
    ws = Workspace(-0.5, 1.0, 0.3, 0.45)
    x, y = polar_grid(ws, 7, 5)
    assert x.size == 35 and np.all(ws.contains(*to_polar(x, y)))
    x, y = random_points(ws, 500, seed=4)
    assert np.all(ws.contains(*to_polar(x, y)))
    x2, y2 = random_points(ws, 500, seed=4)
    np.testing.assert_array_equal(x, x2)
    assert range_of(ws, "angle") == (-0.5, 1.0) and range_of(ws, "radius") == (0.3, 0.45)


def test_inputs_are_polar_coordinates() -> None:
    X = inputs_of(np.array([0.3, 0.0]), np.array([0.4, 0.35]), ("angle", "radius"))
    np.testing.assert_allclose(X, [[math.atan2(0.4, 0.3), 0.5], [math.pi / 2, 0.35]])
    with pytest.raises(ValueError):
        inputs_of(np.array([0.3]), np.array([0.4]), ("height",))


def test_exact_matrices(arm) -> None:  # type: ignore[no-untyped-def]
    x, y = random_points(PAPER_WORKSPACE, 50, seed=1)
    exact = exact_matrices(arm, x, y)
    for n in range(x.size):
        q = arm.inverse_kinematics((x[n], y[n]))
        assert q[1] < 0  # elbow branch of the maps (SEED_NOTES 000-2)
        J = np.array(arm.jacobian(q))
        B = np.array(arm.inertia(q))
        np.testing.assert_allclose(exact["JT"][n], J.T, atol=1e-15)
        np.testing.assert_allclose(exact["BJinv"][n] @ J, B, atol=1e-12)
    # SEED_NOTES 000-5: (Jᵀ)11 = −y and (Jᵀ)12 = x.
    np.testing.assert_allclose(exact["JT"][:, 0, 0], -y, atol=1e-15)
    np.testing.assert_allclose(exact["JT"][:, 0, 1], x, atol=1e-15)


def test_out_of_reach_points_raise(arm) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(KinematicsError):
        exact_matrices(arm, np.array([0.6]), np.array([0.0]))
