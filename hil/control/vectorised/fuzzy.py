"""Fuzzy evaluators over a population: the members' compiled maps evaluated with numpy.

The control laws call fuzzy maps through generated scalar functions
(:func:`hil.fuzzy.takagi_sugeno.compile_systems`, :func:`hil.fuzzy.tabulated.tabulate`).
:func:`population_evaluator` turns the N members' functions into one that takes (N,) arrays:

``piecewise`` / ``unrolled`` generated source
    The generated source is re-used with its table look-ups ``_T[_bisect(_K, x)]`` replaced by
    numpy gathers (``searchsorted`` for a table the members share; a per-row count for members
    whose tables differ, e.g. sectorial controllers with different support points, whose tables
    are stacked). The arithmetic is the generated code's own, so a member's value equals its
    scalar function's to the last bit. Source with branches (``trimf``/``trapmf`` written out
    for ``"unrolled"`` systems) is not array-safe and goes to the scalar fallback.
tabulated maps
    The bilinear table of :func:`~hil.fuzzy.tabulated.tabulate` (read from the function's
    closure), gathered for all members at once; same arithmetic as the scalar function.
anything else
    One scalar call per member (exact, but Python per member).

Where no rule fires the generated code divides by zero; here that gives a non-finite output for
that member only (numpy does not raise), which the law turns into a non-finite torque for the
simulator to report (it asks the member's scalar law why).
"""

from __future__ import annotations

import re
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
ScalarEvaluator = Callable[..., Any]
#: Output of an evaluator: an (N,) array, or nested tuples of them (a map: ((m11, m12), (m21, m22))).
Output = Any

_LOOKUP_2D = re.compile(r"_T(\d+)\[_bisect\(_K\1_0, (\w+)\)\]\[_bisect\(_K\1_1, (\w+)\)\]")
_LOOKUP_1D = re.compile(r"_T(\d+)\[_bisect\(_K\1_0, (\w+)\)\]")
_TABLE_NAME = re.compile(r"_(T\d+|K\d+_\d)")
#: Lines of the generated function that only handle ZeroDivisionError (numpy does not raise).
_GUARD_LINES = re.compile(r"(try:|except ZeroDivisionError:|raise _domain_error\(.*\) from None)")


def _count_le(knots: Array, x: Array) -> NDArray[np.intp]:
    """``bisect.bisect_right`` per member: how many knots are ≤ x; knots (K,) shared or (N, K)."""
    if knots.ndim == 1:
        return np.searchsorted(knots, x, side="right")
    counts: NDArray[np.intp] = np.count_nonzero(knots <= x[:, None], axis=1)
    return counts


def _lookup1(table: Array, knots: Array, x: Array) -> Array:
    """Rows of a 1-input piecewise table for each member, transposed to (width, N) for unpacking."""
    i = _count_le(knots, x)
    rows = table[i] if table.ndim == 2 else table[np.arange(len(x)), i]
    return rows.T


def _lookup2(table: Array, knots0: Array, x0: Array, knots1: Array, x1: Array) -> Array:
    """Rows of a 2-input piecewise table (cells indexed by both inputs), as (width, N)."""
    i = _count_le(knots0, x0)
    j = _count_le(knots1, x1)
    rows = table[i, j] if table.ndim == 3 else table[np.arange(len(x0)), i, j]
    return rows.T


def array_source(source: str) -> str | None:
    """The generated scalar source rewritten for (N,) arrays, or None when it is not array-safe.

    Table look-ups become :func:`_lookup1` / :func:`_lookup2`; the ZeroDivisionError guard goes
    (a dead rule set gives inf/NaN instead); any branch or other use of ``_bisect`` makes the
    source unsafe.
    """
    lines = source.splitlines()
    if not lines or not lines[0].startswith("def _fuzzy("):
        return None
    body = []
    for line in lines[1:]:
        text = line.strip()
        if not text or _GUARD_LINES.fullmatch(text):
            continue
        text = _LOOKUP_2D.sub(r"_lookup2(_T\1, _K\1_0, \2, _K\1_1, \3)", text)
        text = _LOOKUP_1D.sub(r"_lookup1(_T\1, _K\1_0, \2)", text)
        if re.search(r"\bif\b|_bisect", text):
            return None
        body.append("    " + text)
    return "\n".join([lines[0], *body, ""])


def _tables(function: ScalarEvaluator) -> dict[str, Array]:
    """The tables (``_T0``, ``_K0_0``, ...) in a generated function's globals, as arrays."""
    return {
        name: np.asarray(value, dtype=float)
        for name, value in function.__globals__.items()
        if _TABLE_NAME.fullmatch(name)
    }


def _generated(functions: Sequence[ScalarEvaluator]) -> Callable[..., Output] | None:
    """One array function for members whose generated functions share one source."""
    source = array_source(getattr(functions[0], "__fuzzy_source__", ""))
    if source is None:
        return None
    first = functions[0]
    if all(f is first for f in functions):
        tables = _tables(first)
    else:
        per_member = [_tables(f) for f in functions]
        shapes = {name: table.shape for name, table in per_member[0].items()}
        if any({n: t.shape for n, t in tables.items()} != shapes for tables in per_member):
            return None
        tables = {name: np.stack([tables[name] for tables in per_member]) for name in shapes}
    namespace: dict[str, Any] = {"_lookup1": _lookup1, "_lookup2": _lookup2, **tables}
    exec(compile(source, "<hil.control.vectorised generated>", "exec"), namespace)  # noqa: S102 - our own generated code
    return namespace["_fuzzy"]  # type: ignore[no-any-return]


