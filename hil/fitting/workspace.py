"""The workspace the fuzzy maps cover, the point sets drawn from it, and the functions mapped.

Paper 000 Sec. 5 restricts the SCARA to the first quadrant and radii 295–495 mm and maps the
elements of Jᵀ and B·J⁻¹ as functions of the polar coordinates of the end-effector position,
angle = atan2(y, x) [rad] and radius = |x| [m] (SEED_NOTES 000-4), on the elbow branch q2 < 0
(SEED_NOTES 000-2) and with the rotor terms j·kr² in B (SEED_NOTES 000-1).

Point sets:

``Workspace.cartesian_grid``
    The evaluation grid of the quality measures: the square lattice x = i·h, y = j·h (integers
    i, j, anchored at the origin, so the axes are on it) clipped to the closed annular sector.
    With h = 5 mm this is 5003 points for the paper's workspace, and it is the grid on which
    the transcribed Tables 6, 11–14 reproduce the errors of Tables 2 and 4 to the printed
    three digits (see :mod:`hil.fitting.quality`). It is also the default training set.
``polar_grid``
    An n_angle × n_radius grid uniform in angle and radius (denser near the inner radius).
``random_points``
    Points drawn uniformly by area, for a seeded random training set.

The workspace itself is :class:`hil.fuzzy.maps.Workspace`, the ``[workspace]`` table of a map
file, so a fitted map carries the region it was fitted on; the names of the matrices, their
elements and the map inputs are those of :mod:`hil.fuzzy.maps` too.

Robot kinematics and dynamics come from ``hil_common.models`` (scalar per point; a few
thousand points take a few tens of milliseconds).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hil.fuzzy.maps import MAP_INPUTS, Workspace, to_polar
from hil_common.models import KinematicsError, TwoLinkArm

__all__ = [
    "PAPER_WORKSPACE",
    "Workspace",
    "exact_matrices",
    "inputs_of",
    "polar_grid",
    "range_of",
    "random_points",
    "to_polar",
]

FloatArray = NDArray[np.float64]

#: |det J| [m²] below which a point counts as singular (J⁻¹ undefined).
_SINGULAR_DET = 1e-12


def range_of(workspace: Workspace, name: str) -> tuple[float, float]:
    """(min, max) of the map input ``angle`` [rad] or ``radius`` [m] over ``workspace``."""
    if name == "angle":
        return (workspace.angle_min_rad, workspace.angle_max_rad)
    if name == "radius":
        return (workspace.radius_min_m, workspace.radius_max_m)
    raise ValueError(f"unknown input {name!r}; expected one of {', '.join(MAP_INPUTS)}")


#: Paper 000 Sec. 5, Fig. 4: first quadrant, radius 295–495 mm.
PAPER_WORKSPACE = Workspace()


def polar_grid(workspace: Workspace, n_angle: int, n_radius: int) -> tuple[FloatArray, FloatArray]:
    """A grid uniform in angle and radius, boundaries included.

    Parameters
    ----------
    workspace
        The sector.
    n_angle, n_radius
        Number of angles and radii, ≥ 2 each.

    Returns
    -------
    x, y : numpy.ndarray
        Shape (n_angle·n_radius,) each [m], angle slowest.
    """
    if n_angle < 2 or n_radius < 2:
        raise ValueError(f"polar grid needs at least 2 angles and 2 radii, got {n_angle} x {n_radius}")
    angle, radius = np.meshgrid(
        np.linspace(workspace.angle_min_rad, workspace.angle_max_rad, n_angle),
        np.linspace(workspace.radius_min_m, workspace.radius_max_m, n_radius),
        indexing="ij",
    )
    return (radius * np.cos(angle)).ravel(), (radius * np.sin(angle)).ravel()


def random_points(workspace: Workspace, n_points: int, seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """Points drawn uniformly by area from the sector (reproducible for a given seed).

    Parameters
    ----------
    workspace
        The sector.
    n_points
        Number of points, ≥ 1.
    seed
        Seed of numpy's default generator.

    Returns
    -------
    x, y : numpy.ndarray
        Shape (n_points,) each [m].
    """
    if n_points < 1:
        raise ValueError(f"need at least one random point, got {n_points}")
    rng = np.random.default_rng(seed)
    r2_lo, r2_hi = workspace.radius_min_m**2, workspace.radius_max_m**2
    radius = np.sqrt(rng.uniform(r2_lo, r2_hi, n_points))  # uniform by area
    angle = rng.uniform(workspace.angle_min_rad, workspace.angle_max_rad, n_points)
    return radius * np.cos(angle), radius * np.sin(angle)


def inputs_of(x: FloatArray, y: FloatArray, names: tuple[str, ...]) -> FloatArray:
    """Fuzzy-map inputs of points [m]: shape (N, len(names)), columns ``angle`` [rad], ``radius`` [m]."""
    angle, radius = to_polar(x, y)
    columns = {"angle": angle, "radius": radius}
    unknown = [name for name in names if name not in columns]
    if unknown:
        raise ValueError(f"unknown input {unknown[0]!r}; expected one of {', '.join(MAP_INPUTS)}")
    return np.column_stack([columns[name] for name in names])


def exact_matrices(arm: TwoLinkArm, x: FloatArray, y: FloatArray) -> dict[str, FloatArray]:
    """The exact Jᵀ and B·J⁻¹ at end-effector positions, on the arm's elbow branch.

    Parameters
    ----------
    arm
        Kinematics and inertia (B includes the rotor terms j·kr², SEED_NOTES 000-1).
    x, y
        Shape (N,): positions [m].

    Returns
    -------
    dict
        ``{"JT": (N, 2, 2) [m/rad], "BJinv": (N, 2, 2) [kg·m/rad]}``.

    Raises
    ------
    hil_common.models.KinematicsError
        When a point is out of reach or at a singularity (stretched or folded arm).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    jt = np.empty((x.size, 2, 2))
    bjinv = np.empty((x.size, 2, 2))
    for n, point in enumerate(zip(x.tolist(), y.tolist())):
        q = arm.inverse_kinematics(point)
        (j11, j12), (j21, j22) = arm.jacobian(q)
        (b11, b12), (b21, b22) = arm.inertia(q)
        det = j11 * j22 - j12 * j21
        if abs(det) < _SINGULAR_DET:
            raise KinematicsError(
                f"point ({point[0]:.4f}, {point[1]:.4f}) m is at a singularity of J (|det J| = {abs(det):.1e} m²)"
            )
        jt[n] = ((j11, j21), (j12, j22))
        # J⁻¹ = [[j22, −j12], [−j21, j11]] / det
        bjinv[n] = (
            ((b11 * j22 - b12 * j21) / det, (-b11 * j12 + b12 * j11) / det),
            ((b21 * j22 - b22 * j21) / det, (-b21 * j12 + b22 * j11) / det),
        )
    return {"JT": jt, "BJinv": bjinv}
