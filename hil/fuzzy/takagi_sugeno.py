"""Takagi–Sugeno fuzzy inference: reference, vectorised and compiled evaluation.

A :class:`TakagiSugeno` system has one or more inputs, each with a list of membership
functions, and one rule for every combination of the inputs' membership functions (the full
grid, first input slowest: rules ``a1r1, a1r2, a1r3, a2r1, ...``, the order of Tables 7–14 of
paper 000). Rule ``k`` fires with the product of its antecedents' grades, ``w_k``, and outputs

* order 0: ``z_k = r_k`` (consequent row ``(r,)``),
* order 1: ``z_k = p_1 x_1 + p_2 x_2 + ... + r_k`` (consequent row ``(p_1, ..., p_n, r)``; for the
  maps of paper 000 that is ``p_angle·angle + p_radius·radius + r``, SEED_NOTES 000-4).

The output is the weighted average ``sum(w z) / sum(w)``. Where no rule fires (``sum(w) == 0``,
possible with trimf/trapmf outside their support) the output is undefined and every evaluation
path raises :class:`FuzzyDomainError` naming the inputs.

Three evaluation paths give the same values (tested to 1e-12):

:meth:`TakagiSugeno.evaluate`
    The reference: a direct transcription of the definition above.
:meth:`TakagiSugeno.evaluate_many`
    numpy, for grids and fitting.
:meth:`TakagiSugeno.compile`
    A plain Python function for the control loop. It is produced by a small code generator
    (:func:`generate_source`) whose output is ``exec``'d once: the parameters become float
    literals, the membership functions are unrolled, and the rule sum is factorised by input
    (``sum_i a_i (sum_j r_j z_ij)`` over ``(sum_i a_i)(sum_j r_j)``), so a call allocates nothing
    but its result. Two strategies exist:

    ``"unrolled"``
        membership functions and rules written out (any kind, order 0 or 1).
    ``"piecewise"``
        for order-0 systems of one or two inputs whose membership functions are all continuous
        and piecewise linear (trimf with ``a < b < c``, trapmf with non-vertical sides). Between
        consecutive breakpoints every grade is linear, so the output is *exactly* a ratio of
        (bi)linear functions; the generator tabulates those coefficients per cell, and a call is a
        ``bisect`` per input, one tuple unpack and a handful of float operations. The table is
        exact on the breakpoints and everywhere else up to rounding, not an interpolation. Where
        the grades of every input sum to exactly 1 on every cell (complementary membership
        functions, as in the sectorial controller), the denominator is 1 and is left out.

    ``"auto"`` picks ``"piecewise"`` where it applies and ``"unrolled"`` otherwise; the generated
    source is kept on the function as ``__fuzzy_source__``. Every number the source embeds, as a
    literal or in a table, must be finite: the generator raises :class:`GenerationError` (a
    ``ValueError``) otherwise, and refuses argument names that are not plain identifiers.
"""

from __future__ import annotations

import bisect
import itertools
import keyword
import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hil.fuzzy.membership import KINDS, validate_params

__all__ = [
    "FuzzyDomainError",
    "FuzzyInput",
    "GenerationError",
    "MembershipFunction",
    "TakagiSugeno",
    "STRATEGIES",
    "compile_systems",
    "generate_source",
]

STRATEGIES = ("auto", "unrolled", "piecewise")


class FuzzyDomainError(ValueError):
    """No rule fires: the inputs lie outside the support of the membership functions.

    Parameters
    ----------
    inputs
        Input name → value of the offending evaluation.
    """

    def __init__(self, inputs: dict[str, float]) -> None:
        self.inputs = dict(inputs)
        values = ", ".join(f"{name}={value!r}" for name, value in self.inputs.items())
        super().__init__(f"no fuzzy rule fires at {values} (outside the domain of the membership functions)")


class GenerationError(ValueError):
    """A system cannot be turned into source: a number it needs is not finite.

    Parameters
    ----------
    system
        Index of the offending system in the ``systems`` passed to :func:`generate_source`.
    detail
        What is wrong with it.
    """

    def __init__(self, system: int, detail: str) -> None:
        self.system = system
        self.detail = detail
        super().__init__(f"system {system}: {detail}")


