"""The sectorial fuzzy controller (SFC) of paper 001 (Sec. 3, Sec. 5.2, Table 1).

Per joint, ``phi(q_err_deg, dq_err_deg_s) -> torque_nm`` maps the position error ``x1 = q̃`` [deg]
and the velocity error ``x2 = q̃̇`` [deg/s] to a torque [N·m] (SEED_NOTES 001-3,4).

Membership functions
    Five per input, NB NS Z PS PB, built from the support points ``P0 = 0 < P1 < P2 < P3`` and
    symmetric about zero (:func:`sectorial_mfs`)::

        NB = trapmf(-inf, -inf, -P3, -P2)     shoulder: 1 for x <= -P3
        NS = trapmf(-P3,  -P2,  -P1,  0)
        Z  = trimf (-P1,   0,    P1)
        PS = trapmf( 0,    P1,   P2,  P3)
        PB = trapmf( P2,   P3,  inf, inf)     shoulder: 1 for x >= P3

    The five grades sum to 1 for every x and at most two of them, of adjacent sets, are non-zero
    (complementary, as Sec. 3 requires); the function around zero, Z, is a triangle (Sec. 3: "around
    zero no trapezoidal or similar MFs can be used"); beyond ±P3 only a shoulder is non-zero.

    **Deviation.** SEED_NOTES 001-4 and the issue ask for "5 complementary triangular MFs"; here NS
    and PS are trapezoids (and NB, PB open trapezoids, as shoulders are in any construction).
    Why: paper 001 gives four support values P_{k,0..3} per input and speaks of "triangular or
    trapezoidal MFs, which we are using in this paper"; the shapes themselves are in its Figs. 3–4,
    of which the text we have holds only the captions. Triangles leave P3 without a role
    (Z = trimf(-P1, 0, P1), PS = trimf(0, P1, P2), PB rising from P1 to P2, mirrored for NS, NB);
    the trapezoids use all four points. With Table 1 the choice does not change ``phi`` at all
    (next paragraph; ``tests/fuzzy/test_sectorial.py`` compares both constructions on a grid).
Rules and output
    Singleton consequents ``{-Y2, -Y1, 0, Y1, Y2}`` [N·m] for labels NB..PB, indexed by the rule
    table (rows q̃̇ NB..PB, columns q̃ NB..PB: Table 1); product inference and centre-average
    defuzzification ``sum(w y) / sum(w)`` (the denominator is 1 by complementarity).

With Table 1, whose NB/NS and PS/PB rows and columns repeat, the consequent of a rule depends only
on whether each input's set is negative (NB, NS), Z or positive (PS, PB); since the grades of NB
and NS sum to ``1 - Z`` for negative inputs (PS and PB for positive ones), ``phi`` depends on the
inputs only through their Z grades and their signs. So ``P2`` and ``P3`` have no effect
(SEED_NOTES 001-4), and ``phi`` is constant in an input beyond ±P1.

Evaluation paths
    :meth:`SectorialFuzzy.evaluate` is the reference (all 25 rules, explicit division);
    :meth:`SectorialFuzzy.compile` returns ``phi`` for the control loop: the generic exact piecewise
    evaluator of :mod:`hil.fuzzy.takagi_sugeno` (strategy ``"piecewise"``) applied to
    :meth:`SectorialFuzzy.as_takagi_sugeno`. Every grade is linear between consecutive
    breakpoints, so ``phi`` is bilinear on each of the 8×8 cells of the breakpoint grid,
    ``phi = c0 + c1 u + (c2 + c3 u) v`` with ``u, v`` the offsets from the cell corner. The
    denominator is 1 by complementarity; where its tabulated coefficients come out exactly 1 (as
    for both configured joints) the generator leaves the division out, and a call is two
    ``bisect`` look-ups and four multiply-adds. Inputs must be finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hil.fuzzy.takagi_sugeno import FuzzyInput, MembershipFunction, TakagiSugeno
from hil_common.config import Table

__all__ = ["LABELS", "LEVELS", "SectorialFuzzy", "load_sectorial", "sectorial_mfs", "validate_rule_table"]

LABELS = ("NB", "NS", "Z", "PS", "PB")
"""Fuzzy-set labels, in order; also the rule-table entries."""

LEVELS = {label: level for level, label in enumerate(LABELS, start=-2)}
"""Label → signed output level: NB -2, NS -1, Z 0, PS 1, PB 2."""


def sectorial_mfs(support: Sequence[float]) -> tuple[MembershipFunction, ...]:
    """The five complementary membership functions NB NS Z PS PB (NS, PS trapezoids: module docstring).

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
            The generated exact piecewise evaluator of :meth:`as_takagi_sugeno` (arguments
            positional); equal to :meth:`evaluate` up to rounding (tested to 1e-12).
        """
        return self.as_takagi_sugeno().compile("piecewise")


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
