"""Takagi–Sugeno systems: reference, vectorised and compiled paths against a direct formula."""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
import skfuzzy

from hil.fuzzy import takagi_sugeno
from hil.fuzzy.takagi_sugeno import (
    FuzzyDomainError,
    FuzzyInput,
    GenerationError,
    MembershipFunction,
    TakagiSugeno,
    generate_source,
)

RNG = np.random.default_rng(7)
MF = MembershipFunction

SKF = {
    "trimf": lambda x, p: skfuzzy.trimf(x, np.array(p)),
    "trapmf": lambda x, p: skfuzzy.trapmf(x, np.array(p)),
    "gbellmf": lambda x, p: skfuzzy.gbellmf(x, *p),
}

ANGLE_GBELL = FuzzyInput(
    "angle",
    (
        MF("gbellmf", (0.3975, 1.9997, 0.0036)),
        MF("gbellmf", (0.3963, 1.9994, 0.7857)),
        MF("gbellmf", (0.3978, 1.9997, 1.5670)),
    ),
)
RADIUS_GBELL = FuzzyInput(
    "radius",
    (
        MF("gbellmf", (0.0749, 2.0, 0.3178)),
        MF("gbellmf", (0.0854, 2.0002, 0.4194)),
        MF("gbellmf", (0.0141, 1.9995, 0.5366)),
    ),
)
ANGLE_TRI = FuzzyInput(
    "angle",
    (
        MF("trimf", (-0.7853, -0.0015, 0.7879)),
        MF("trimf", (0.0011, 0.7846, 1.5702)),
        MF("trimf", (0.7844, 1.5716, 2.3561)),
    ),
)
RADIUS_TRI = FuzzyInput("radius", (MF("trimf", (0.0980, 0.4314, 0.4919)), MF("trimf", (0.2434, 0.5454, 0.6949))))
RADIUS_MIXED = FuzzyInput(
    "radius", (MF("trapmf", (0.1, 0.2, 0.35, 0.45)), MF("trimf", (0.3, 0.3, 0.6)), MF("gbellmf", (0.05, 1.5, 0.5)))
)


def _rows(n_rules: int, width: int) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(row) for row in RNG.uniform(-10.0, 10.0, (n_rules, width)))


SYSTEMS = {
    "1in-order0-tri": TakagiSugeno((ANGLE_TRI,), 0, _rows(3, 1)),
    "1in-order1-gbell": TakagiSugeno((ANGLE_GBELL,), 1, _rows(3, 2)),
    "2in-order0-tri": TakagiSugeno((ANGLE_TRI, RADIUS_TRI), 0, _rows(6, 1)),
    "2in-order1-gbell": TakagiSugeno((ANGLE_GBELL, RADIUS_GBELL), 1, _rows(9, 3)),
    "2in-order0-mixed": TakagiSugeno((ANGLE_TRI, RADIUS_MIXED), 0, _rows(9, 1)),
    "2in-order1-mixed": TakagiSugeno((ANGLE_GBELL, RADIUS_MIXED), 1, _rows(9, 3)),
    "3in-order1-mixed": TakagiSugeno(
        (
            ANGLE_TRI,
            RADIUS_GBELL,
            FuzzyInput("z", (MF("trapmf", (-2.0, -1.0, 0.0, 0.5)), MF("gbellmf", (0.5, 1.0, 0.7)))),
        ),
        1,
        _rows(18, 4),
    ),
}


def direct(ts: TakagiSugeno, xs: list[np.ndarray]) -> np.ndarray:
    """sum(w z)/sum(w) written out with skfuzzy grades and explicit rule enumeration."""
    grades = [np.array([SKF[mf.kind](x, mf.params) for mf in inp.mfs]) for inp, x in zip(ts.inputs, xs)]
    consequents = np.array(ts.consequents)
    numerator = np.zeros_like(xs[0])
    total = np.zeros_like(xs[0])
    for rule, index in enumerate(itertools.product(*(range(len(inp.mfs)) for inp in ts.inputs))):
        w = np.prod([g[i] for g, i in zip(grades, index)], axis=0)
        row = consequents[rule]
        z = row[-1] + sum(p * x for p, x in zip(row[:-1], xs)) if ts.order == 1 else np.full_like(xs[0], row[0])
        numerator += w * z
        total += w
    return numerator / total