# -- data ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MembershipFunction:
    """One input membership function.

    Attributes
    ----------
    kind
        ``"trimf"``, ``"trapmf"`` or ``"gbellmf"`` (MATLAB definitions, see
        :mod:`hil.fuzzy.membership`).
    params
        The parameters in MATLAB's order, in the unit of the input.
    """

    kind: str
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        params = tuple(float(p) for p in self.params)
        validate_params(self.kind, params)
        object.__setattr__(self, "params", params)

    def __call__(self, x: float) -> float:
        """Grade of one value."""
        return KINDS[self.kind].scalar(x, self.params)

    def grade_array(self, x: ArrayLike) -> NDArray[np.float64]:
        """Grades of an array of values (same shape)."""
        return KINDS[self.kind].array(x, self.params)

    def knots(self) -> tuple[float, ...] | None:
        """Finite breakpoints if the function is continuous and piecewise linear, else ``None``."""
        return _PWL_KNOTS[self.kind](self.params)


@dataclass(frozen=True)
class FuzzyInput:
    """One input variable and its membership functions.

    Attributes
    ----------
    name
        The variable's name (used in error messages and config files).
    mfs
        Its membership functions, in rule order.
    """

    name: str
    mfs: tuple[MembershipFunction, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "mfs", tuple(self.mfs))
        if not self.mfs:
            raise ValueError(f"input {self.name!r} has no membership functions")


