"""The sectorial fuzzy controller (SFC) of paper 001 (Sec. 3, Sec. 5.2, Table 1).

Per joint, ``phi(q_err_deg, dq_err_deg_s) -> torque_nm`` maps the position error ``x1 = q̃`` [deg]
and the velocity error ``x2 = q̃̇`` [deg/s] to a torque [N·m] (SEED_NOTES 001-3,4).

Membership functions
    Five per input, NB NS Z PS PB, built from support points ``P0 = 0 < P1 < P2 < P3`` and
    symmetric about zero (:func:`sectorial_mfs`)::

        NB = trapmf(-inf, -inf, -P3, -P2)     shoulder: 1 for x <= -P3
        NS = trapmf(-P3,  -P2,  -P1,  0)
        Z  = trimf (-P1,   0,    P1)          triangular around zero, as Sec. 3 requires
        PS = trapmf( 0,    P1,   P2,  P3)
        PB = trapmf( P2,   P3,  inf, inf)     shoulder: 1 for x >= P3

    Adjacent functions are complementary (they sum to 1 everywhere; every x has at most two
    non-zero grades), the shoulders saturate at 1 beyond their peak ``±P3``, so ``phi`` is
    constant in an input beyond ``±P3`` (the universe bound). This is the construction of
    Calcev (1998) that paper 001 cites ("triangular or trapezoidal MFs ... around zero no
    trapezoidal"); it uses all four support points.
Rules and output
    Singleton consequents ``{-Y2, -Y1, 0, Y1, Y2}`` [N·m] for labels NB..PB, indexed by the rule
    table (rows q̃̇ NB..PB, columns q̃ NB..PB: Table 1); product inference and centre-average
    defuzzification ``sum(w y) / sum(w)`` (the denominator is 1 by complementarity).

With Table 1, whose NB/NS and PS/PB rows and columns repeat, the output depends on the inputs
only through the Z grades, so ``P2`` and ``P3`` have no effect (SEED_NOTES 001-4).

Evaluation paths
    :meth:`SectorialFuzzy.evaluate` is the reference (all 25 rules, explicit division);
    :meth:`SectorialFuzzy.compile` returns ``phi`` for the control loop. Because at most four rules
    fire and every grade is linear between consecutive breakpoints, ``phi`` is bilinear on each
    of the 8×8 cells of the breakpoint grid: ``phi = c0 + c1 u + (c2 + c3 u) v`` with ``u, v``
    the offsets from the cell corner. ``compile`` tabulates ``(c0..c3)`` once and a call is two
    ``bisect`` look-ups and four multiply-adds. Inputs must be finite.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hil.config import Table
from hil.fuzzy.takagi_sugeno import FuzzyInput, MembershipFunction, TakagiSugeno

__all__ = ["LABELS", "LEVELS", "SectorialFuzzy", "load_sectorial", "sectorial_mfs", "validate_rule_table"]

LABELS = ("NB", "NS", "Z", "PS", "PB")
"""Fuzzy-set labels, in order; also the rule-table entries."""

LEVELS = {label: level for level, label in enumerate(LABELS, start=-2)}
"""Label → signed output level: NB -2, NS -1, Z 0, PS 1, PB 2."""


def sectorial_mfs(support: Sequence[float]) -> tuple[MembershipFunction, ...]:
    """The five complementary membership functions NB NS Z PS PB.

    Parameters
    ----------
    support
        ``(P0, P1, P2, P3)`` with ``0 = P0 < P1 < P2 < P3``, in the input's unit.

    Returns
    -------
    tuple of MembershipFunction
        NB, NS, Z, PS, PB (construction in the module docstring).
    """
    _, p1, p2, p3 = (float(p) for p in support)
    inf = math.inf
    return (
        MembershipFunction("trapmf", (-inf, -inf, -p3, -p2)),
        MembershipFunction("trapmf", (-p3, -p2, -p1, 0.0)),
        MembershipFunction("trimf", (-p1, 0.0, p1)),
        MembershipFunction("trapmf", (0.0, p1, p2, p3)),
        MembershipFunction("trapmf", (p2, p3, inf, inf)),
    )


def _check_support(support: Sequence[float]) -> str | None:
    if len(support) != 4:
        return f"expected 4 support points P0..P3, got {len(support)}"
    if support[0] != 0.0:
        return f"P0 must be 0, got {support[0]!r}"
    if not all(lo < hi for lo, hi in zip(support, support[1:])):
        return f"support points must increase strictly from 0, got {list(support)}"
    return None


def _check_outputs(output: Sequence[float]) -> str | None:
    if len(output) != 3:
        return f"expected 3 output levels Y0..Y2, got {len(output)}"
    if output[0] != 0.0:
        return f"Y0 must be 0, got {output[0]!r}"
    if not all(lo < hi for lo, hi in zip(output, output[1:])):
        return f"output levels must increase strictly from 0, got {list(output)}"
    return None


def validate_rule_table(rules: Sequence[Sequence[str]]) -> str | None:
    """Why ``rules`` is not a sectorial rule table, or ``None`` if it is one.

    A sectorial table (paper 001, Sec. 3) is 5×5 of the labels NB..PB (rows q̃̇ NB..PB, columns
    q̃ NB..PB), non-decreasing left to right and top to bottom, Z at the centre, and odd:
    ``level[i][j] == -level[4-i][4-j]``.
    """
    if len(rules) != 5 or any(len(row) != 5 for row in rules):
        return f"expected 5 rows of 5 labels, got {[len(row) for row in rules]} entries per row"
    for i, row in enumerate(rules):
        for j, label in enumerate(row):
            if label not in LEVELS:
                return f"row {i}, column {j}: {label!r} is not one of {', '.join(LABELS)}"
    level = [[LEVELS[label] for label in row] for row in rules]
    if level[2][2] != 0:
        return f"the centre rule (Z, Z) must be Z, got {rules[2][2]}"
    for i in range(5):
        for j in range(5):
            if j < 4 and level[i][j] > level[i][j + 1]:
                return f"row {i} decreases from column {j} to {j + 1} ({rules[i][j]} > {rules[i][j + 1]})"
            if i < 4 and level[i][j] > level[i + 1][j]:
                return f"column {j} decreases from row {i} to {i + 1} ({rules[i][j]} > {rules[i + 1][j]})"
            if level[i][j] != -level[4 - i][4 - j]:
                return (
                    f"not odd-symmetric: row {i}, column {j} is {rules[i][j]} but its mirror is {rules[4 - i][4 - j]}"
                )
    return None


@dataclass(frozen=True)
class SectorialFuzzy:
    """One joint's sectorial fuzzy map ``phi(q̃ [deg], q̃̇ [deg/s]) -> torque [N·m]``.

    Attributes
    ----------
    error_support_deg
        ``(P_{1,0}, ..., P_{1,3})`` [deg] of the position-error input, ``0 = P0 < P1 < P2 < P3``.
    rate_support_deg_s
        ``(P_{2,0}, ..., P_{2,3})`` [deg/s] of the velocity-error input.
    output_nm
        ``(Y0, Y1, Y2)`` [N·m], ``0 = Y0 < Y1 < Y2``; the singletons are ``-Y2, -Y1, 0, Y1, Y2``.
    rules
        5×5 labels; ``rules[m][k]`` is the consequent for q̃̇ in set ``m`` and q̃ in set ``k``
        (both NB..PB), i.e. Table 1 row by row.
    """

    error_support_deg: tuple[float, float, float, float]
    rate_support_deg_s: tuple[float, float, float, float]
    output_nm: tuple[float, float, float]
    rules: tuple[tuple[str, ...], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "error_support_deg", tuple(float(p) for p in self.error_support_deg))
        object.__setattr__(self, "rate_support_deg_s", tuple(float(p) for p in self.rate_support_deg_s))
        object.__setattr__(self, "output_nm", tuple(float(y) for y in self.output_nm))
        object.__setattr__(self, "rules", tuple(tuple(row) for row in self.rules))
        problems = {
            "error_support_deg": _check_support(self.error_support_deg),
            "rate_support_deg_s": _check_support(self.rate_support_deg_s),
            "output_nm": _check_outputs(self.output_nm),
            "rules": validate_rule_table(self.rules),
        }
        for name, problem in problems.items():
            if problem:
                raise ValueError(f"{name}: {problem}")

    @property
    def singletons_nm(self) -> tuple[float, float, float, float, float]:
        """Output singletons for NB..PB [N·m]: ``(-Y2, -Y1, 0, Y1, Y2)``."""
        _, y1, y2 = self.output_nm
        return (-y2, -y1, 0.0, y1, y2)

    @property
    def max_output_nm(self) -> float:
        """The largest singleton magnitude ``Y2`` [N·m] (the bound of Property 5)."""
        return self.output_nm[-1]

    def consequent_nm(self, rate_set: int, error_set: int) -> float:
        """Singleton [N·m] of the rule (q̃̇ in set ``rate_set``, q̃ in set ``error_set``), sets 0..4."""
        return self.singletons_nm[LEVELS[self.rules[rate_set][error_set]] + 2]

    def as_takagi_sugeno(self) -> TakagiSugeno:
        """The same map as an order-0 :class:`TakagiSugeno` system of (q̃ [deg], q̃̇ [deg/s])."""
        return TakagiSugeno(
            (
                FuzzyInput("q_err_deg", sectorial_mfs(self.error_support_deg)),
                FuzzyInput("dq_err_deg_s", sectorial_mfs(self.rate_support_deg_s)),
            ),
            0,
            tuple((self.consequent_nm(m, k),) for k in range(5) for m in range(5)),
        )

    def evaluate(self, q_err_deg: float, dq_err_deg_s: float) -> float:
        """Reference evaluation: all 25 rules, product inference, centre average.

        Parameters
        ----------
        q_err_deg
            Position error q̃ [deg].
        dq_err_deg_s
            Velocity error q̃̇ [deg/s].

        Returns
        -------
        float
            Torque [N·m].
        """
        error_grades = [mf(q_err_deg) for mf in sectorial_mfs(self.error_support_deg)]
        rate_grades = [mf(dq_err_deg_s) for mf in sectorial_mfs(self.rate_support_deg_s)]
        numerator = 0.0
        total = 0.0
        for m, rate_grade in enumerate(rate_grades):
            for k, error_grade in enumerate(error_grades):
                weight = error_grade * rate_grade
                numerator += weight * self.consequent_nm(m, k)
                total += weight
        return numerator / total

    def evaluate_many(self, q_err_deg: ArrayLike, dq_err_deg_s: ArrayLike) -> NDArray[np.float64]:
        """Vectorised :meth:`evaluate`; inputs broadcast to a common shape, output of that shape."""
        return self.as_takagi_sugeno().evaluate_many([q_err_deg, dq_err_deg_s])

    def compile(self) -> Callable[[float, float], float]:
        """The fast scalar path ``phi(q_err_deg, dq_err_deg_s) -> torque_nm``.

        Returns
        -------
        callable
            Equal to :meth:`evaluate` up to rounding (tested to 1e-12).
        """
        error_mfs = sectorial_mfs(self.error_support_deg)
        rate_mfs = sectorial_mfs(self.rate_support_deg_s)
        error_knots = _knots(error_mfs)
        rate_knots = _knots(rate_mfs)
        error_cells = [_pieces(error_mfs, cell) for cell in _cells(error_knots)]
        rate_cells = [_pieces(rate_mfs, cell) for cell in _cells(rate_knots)]
        table: list[tuple[tuple[float, ...], ...]] = []
        for error_lo, error_pieces in error_cells:
            row = []
            for rate_lo, rate_pieces in rate_cells:
                c = [0.0, 0.0, 0.0, 0.0]
                for k, (ev, es) in enumerate(error_pieces):
                    for m, (rv, rs) in enumerate(rate_pieces):
                        y = self.consequent_nm(m, k)
                        c[0] += y * ev * rv
                        c[1] += y * es * rv
                        c[2] += y * ev * rs
                        c[3] += y * es * rs
                row.append((error_lo, rate_lo, *c))
            table.append(tuple(row))
        cells = tuple(table)
        find = bisect.bisect_right

        def phi(q_err_deg: float, dq_err_deg_s: float) -> float:
            e0, r0, c0, c1, c2, c3 = cells[find(error_knots, q_err_deg)][find(rate_knots, dq_err_deg_s)]
            u = q_err_deg - e0
            return c0 + c1 * u + (c2 + c3 * u) * (dq_err_deg_s - r0)

        return phi


def _knots(mfs: Sequence[MembershipFunction]) -> tuple[float, ...]:
    return tuple(sorted({k for mf in mfs for k in (mf.knots() or ())}))


def _cells(knots: Sequence[float]) -> list[tuple[float, float]]:
    edges = [-math.inf, *knots, math.inf]
    return list(zip(edges[:-1], edges[1:]))


def _pieces(mfs: Sequence[MembershipFunction], cell: tuple[float, float]) -> tuple[float, list[tuple[float, float]]]:
    """Cell origin and each grade's (value at origin, slope) on the cell; checks complementarity."""
    lo, hi = cell
    if math.isinf(lo):
        origin = hi
        pieces = [(mf(hi - 1.0), 0.0) for mf in mfs]
    elif math.isinf(hi):
        origin = lo
        pieces = [(mf(lo), 0.0) for mf in mfs]
    else:
        origin = lo
        pieces = [(mf(lo), (mf(hi) - mf(lo)) / (hi - lo)) for mf in mfs]
    total = math.fsum(v for v, _ in pieces)
    slope = math.fsum(s for _, s in pieces)
    if abs(total - 1.0) > 1e-12 or abs(slope) > 1e-12 * (1.0 + max(abs(s) for _, s in pieces)):
        raise AssertionError(f"membership functions not complementary on {cell}")  # construction bug
    return origin, pieces