def _inputs(ts: TakagiSugeno, n: int = 400) -> list[np.ndarray]:
    ranges = {"angle": (0.0, math.pi / 2), "radius": (0.295, 0.495), "z": (-1.5, 1.5)}
    xs = [RNG.uniform(*ranges[inp.name], n) for inp in ts.inputs]
    # also the breakpoints inside the range, where the piecewise strategy must be exact
    knots = [
        np.array([k for mf in inp.mfs for k in (mf.knots() or ()) if ranges[inp.name][0] <= k <= ranges[inp.name][1]])
        for inp in ts.inputs
    ]
    if all(len(k) for k in knots):
        grid = np.meshgrid(*knots)
        xs = [np.concatenate([x, g.ravel()]) for x, g in zip(xs, grid)]
    return xs


def _close(actual: np.ndarray, expected: np.ndarray) -> None:
    np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", SYSTEMS)
def test_reference_and_vectorised_match_direct_formula(name: str) -> None:
    ts = SYSTEMS[name]
    xs = _inputs(ts)
    expected = direct(ts, xs)
    _close(ts.evaluate_many(xs), expected)
    _close(np.array([ts.evaluate(*p) for p in zip(*xs)]), expected)


@pytest.mark.parametrize("strategy", ["auto", "unrolled", "piecewise"])
@pytest.mark.parametrize("name", SYSTEMS)
def test_compiled_matches_reference(name: str, strategy: str) -> None:
    ts = SYSTEMS[name]
    if strategy == "piecewise" and not ts.supports_piecewise():
        with pytest.raises(ValueError, match="piecewise"):
            ts.compile(strategy)
        return
    f = ts.compile(strategy)
    xs = _inputs(ts)
    reference = np.array([ts.evaluate(*p) for p in zip(*xs)])
    _close(np.array([f(*(float(v) for v in p)) for p in zip(*xs)]), reference)


def test_auto_strategy_choice() -> None:
    assert SYSTEMS["2in-order0-tri"].supports_piecewise()
    assert "_bisect" in SYSTEMS["2in-order0-tri"].compile().__fuzzy_source__
    assert not SYSTEMS["2in-order0-mixed"].supports_piecewise()  # degenerate trimf, gbellmf
    assert "_bisect" not in SYSTEMS["2in-order0-mixed"].compile().__fuzzy_source__
    assert not SYSTEMS["1in-order1-gbell"].supports_piecewise()


def test_rule_order_first_input_slowest() -> None:
    """Rule k = (i, j) with k = i * n_radius + j, as Tables 7-14 list a1r1, a1r2, ..."""
    consequents = tuple((float(k),) for k in range(6))
    ts = TakagiSugeno((ANGLE_TRI, RADIUS_TRI), 0, consequents)
    # at an apex of a2 and r1 only that pair fires strongly; pick points where one MF per input is 1
    a2_apex, r1_apex = 0.7846, 0.4314
    grades_a = [mf(a2_apex) for mf in ANGLE_TRI.mfs]
    grades_r = [mf(r1_apex) for mf in RADIUS_TRI.mfs]
    w = np.outer(grades_a, grades_r).ravel()
    assert ts.evaluate(a2_apex, r1_apex) == pytest.approx(float(w @ np.arange(6) / w.sum()), abs=1e-12)
    assert grades_a[1] == 1.0 and grades_r[0] == 1.0
    assert np.argmax(w) == 1 * 2 + 0


@pytest.mark.parametrize("strategy", ["auto", "unrolled", "piecewise"])
def test_no_firing_rule_raises_domain_error(strategy: str) -> None:
    ts = SYSTEMS["2in-order0-tri"]
    f = ts.compile(strategy)
    for args in [(-1.0, 0.4), (3.0, 0.4), (0.5, 0.05), (0.5, 0.8)]:
        with pytest.raises(FuzzyDomainError, match=f"angle={args[0]!r}") as info:
            ts.evaluate(*args)
        assert info.value.inputs == {"angle": args[0], "radius": args[1]}
        with pytest.raises(FuzzyDomainError, match=f"angle={args[0]!r}, radius={args[1]!r}"):
            f(*args)
    with pytest.raises(FuzzyDomainError, match="angle=-1.0"):
        ts.evaluate_many([np.array([0.5, -1.0]), np.array([0.4, 0.4])])