@dataclass(frozen=True)
class TakagiSugeno:
    """A Takagi–Sugeno system with product AND and weighted-average output.

    Attributes
    ----------
    inputs
        The inputs; the rules are their full grid, first input slowest.
    order
        0 (constant consequents) or 1 (linear consequents).
    consequents
        One row per rule: ``(r,)`` for order 0, ``(p_1, ..., p_n, r)`` for order 1.
    """

    inputs: tuple[FuzzyInput, ...]
    order: int
    consequents: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "consequents", tuple(tuple(float(v) for v in row) for row in self.consequents))
        if not self.inputs:
            raise ValueError("a Takagi-Sugeno system needs at least one input")
        if self.order not in (0, 1):
            raise ValueError(f"order must be 0 or 1, got {self.order!r}")
        if len(self.consequents) != self.n_rules:
            raise ValueError(f"expected {self.n_rules} consequent rows (one per rule), got {len(self.consequents)}")
        for index, row in enumerate(self.consequents):
            if len(row) != self.row_width:
                raise ValueError(f"consequent row {index}: expected {self.row_width} numbers, got {len(row)}")
            if not all(math.isfinite(v) for v in row):
                raise ValueError(f"consequent row {index}: numbers must be finite, got {list(row)}")

    @property
    def n_rules(self) -> int:
        """Number of rules, the product of the inputs' MF counts."""
        return math.prod(len(inp.mfs) for inp in self.inputs)

    @property
    def row_width(self) -> int:
        """Width of a consequent row: 1 for order 0, ``n_inputs + 1`` for order 1."""
        return 1 if self.order == 0 else len(self.inputs) + 1

    # -- reference --------------------------------------------------------------------------
    def evaluate(self, *inputs: float) -> float:
        """Reference evaluation at one point.

        Parameters
        ----------
        *inputs
            One value per input, in the order of :attr:`inputs`.

        Returns
        -------
        float
            ``sum(w z) / sum(w)``.

        Raises
        ------
        FuzzyDomainError
            When no rule fires.
        """
        if len(inputs) != len(self.inputs):
            raise TypeError(f"expected {len(self.inputs)} inputs, got {len(inputs)}")
        grades = [[mf(x) for mf in inp.mfs] for inp, x in zip(self.inputs, inputs)]
        numerator = 0.0
        total = 0.0
        for rule, combo in enumerate(itertools.product(*grades)):
            weight = math.prod(combo)
            row = self.consequents[rule]
            z = row[-1] + sum(p * x for p, x in zip(row[:-1], inputs))
            numerator += weight * z
            total += weight
        if total == 0.0:
            raise FuzzyDomainError(self._named(inputs))
        return numerator / total

    def evaluate_many(self, arrays: Sequence[ArrayLike]) -> NDArray[np.float64]:
        """Vectorised evaluation.

        Parameters
        ----------
        arrays
            One array per input, broadcastable to a common shape ``S``.

        Returns
        -------
        numpy.ndarray
            Outputs, shape ``S``.

        Raises
        ------
        FuzzyDomainError
            When no rule fires at some point (the first such point is named).
        """
        if len(arrays) != len(self.inputs):
            raise TypeError(f"expected {len(self.inputs)} input arrays, got {len(arrays)}")
        xs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
        grades = [[mf.grade_array(x) for mf in inp.mfs] for inp, x in zip(self.inputs, xs)]
        numerator = np.zeros(xs[0].shape)
        total = np.zeros(xs[0].shape)
        for rule, combo in enumerate(itertools.product(*grades)):
            weight = np.prod(np.stack(combo), axis=0)
            row = self.consequents[rule]
            z = row[-1] + sum((p * x for p, x in zip(row[:-1], xs)), np.zeros(xs[0].shape))
            numerator += weight * z
            total += weight
        dead = total == 0.0
        if np.any(dead):
            first = tuple(int(i) for i in np.argwhere(dead)[0])
            raise FuzzyDomainError(self._named([float(x[first]) for x in xs]))
        return numerator / total

    def _named(self, values: Sequence[float]) -> dict[str, float]:
        return {inp.name: float(x) for inp, x in zip(self.inputs, values)}

    # -- compiled ---------------------------------------------------------------------------
    def compile(self, strategy: str = "auto") -> Callable[..., float]:
        """A fast scalar evaluator ``f(x1[, x2, ...]) -> float``.

        Parameters
        ----------
        strategy
            ``"auto"``, ``"unrolled"`` or ``"piecewise"`` (see the module docstring).

        Returns
        -------
        callable
            Positional arguments in the order of :attr:`inputs`; raises
            :class:`FuzzyDomainError` where no rule fires. The generated source is available as
            ``f.__fuzzy_source__``.
        """
        arguments = tuple(f"x{k}" for k in range(len(self.inputs)))
        names = tuple(inp.name for inp in self.inputs)
        return compile_systems([self], [arguments], arguments, "{0}", strategy, names)

    def supports_piecewise(self) -> bool:
        """Whether the exact piecewise-rational strategy applies (order 0, <= 2 inputs, PWL MFs)."""
        return (
            self.order == 0
            and len(self.inputs) <= 2
            and all(mf.knots() is not None for inp in self.inputs for mf in inp.mfs)
        )


# -- breakpoints of the piecewise-linear kinds --------------------------------------------------


def _trimf_knots(params: tuple[float, ...]) -> tuple[float, ...] | None:
    a, b, c = params
    return (a, b, c) if a < b < c else None


def _trapmf_knots(params: tuple[float, ...]) -> tuple[float, ...] | None:
    a, b, c, d = params
    left_ok = a < b or a == b == -math.inf
    right_ok = c < d or c == d == math.inf
    if not (left_ok and right_ok):
        return None
    return tuple(p for p in params if math.isfinite(p))


_PWL_KNOTS: dict[str, Callable[[tuple[float, ...]], tuple[float, ...] | None]] = {
    "trimf": _trimf_knots,
    "trapmf": _trapmf_knots,
    "gbellmf": lambda params: None,
}


# -- code generation ---------------------------------------------------------------------------
#
# Each generator below appends source lines that assign one membership grade to a local
# variable. Float parameters are embedded with repr(), which round-trips exactly, and every
# division is by the same float difference the scalar functions in membership.py compute, so
# the generated code agrees with them to the last bit wherever the formulas coincide.


def _lit(value: float) -> str:
    """``value`` as a source literal; repr() of inf or nan would be a name, not a number."""
    if not math.isfinite(value):
        raise ValueError(f"the generated code would need the non-finite number {value!r}")
    return f"({value!r})"