def _tabulated(function: ScalarEvaluator) -> Callable[..., Output] | None:
    """The bilinear table behind a :func:`hil.fuzzy.tabulated.tabulate` function, over arrays."""
    code = getattr(function, "__code__", None)
    if getattr(function, "__module__", None) != "hil.fuzzy.tabulated" or code is None or function.__closure__ is None:
        return None
    cells = dict(zip(code.co_freevars, (cell.cell_contents for cell in function.__closure__)))
    needed = ("flat", "a0", "r0", "inv_da", "inv_dr", "u_max", "v_max", "row")
    if not all(name in cells for name in needed):
        return None
    # Node n = i·n_radius + j holds its four elements (11, 12, 21, 22) in one row.
    nodes = np.asarray(cells["flat"], dtype=float).reshape(-1, 4)
    a0, r0, inv_da, inv_dr = (float(cells[k]) for k in ("a0", "r0", "inv_da", "inv_dr"))
    u_max, v_max, n_radius = float(cells["u_max"]), float(cells["v_max"]), int(cells["row"]) // 4

    def evaluate(angle_rad: Array, radius_m: Array) -> Output:
        u = (angle_rad - a0) * inv_da
        v = (radius_m - r0) * inv_dr
        u = np.where(u < 0.0, 0.0, np.where(u > u_max, u_max, u))
        v = np.where(v < 0.0, 0.0, np.where(v > v_max, v_max, v))
        i = u.astype(np.intp)
        j = v.astype(np.intp)
        fu = (u - i)[:, None]
        fv = (v - j)[:, None]
        n00 = n_radius * i + j
        w11 = fu * fv
        w10 = fu - w11
        w01 = fv - w11
        w00 = 1.0 - fu - w01
        m = w00 * nodes[n00] + w01 * nodes[n00 + 1] + w10 * nodes[n00 + n_radius] + w11 * nodes[n00 + n_radius + 1]
        return ((m[:, 0], m[:, 1]), (m[:, 2], m[:, 3]))

    return evaluate


def _scalar_loop(functions: Sequence[ScalarEvaluator]) -> Callable[..., Output]:
    """The fallback: each member's own function, one call per member; NaN where it raises."""

    def evaluate(*arrays: Array) -> Output:
        columns = [a.tolist() for a in arrays]
        values = []
        for f, args in zip(functions, zip(*columns)):
            try:
                values.append(np.asarray(f(*args), dtype=float))
            except ValueError:  # FuzzyDomainError: no rule fires for this member
                values.append(np.full(np.shape(values[0]) if values else (), np.nan))
        stacked = np.stack(values, axis=-1) if values else np.empty(0)
        return _nest(stacked)

    return evaluate


def _nest(stacked: Array) -> Output:
    """(…, N) array → the same nesting of tuples as the scalar output, leaves (N,)."""
    if stacked.ndim == 1:
        return stacked
    return tuple(_nest(part) for part in stacked)


def _kind(function: ScalarEvaluator) -> Any:
    """Members that can be evaluated together have the same kind: a generated function's source
    (tables may differ and are stacked), or the function itself."""
    source = getattr(function, "__fuzzy_source__", None)
    return ("generated", source) if source is not None else ("function", id(function))


def _one_kind(functions: Sequence[ScalarEvaluator]) -> Callable[..., Output]:
    first = functions[0]
    if all(f is first for f in functions):
        shared = _tabulated(first)
        if shared is not None:
            return shared
    generated = _generated(functions)
    return generated if generated is not None else _scalar_loop(functions)


def _scatter(parts: Sequence[tuple[NDArray[np.intp], Output]], size: int) -> Output:
    """Outputs of member subsets (index, nested output) merged into one nested output."""
    template = parts[0][1]
    if isinstance(template, tuple):
        return tuple(_scatter([(index, out[e]) for index, out in parts], size) for e in range(len(template)))
    merged = np.empty(size)
    for index, out in parts:
        merged[index] = out
    return merged


def population_evaluator(functions: Sequence[ScalarEvaluator]) -> Callable[..., Output]:
    """One evaluator for N members' scalar fuzzy functions (same inputs, same output shape).

    Parameters
    ----------
    functions
        Member k's compiled map or sectorial function; members may share one, or hold maps of
        different kinds (they are evaluated kind by kind).

    Returns
    -------
    callable
        ``f(*arrays)`` with (N,) input arrays, returning the scalar output's nesting with (N,)
        leaves; a member outside its map's rules gets a non-finite value.
    """
    functions = list(functions)
    kinds: dict[Any, list[int]] = {}
    for k, function in enumerate(functions):
        kinds.setdefault(_kind(function), []).append(k)
    if len(kinds) == 1:
        return _one_kind(functions)
    subsets = [(np.array(members), _one_kind([functions[k] for k in members])) for members in kinds.values()]

    def evaluate(*arrays: Array) -> Output:
        parts = [(index, f(*(a[index] for a in arrays))) for index, f in subsets]
        return _scatter(parts, len(functions))

    return evaluate