@pytest.mark.parametrize(
    ("inputs", "order", "consequents", "fragment"),
    [
        ((ANGLE_TRI,), 0, ((1.0,), (2.0,)), "expected 3 consequent rows"),
        ((ANGLE_TRI,), 1, ((1.0,), (2.0,), (3.0,)), "expected 2 numbers"),
        ((ANGLE_TRI, RADIUS_TRI), 1, _rows(6, 2), "expected 3 numbers"),
        ((ANGLE_TRI,), 2, ((1.0,), (2.0,), (3.0,)), "order must be 0 or 1"),
        ((), 0, (), "at least one input"),
    ],
)
def test_invalid_system(inputs: tuple[FuzzyInput, ...], order: int, consequents: tuple, fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        TakagiSugeno(inputs, order, consequents)


def test_membership_function_validates_at_construction() -> None:
    with pytest.raises(ValueError, match="out of order"):
        MF("trimf", (1.0, 0.0, 2.0))


def test_invalid_consequents_are_refused() -> None:
    with pytest.raises(ValueError, match="must be finite"):
        TakagiSugeno((ANGLE_TRI,), 0, ((1.0,), (math.inf,), (3.0,)))


# -- the code generator ---------------------------------------------------------------------


def _unvalidated(kind: str, params: tuple[float, ...]) -> MembershipFunction:
    """A membership function with parameters that validation would refuse (as if it had a gap)."""
    mf = MF(kind, (1.0, 2.0, 0.0) if kind == "gbellmf" else (0.0, 0.5, 1.0))
    object.__setattr__(mf, "params", params)
    return mf


@pytest.mark.parametrize("strategy", ["auto", "unrolled"])
def test_generator_refuses_non_finite_literals(strategy: str) -> None:
    # 1/(a·a) = inf for a = 1e-160: repr() would write "inf", a NameError at the first call.
    angle = FuzzyInput("angle", (ANGLE_GBELL.mfs[0], _unvalidated("gbellmf", (1e-160, 2.0, 0.3))))
    tiny = TakagiSugeno((angle,), 0, ((1.0,), (2.0,)))
    expected = r"system 0: input 'angle', membership function 1 .*non-finite number inf"
    with pytest.raises(GenerationError, match=expected) as info:
        tiny.compile(strategy)
    assert info.value.system == 0 and isinstance(info.value, ValueError)
    with pytest.raises(ValueError, match="non-finite number nan"):
        takagi_sugeno._lit(math.nan)


def test_generator_refuses_a_non_finite_piecewise_table() -> None:
    narrow = TakagiSugeno((FuzzyInput("x", (MF("trimf", (0.0, 5e-324, 1.0)),)),), 0, ((1.0,),))
    with pytest.raises(GenerationError, match="non-finite coefficient"):
        narrow.compile("piecewise")
    assert narrow.compile("unrolled")(0.5) == 1.0  # the same system unrolled is fine


@pytest.mark.parametrize(
    ("arguments", "variables", "fragment"),
    [
        (("angle", "radius-m"), [("angle", "radius-m")], "not a Python identifier"),
        (("angle", "lambda"), [("angle", "lambda")], "not a Python identifier"),
        (("angle", "x); import os; (y"), [("angle", "x); import os; (y")], "not a Python identifier"),
        (("angle", "_bisect"), [("angle", "_bisect")], "clash"),
        (("angle", "e0_m0_1"), [("angle", "e0_m0_1")], "clash"),
        (("angle", "angle"), [("angle", "angle")], "repeat"),
        (("angle", "radius"), [("angle", "height")], "not one of the arguments"),
        (("angle", "radius"), [("angle",)], "2 inputs but 1 variables"),
        (("angle", "radius"), [("angle", "radius"), ("angle", "radius")], "of 1 systems, got 2"),
    ],
)
def test_generator_refuses_bad_names(
    arguments: tuple[str, ...], variables: list[tuple[str, ...]], fragment: str
) -> None:
    ts = SYSTEMS["2in-order0-tri"]
    with pytest.raises(ValueError, match=re.escape(fragment)):
        generate_source([ts], variables, arguments, "{0}")


def test_complementary_partition_needs_no_division() -> None:
    """Grades summing to exactly 1 on every cell: the piecewise evaluator leaves the division out."""
    inf = math.inf
    partition = FuzzyInput(
        "u", (MF("trapmf", (-inf, -inf, 0.0, 1.0)), MF("trimf", (0.0, 1.0, 2.0)), MF("trapmf", (1.0, 2.0, inf, inf)))
    )
    complementary = TakagiSugeno((partition, partition), 0, _rows(9, 1))
    f = complementary.compile("piecewise")
    assert "/" not in f.__fuzzy_source__
    grid = np.linspace(-1.0, 3.0, 41)
    for u in grid.tolist():
        for v in grid.tolist():
            assert f(u, v) == pytest.approx(complementary.evaluate(u, v), abs=1e-12)
    # grades that do not sum to 1 keep the division
    assert "/" in SYSTEMS["2in-order0-tri"].compile("piecewise").__fuzzy_source__