def _trimf_lines(p: tuple[float, ...], x: str, out: str) -> list[str]:
    a, b, c = p
    if a < b < c:
        expr = f"({x} - {_lit(a)}) / {_lit(b - a)} if {x} < {_lit(b)} else ({_lit(c)} - {x}) / {_lit(c - b)}"
    elif a == b < c:  # vertical left edge: 1 at x == b, 0 left of it
        expr = f"({_lit(c)} - {x}) / {_lit(c - b)} if {x} >= {_lit(b)} else 0.0"
    elif a < b == c:  # vertical right edge
        expr = f"({x} - {_lit(a)}) / {_lit(b - a)} if {x} <= {_lit(b)} else 0.0"
    else:  # a == b == c: a single point
        return [f"{out} = 1.0 if {x} == {_lit(b)} else 0.0"]
    return [f"{out} = {expr}", f"if {out} < 0.0: {out} = 0.0"]


def _trapmf_lines(p: tuple[float, ...], x: str, out: str) -> list[str]:
    a, b, c, d = p
    rise = f"({x} - {_lit(a)}) / {_lit(b - a)}" if a < b else "0.0"
    fall = f"({_lit(d)} - {x}) / {_lit(d - c)}" if c < d else "0.0"
    # (condition, value) branches; open shoulders (b = -inf, c = inf) drop theirs.
    branches = [(f"{x} < {_lit(b)}", rise)] if b != -math.inf else []
    if c != math.inf:
        branches.append((f"{x} <= {_lit(c)}", "1.0"))
        otherwise = fall
    else:
        otherwise = "1.0"
    expr = otherwise
    for condition, value in reversed(branches):
        expr = f"{value} if {condition} else ({expr})"
    return [f"{out} = {expr}", f"if {out} < 0.0: {out} = 0.0"]


def _gbellmf_lines(p: tuple[float, ...], x: str, out: str) -> list[str]:
    a, b, c = p
    # |(x - c)/a|^(2b) written as ((x - c)^2 / a^2)^b: one multiply instead of abs().
    return [f"{out} = {x} - {_lit(c)}", f"{out} = 1.0 / (1.0 + ({out} * {out} * {_lit(1.0 / (a * a))}) ** {_lit(b)})"]


_MF_LINES: dict[str, Callable[[tuple[float, ...], str, str], list[str]]] = {
    "trimf": _trimf_lines,
    "trapmf": _trapmf_lines,
    "gbellmf": _gbellmf_lines,
}


def _unrolled(ts: TakagiSugeno, variables: Sequence[str], tag: str) -> tuple[list[str], str, str]:
    """Lines computing the grades, and the numerator and denominator expressions."""
    lines: list[str] = []
    grade_names: list[list[str]] = []
    for k, (inp, x) in enumerate(zip(ts.inputs, variables)):
        names = [f"{tag}_m{k}_{i}" for i in range(len(inp.mfs))]
        for i, (mf, name) in enumerate(zip(inp.mfs, names)):
            try:
                lines += _MF_LINES[mf.kind](mf.params, x, name)
            except ValueError as error:
                where = f"input {inp.name!r}, membership function {i} ({mf.kind} {list(mf.params)})"
                raise ValueError(f"{where}: {error}") from None
        grade_names.append(names)

    def consequent(rule: int) -> str:
        row = ts.consequents[rule]
        terms = [f"{_lit(p)} * {x}" for p, x in zip(row[:-1], variables)] + [_lit(row[-1])]
        return terms[0] if len(terms) == 1 else "(" + " + ".join(terms) + ")"

    # sum over the grid, factorised by input: sum_i m0_i * (sum_j m1_j * (... z_ij...))
    def nested(level: int, rule_base: int, stride: int) -> str:
        names = grade_names[level]
        inner_stride = stride // len(names)
        if level == len(grade_names) - 1:
            parts = [f"{name} * {consequent(rule_base + i)}" for i, name in enumerate(names)]
        else:
            parts = [
                f"{name} * ({nested(level + 1, rule_base + i * inner_stride, inner_stride)})"
                for i, name in enumerate(names)
            ]
        return " + ".join(parts)

    numerator = nested(0, 0, ts.n_rules)
    denominator = " * ".join("(" + " + ".join(names) + ")" for names in grade_names)
    return lines, numerator, denominator


