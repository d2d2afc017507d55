"""A fuzzy matrix map precomputed on a uniform (angle, radius) grid, read back by bilinear
interpolation: paper 000's "exchange of processing power by memory" carried one step further.

Evaluating a table costs one index computation and four bilinear blends, whatever the map's MF
type and rule count, at the price of an interpolation error that shrinks with the grid step
(:func:`max_table_error` measures it). Outside the workspace the table holds its edge values
(the exact map extrapolates instead); the controller is not meant to run there.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from hil.fuzzy.maps import FuzzyMatrixMap, Matrix2

#: Default grid steps: 0.25° in angle and 0.5 mm in radius (361 × 401 nodes for paper 000's
#: workspace, 4.6 MB of Python floats).
DEFAULT_ANGLE_STEP_RAD = math.radians(0.25)
DEFAULT_RADIUS_STEP_M = 0.5e-3
#: Most nodes a table may have: seven times paper 000's, about 100 MB of Python floats.
MAX_NODES = 1_000_000


def tabulate(
    fmap: FuzzyMatrixMap,
    angle_step_rad: float = DEFAULT_ANGLE_STEP_RAD,
    radius_step_m: float = DEFAULT_RADIUS_STEP_M,
) -> Callable[[float, float], Matrix2]:
    """Precompute ``fmap`` over its workspace; return ``f(angle_rad, radius_m) -> matrix``.

    Parameters
    ----------
    fmap
        The exact map.
    angle_step_rad, radius_step_m
        Grid steps [rad], [m] (rounded down so the grid ends exactly on the workspace edges).

    Raises
    ------
    ValueError
        For steps that are not positive, a grid of more than :data:`MAX_NODES` nodes, or a
        node where no rule of the map fires (:class:`~hil.fuzzy.takagi_sugeno.FuzzyDomainError`).
    """
    if not (angle_step_rad > 0 and radius_step_m > 0):
        raise ValueError("table steps must be positive")
    ws = fmap.workspace
    nodes = ((ws.angle_max_rad - ws.angle_min_rad) / angle_step_rad + 2) * (
        (ws.radius_max_m - ws.radius_min_m) / radius_step_m + 2
    )
    if not nodes <= MAX_NODES:  # also for an infinite span (finite bounds far apart)
        raise ValueError(
            f"a table of its workspace at {angle_step_rad:g} rad × {radius_step_m:g} m would exceed {MAX_NODES} nodes"
        )
    n_angle = max(2, math.ceil((ws.angle_max_rad - ws.angle_min_rad) / angle_step_rad) + 1)
    n_radius = max(2, math.ceil((ws.radius_max_m - ws.radius_min_m) / radius_step_m) + 1)
    angles = np.linspace(ws.angle_min_rad, ws.angle_max_rad, n_angle)
    radii = np.linspace(ws.radius_min_m, ws.radius_max_m, n_radius)
    # Node (i, j) holds its four elements at flat[4 (i n_radius + j) + e], e = 11, 12, 21, 22.
    flat = fmap.evaluate_grid(angles[:, None], radii[None, :]).reshape(-1).tolist()
    a0, r0 = float(angles[0]), float(radii[0])
    inv_da = (n_angle - 1) / (ws.angle_max_rad - ws.angle_min_rad)
    inv_dr = (n_radius - 1) / (ws.radius_max_m - ws.radius_min_m)
    u_max = n_angle - 1.000001  # keeps the upper neighbour inside the table at the edge
    v_max = n_radius - 1.000001
    row = 4 * n_radius

    def evaluate(angle_rad: float, radius_m: float) -> Matrix2:
        u = (angle_rad - a0) * inv_da
        v = (radius_m - r0) * inv_dr
        u = 0.0 if u < 0.0 else (u_max if u > u_max else u)
        v = 0.0 if v < 0.0 else (v_max if v > v_max else v)
        i = int(u)
        j = int(v)
        fu = u - i
        fv = v - j
        k00 = row * i + 4 * j
        k01 = k00 + 4
        k10 = k00 + row
        k11 = k10 + 4
        w11 = fu * fv
        w10 = fu - w11
        w01 = fv - w11
        w00 = 1.0 - fu - w01
        t = flat
        return (
            (
                w00 * t[k00] + w01 * t[k01] + w10 * t[k10] + w11 * t[k11],
                w00 * t[k00 + 1] + w01 * t[k01 + 1] + w10 * t[k10 + 1] + w11 * t[k11 + 1],
            ),
            (
                w00 * t[k00 + 2] + w01 * t[k01 + 2] + w10 * t[k10 + 2] + w11 * t[k11 + 2],
                w00 * t[k00 + 3] + w01 * t[k01 + 3] + w10 * t[k10 + 3] + w11 * t[k11 + 3],
            ),
        )

    return evaluate


def max_table_error(
    fmap: FuzzyMatrixMap, table: Callable[[float, float], Matrix2], samples: int = 20000, seed: int = 0
) -> float:
    """Largest |table − exact| over all elements at random points of the workspace."""
    rng = np.random.default_rng(seed)
    ws = fmap.workspace
    angles = rng.uniform(ws.angle_min_rad, ws.angle_max_rad, samples)
    radii = rng.uniform(ws.radius_min_m, ws.radius_max_m, samples)
    exact = fmap.evaluate_grid(angles, radii)
    tabled = np.array([table(a, r) for a, r in zip(angles.tolist(), radii.tolist())])
    return float(np.max(np.abs(tabled - exact)))