# -- configuration ---------------------------------------------------------------------------


def load_sectorial(table: Table) -> tuple[SectorialFuzzy, ...]:
    """Read the ``[sfc]`` table of a controller config.

    Expected keys: ``rules`` (5×5 labels, Table 1 row by row: rows q̃̇ NB..PB, columns q̃ NB..PB)
    and ``[sfc.joint1]``, ``[sfc.joint2]``, ... (consecutive from 1), each with
    ``error_support_deg`` (4 numbers), ``rate_support_deg_s`` (4) and ``output_nm`` (3).

    Parameters
    ----------
    table
        The ``sfc`` table (e.g. ``load_toml(path).table("sfc")``).

    Returns
    -------
    tuple of SectorialFuzzy
        One per joint, joint 1 first.

    Raises
    ------
    ConfigError
        Naming the file and the dotted key, for unknown or missing keys, support points not
        strictly increasing from 0, outputs not strictly increasing from 0, or a rule table that
        is not 5×5 of NB..PB, monotone, Z at the centre and odd-symmetric.
    """
    rules = table.string_rows("rules")
    problem = validate_rule_table(rules)
    if problem:
        raise table.error("rules", problem)
    joint_keys = [key for key in table.keys() if key.startswith("joint")]
    expected = [f"joint{k}" for k in range(1, len(joint_keys) + 1)]
    if not joint_keys:
        raise table.error("joint1", "missing key")
    if sorted(joint_keys) != sorted(expected):
        stray = sorted(set(joint_keys) - set(expected))
        raise table.error(stray[0] if stray else expected[-1], f"joint tables must be joint1..joint{len(expected)}")
    joints = []
    for key in expected:
        joint = table.table(key)
        error_support = joint.numbers("error_support_deg", 4)
        rate_support = joint.numbers("rate_support_deg_s", 4)
        output = joint.numbers("output_nm", 3)
        for name, message in (
            ("error_support_deg", _check_support(error_support)),
            ("rate_support_deg_s", _check_support(rate_support)),
            ("output_nm", _check_outputs(output)),
        ):
            if message:
                raise joint.error(name, message)
        joint.finish()
        joints.append(SectorialFuzzy(error_support, rate_support, output, rules))  # type: ignore[arg-type]
    table.finish()
    return tuple(joints)