def _linear_piece(mf: MembershipFunction, lo: float, hi: float) -> tuple[float, float]:
    """(grade at lo, slope) of a continuous PWL grade on [lo, hi]; hi may be ±inf (slope 0)."""
    if math.isinf(lo):  # the cell left of every breakpoint: constant
        return mf(hi - (1.0 + abs(hi))), 0.0
    value = mf(lo)
    if math.isinf(hi):
        return value, 0.0
    return value, (mf(hi) - value) / (hi - lo)


def _cells_1d(knots: Sequence[float]) -> list[tuple[float, float]]:
    """Cells (lo, hi) in bisect_right order: (-inf, k0), [k0, k1), ..., [k_last, inf)."""
    edges = [-math.inf, *knots, math.inf]
    return list(zip(edges[:-1], edges[1:]))


def _piecewise_coefficients(ts: TakagiSugeno, cells: Sequence[tuple[float, float]]) -> list[float]:
    """Per-element coefficients on one cell (one (lo, hi) per input).

    One input: ``(alpha, beta, gamma, delta)`` with output ``(alpha + beta u)/(gamma + delta u)``.
    Two inputs: ``(n0, n1, n2, n3, p, q, s, t)`` with output
    ``(n0 + n1 u + n2 v + n3 u v) / ((p + q u)(s + t v))``; ``u, v`` are offsets from the cell's lower
    corner.
    """
    pieces = [[_linear_piece(mf, lo, hi) for mf in inp.mfs] for inp, (lo, hi) in zip(ts.inputs, cells)]
    r = [row[0] for row in ts.consequents]
    if len(pieces) == 1:
        (p0,) = pieces
        return [
            math.fsum(c * v for c, (v, _) in zip(r, p0)),
            math.fsum(c * s for c, (_, s) in zip(r, p0)),
            math.fsum(v for v, _ in p0),
            math.fsum(s for _, s in p0),
        ]
    pa, pr = pieces
    n = len(pr)

    def coef(fa: Callable[[tuple[float, float]], float], fr: Callable[[tuple[float, float]], float]) -> float:
        return math.fsum(r[i * n + j] * fa(ai) * fr(rj) for i, ai in enumerate(pa) for j, rj in enumerate(pr))

    value = lambda piece: piece[0]  # noqa: E731
    slope = lambda piece: piece[1]  # noqa: E731
    return [
        coef(value, value),
        coef(slope, value),
        coef(value, slope),
        coef(slope, slope),
        math.fsum(v for v, _ in pa),
        math.fsum(s for _, s in pa),
        math.fsum(v for v, _ in pr),
        math.fsum(s for _, s in pr),
    ]


def _cell_corner(cell: tuple[float, float]) -> float:
    lo, hi = cell
    return hi if math.isinf(lo) else lo  # the left outer cell is constant: any origin will do


def _piecewise_group(
    systems: Sequence[TakagiSugeno],
    members: Sequence[int],
    variables: Sequence[str],
    group: int,
    namespace: dict[str, Any],
) -> tuple[list[str], list[tuple[str, str | None]]]:
    """Lines evaluating a group of piecewise systems that share their input variables.

    ``members`` are the systems' indices (for their local names and errors). Returns the lines
    and, per system, its numerator and denominator expressions (``None``: the denominator is 1
    on every cell, so the division is left out).
    """
    n_inputs = len(variables)
    knots = [
        sorted({k for ts in systems for mf in ts.inputs[axis].mfs for k in (mf.knots() or ())})
        for axis in range(n_inputs)
    ]
    cells = [_cells_1d(k) for k in knots]
    cell_grid = list(itertools.product(*cells))  # first input slowest, as the table is indexed
    n_numerator = 2 if n_inputs == 1 else 4
    unit_denominator = (1.0, 0.0) * n_inputs  # (p, q[, s, t]): (p + q u)(s + t v) == 1
    columns: list[list[list[float]]] = []  # per system, per cell: its coefficients
    coefficient_names: list[list[str]] = []
    for e, ts in zip(members, systems):
        try:
            rows = [_piecewise_coefficients(ts, list(cell)) for cell in cell_grid]
            finite = all(math.isfinite(c) for row in rows for c in row)
        except (ValueError, OverflowError):  # math.fsum refuses inf - inf and overflows
            finite = False
        if not finite:
            raise GenerationError(
                e, "the piecewise table would hold a non-finite coefficient (a membership-function side too narrow?)"
            )
        if all(tuple(row[n_numerator:]) == unit_denominator for row in rows):
            rows = [row[:n_numerator] for row in rows]
        columns.append(rows)
        coefficient_names.append([f"e{e}_c{k}" for k in range(len(rows[0]))])
    lines: list[str] = []
    offsets = [f"g{group}_u{axis}" for axis in range(n_inputs)]
    unpack = ", ".join([f"g{group}_lo{axis}" for axis in range(n_inputs)] + sum(coefficient_names, []))
    for axis, knot_list in enumerate(knots):
        namespace[f"_K{group}_{axis}"] = tuple(knot_list)
    entries = [
        (*(_cell_corner(c) for c in cell), *sum((rows[n] for rows in columns), [])) for n, cell in enumerate(cell_grid)
    ]
    if n_inputs == 1:
        namespace[f"_T{group}"] = tuple(entries)
        lines.append(f"{unpack} = _T{group}[_bisect(_K{group}_0, {variables[0]})]")
    else:
        width = len(cells[1])
        namespace[f"_T{group}"] = tuple(tuple(entries[i : i + width]) for i in range(0, len(entries), width))
        lines.append(
            f"{unpack} = _T{group}[_bisect(_K{group}_0, {variables[0]})][_bisect(_K{group}_1, {variables[1]})]"
        )
    for axis in range(n_inputs):
        lines.append(f"{offsets[axis]} = {variables[axis]} - g{group}_lo{axis}")
    fractions: list[tuple[str, str | None]] = []
    for names in coefficient_names:
        if n_inputs == 1:
            u = offsets[0]
            numerator = f"{names[0]} + {names[1]} * {u}"
            denominator = f"{names[2]} + {names[3]} * {u}" if len(names) > 2 else None
        else:
            u, v = offsets
            numerator = f"{names[0]} + {names[1]} * {u} + ({names[2]} + {names[3]} * {u}) * {v}"
            denominator = None
            if len(names) > 4:
                denominator = f"({names[4]} + {names[5]} * {u}) * ({names[6]} + {names[7]} * {v})"
        fractions.append((numerator, denominator))
    return lines, fractions


# Local names of the generated code (grades, coefficients, offsets, cell corners) and its
# globals (_bisect, _T0, _K0_0, _domain_error): arguments must not shadow them.
_GENERATED_NAME = re.compile(r"_.*|[eg][0-9]+_.*")


def _check_names(systems: Sequence[TakagiSugeno], variables: Sequence[Sequence[str]], arguments: Sequence[str]) -> None:
    """Refuse argument names that would not make plain Python source (defence in depth)."""
    for name in arguments:
        if not (isinstance(name, str) and name.isidentifier()) or keyword.iskeyword(name):
            raise ValueError(f"argument name {name!r} is not a Python identifier")
        if _GENERATED_NAME.fullmatch(name):
            raise ValueError(f"argument name {name!r} may clash with the generated code's own names")
    if len(set(arguments)) != len(arguments):
        raise ValueError(f"argument names repeat: {list(arguments)}")
    if len(variables) != len(systems):
        raise ValueError(f"need the input variables of {len(systems)} systems, got {len(variables)}")
    for e, (ts, names) in enumerate(zip(systems, variables)):
        if len(names) != len(ts.inputs):
            raise ValueError(f"system {e}: {len(ts.inputs)} inputs but {len(names)} variables")
        for name in names:
            if name not in arguments:
                raise ValueError(f"system {e}: variable {name!r} is not one of the arguments {list(arguments)}")


def generate_source(
    systems: Sequence[TakagiSugeno],
    variables: Sequence[Sequence[str]],
    arguments: Sequence[str],
    result: str,
    strategy: str = "auto",
) -> tuple[str, dict[str, Any]]:
    """Source of one function evaluating several systems at once.

    Parameters
    ----------
    systems
        The systems, ``E`` of them.
    variables
        For each system, the argument names feeding its inputs, in input order.
    arguments
        The generated function's positional arguments: distinct Python identifiers, not
        starting with ``_`` and not of the form of the generated locals (``e0_...``, ``g0_...``).
    result
        ``str.format`` template of the returned expression, ``{e}`` standing for the output of
        system ``e`` (e.g. ``"(({0}, {1}), ({2}, {3}))"``).
    strategy
        ``"auto"``, ``"unrolled"`` or ``"piecewise"``; ``"piecewise"`` raises ``ValueError`` for a
        system it does not apply to.

    Returns
    -------
    source, namespace
        The source of ``def _fuzzy(<arguments>)`` and the globals it needs (tables, ``bisect``).

    Raises
    ------
    GenerationError
        When a system needs a number that is not finite (its ``system`` names which one).
    ValueError
        For an unknown strategy, a strategy that does not apply, or bad names.
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}; got {strategy!r}")
    _check_names(systems, variables, arguments)
    namespace: dict[str, Any] = {"_bisect": bisect.bisect_right}
    body: list[str] = []
    fractions: list[tuple[str, str | None] | None] = [None] * len(systems)
    groups: dict[tuple[str, ...], list[int]] = {}
    for e, ts in enumerate(systems):
        piecewise = strategy == "piecewise" or (strategy == "auto" and ts.supports_piecewise())
        if piecewise and not ts.supports_piecewise():
            raise ValueError(f"system {e}: the piecewise strategy needs order 0, <= 2 inputs and trimf/trapmf inputs")
        if piecewise:
            groups.setdefault(tuple(variables[e]), []).append(e)
        else:
            try:
                lines, numerator, denominator = _unrolled(ts, variables[e], f"e{e}")
            except ValueError as error:
                raise GenerationError(e, str(error)) from None
            body += lines
            fractions[e] = (numerator, denominator)
    for group, (group_variables, members) in enumerate(groups.items()):
        lines, group_fractions = _piecewise_group(
            [systems[e] for e in members], members, group_variables, group, namespace
        )
        body += lines
        for e, fraction in zip(members, group_fractions):
            fractions[e] = fraction
    outputs = [f"({n}) / ({d})" if d is not None else f"({n})" for n, d in fractions]  # type: ignore[misc]
    args = ", ".join(arguments)
    source = "\n".join(
        [f"def _fuzzy({args}):"]
        + [f"    {line}" for line in body]
        + [
            "    try:",
            f"        return {result.format(*outputs)}",
            "    except ZeroDivisionError:",
            f"        raise _domain_error(({args},)) from None",
            "",
        ]
    )
    return source, namespace


def compile_systems(
    systems: Sequence[TakagiSugeno],
    variables: Sequence[Sequence[str]],
    arguments: Sequence[str],
    result: str,
    strategy: str = "auto",
    input_names: Sequence[str] | None = None,
) -> Callable[..., Any]:
    """Generate, ``exec`` once, and return the evaluator described by :func:`generate_source`.

    ``input_names`` (default: ``arguments``) label the arguments in :class:`FuzzyDomainError`.
    """
    source, namespace = generate_source(systems, variables, arguments, result, strategy)
    labels = tuple(input_names or arguments)

    def domain_error(values: tuple[float, ...]) -> FuzzyDomainError:
        return FuzzyDomainError(dict(zip(labels, values)))

    namespace["_domain_error"] = domain_error
    exec(compile(source, "<hil.fuzzy generated>", "exec"), namespace)  # noqa: S102 - our own generated code
    function = namespace["_fuzzy"]
    function.__fuzzy_source__ = source
    return function  # type: ignore[no-any-return]
