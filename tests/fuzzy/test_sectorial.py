"""The sectorial fuzzy controller of paper 001: structure, properties 1-6 of Sec. 3, validation.

What holds, on dense grids, for both configured joints (Table 1 rules, Sec. 5.2 values):

* Property 1, 2, 4, 5, 6 exactly.
* Property 3, both halves, *strictly* for every q̃ ≠ 0 (resp. q̃̇ ≠ 0), including far beyond the
  saturation points ±P3: the Z grade is < 1 for every non-zero input and every row (column) of
  Table 1 increases strictly from the Z to the PS column (NS to Z), so the difference
  φ(q̃, q̃̇) − φ(0, q̃̇) never vanishes. The upper sector bound ρ (ζ) is finite and equals
  max(Y1, Y2 − Y1) / P1 (attained for 0 < |q̃| ≤ P1).
* What does NOT hold: a *linear lower* sector bound q̃[φ(q̃,·) − φ(0,·)] ≥ ε q̃² with ε > 0. Beyond
  ±P1 the difference is constant (φ saturates), so the ratio decays like 1/|q̃|; only the bounded
  lower bound of Eq. (16), |φ(q̃,q̃̇) − φ(0,q̃̇)| ≥ α |tanh(q̃)| with some α > 0, holds. Both are
  pinned below.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import tomli_w

from hil.fuzzy.sectorial import LABELS, SectorialFuzzy, load_sectorial, sectorial_mfs
from hil.fuzzy.takagi_sugeno import FuzzyInput, MembershipFunction, TakagiSugeno
from hil_common.config import ConfigError, load_toml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "controllers" / "sfc-ff.toml"
JOINTS = load_sectorial(load_toml(CONFIG).table("sfc"))
TABLE1 = (
    ("NB", "NB", "NS", "Z", "Z"),
    ("NB", "NB", "NS", "Z", "Z"),
    ("NS", "NS", "Z", "PS", "PS"),
    ("Z", "Z", "PS", "PB", "PB"),
    ("Z", "Z", "PS", "PB", "PB"),
)


def _axis(support: tuple[float, ...], n: int = 301) -> np.ndarray:
    """Symmetric grid over ±2·P3 with the support points, their mirrors and tiny values."""
    p3 = support[-1]
    special = np.array([*support[1:], 1e-9, 1e-3, 0.5 * support[1], 3.0 * p3])
    points = np.concatenate([np.linspace(-2.0 * p3, 2.0 * p3, n), special, -special, [0.0]])
    return np.unique(points)


@pytest.fixture(params=[0, 1], ids=["joint1", "joint2"])
def sfc(request: pytest.FixtureRequest) -> SectorialFuzzy:
    return JOINTS[request.param]


@pytest.fixture
def grid(sfc: SectorialFuzzy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q̃ [deg], q̃̇ [deg/s], φ [N·m]) on the product grid, shape (n_q, n_dq)."""
    q = _axis(sfc.error_support_deg)[:, None]
    dq = _axis(sfc.rate_support_deg_s)[None, :]
    return q, dq, sfc.evaluate_many(q, dq)


def test_configured_values() -> None:
    assert JOINTS[0].error_support_deg == (0.0, 6.518, 53.77, 125.5)
    assert JOINTS[0].rate_support_deg_s == (0.0, 122.2, 138.5, 871.8)
    assert JOINTS[0].output_nm == (0.0, 82.29, 204.5)
    assert JOINTS[1].error_support_deg == (0.0, 5.982, 36.67, 163.5)
    assert JOINTS[1].rate_support_deg_s == (0.0, 153.8, 318.7, 1016.0)
    assert JOINTS[1].output_nm == (0.0, 15.0, 180.0)
    assert all(joint.rules == TABLE1 for joint in JOINTS)


def test_membership_functions_complementary(sfc: SectorialFuzzy) -> None:
    for support in (sfc.error_support_deg, sfc.rate_support_deg_s):
        x = _axis(support, 2001)
        grades = np.array([mf.grade_array(x) for mf in sectorial_mfs(support)])
        np.testing.assert_allclose(grades.sum(axis=0), 1.0, atol=1e-12)
        assert np.all((grades > 0).sum(axis=0) <= 2)  # at most two sets, adjacent, are non-zero
        nonzero = [np.flatnonzero(column) for column in (grades > 0).T]
        assert all(len(i) == 1 or i[1] - i[0] == 1 for i in nonzero)
        # shoulders: NB = 1 left of -P3, PB = 1 right of P3; the Z set is a triangle
        p1, p3 = support[1], support[3]
        np.testing.assert_array_equal(grades[0][x <= -p3], 1.0)
        np.testing.assert_array_equal(grades[4][x >= p3], 1.0)
        assert sectorial_mfs(support)[2].params == (-p1, 0.0, p1)


def test_compiled_equals_reference_and_vectorised(sfc: SectorialFuzzy, grid) -> None:
    q, dq, phi = grid
    f = sfc.compile()
    rng = np.random.default_rng(5)
    rows = rng.choice(q.shape[0], 60, replace=False)
    cols = rng.choice(dq.shape[1], 60, replace=False)
    for i in rows:
        for j in cols:
            x1, x2 = float(q[i, 0]), float(dq[0, j])
            reference = sfc.evaluate(x1, x2)
            assert f(x1, x2) == pytest.approx(reference, abs=1e-12)
            assert phi[i, j] == pytest.approx(reference, abs=1e-12)
    # and at every breakpoint pair, where the bilinear table must be exact
    for x1 in [s * p for p in sfc.error_support_deg for s in (1.0, -1.0)]:
        for x2 in [s * p for p in sfc.rate_support_deg_s for s in (1.0, -1.0)]:
            assert f(x1, x2) == pytest.approx(sfc.evaluate(x1, x2), abs=1e-12)
    for strategy in ("piecewise", "unrolled"):  # the generic engine agrees (open trapmf shoulders)
        ts = sfc.as_takagi_sugeno().compile(strategy)
        for i in rows[:20]:
            for j in cols[:20]:
                assert ts(float(q[i, 0]), float(dq[0, j])) == pytest.approx(phi[i, j], abs=1e-12)


def test_property1_zero_at_origin(sfc: SectorialFuzzy) -> None:
    assert sfc.evaluate(0.0, 0.0) == 0.0
    assert sfc.compile()(0.0, 0.0) == 0.0


def test_property2_odd_symmetry(sfc: SectorialFuzzy, grid) -> None:
    q, dq, phi = grid
    np.testing.assert_allclose(sfc.evaluate_many(-q, -dq), -phi, atol=1e-12)


def _sector(phi_diff: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x·Δφ at the grid points with x != 0, and x·Δφ / x² where |x| >= 1e-3.

    (At |x| = 1e-9 the ratio is dominated by the rounding of Δφ; it is not used there.)
    """
    x = np.broadcast_to(x, phi_diff.shape)
    nonzero = x != 0.0
    resolved = np.abs(x) >= 1e-3
    return x[nonzero] * phi_diff[nonzero], phi_diff[resolved] / x[resolved]


def test_property3_sector_in_position_error(sfc: SectorialFuzzy, grid) -> None:
    q, dq, phi = grid
    difference = phi - sfc.evaluate_many(0.0, dq)
    product, ratio = _sector(difference, q)
    assert np.all(product > 0.0), "0 < q̃[φ(q̃,q̃̇) − φ(0,q̃̇)] fails somewhere"
    rho = ratio.max()
    _, y1, y2 = sfc.output_nm
    assert np.isfinite(rho)
    assert rho == pytest.approx(max(y1, y2 - y1) / sfc.error_support_deg[1], rel=1e-9)


def test_property3_sector_in_velocity_error(sfc: SectorialFuzzy, grid) -> None:
    q, dq, phi = grid
    difference = phi - sfc.evaluate_many(q, 0.0)
    product, ratio = _sector(difference, dq)
    assert np.all(product > 0.0), "0 < q̃̇[φ(q̃,q̃̇) − φ(q̃,0)] fails somewhere"
    zeta = ratio.max()
    _, y1, y2 = sfc.output_nm
    assert zeta == pytest.approx(max(y1, y2 - y1) / sfc.rate_support_deg_s[1], rel=1e-9)


def test_property3_has_no_linear_lower_sector_but_eq16_holds(sfc: SectorialFuzzy, grid) -> None:
    """Documented limitation: the sector is [0, ρ], not [ε, ρ]; Eq. (16)'s tanh bound holds."""
    q, dq, phi = grid
    difference = phi - sfc.evaluate_many(0.0, dq)
    magnitude = np.abs(q[:, 0])
    far = magnitude >= 2.0 * sfc.error_support_deg[3]
    near = (magnitude >= 1e-3) & (magnitude <= sfc.error_support_deg[1])
    ratio_far = difference[far] / q[far]
    ratio_near = difference[near] / q[near]
    assert ratio_far.min() < 0.05 * ratio_near.min()  # decays like 1/|q̃|: no ε > 0 for all q̃
    nonzero = q[:, 0] != 0.0
    alpha = (np.abs(difference[nonzero]) / np.abs(np.tanh(q[nonzero]))).min()
    assert 0.0 < alpha < np.inf


def test_property4_zero_only_at_zero_error(sfc: SectorialFuzzy) -> None:
    q = _axis(sfc.error_support_deg, 4001)
    phi = sfc.evaluate_many(q, 0.0)
    assert np.all(np.abs(phi[q != 0.0]) > 0.0)
    assert np.all(np.sign(phi) == np.sign(q))


def test_property5_bounded_by_largest_singleton(sfc: SectorialFuzzy, grid) -> None:
    _, _, phi = grid
    assert np.all(np.abs(phi) <= sfc.max_output_nm + 1e-12)
    assert np.abs(phi).max() == pytest.approx(sfc.max_output_nm)  # reached where PB, PB fire alone


def test_property6_and_monotonicity(sfc: SectorialFuzzy, grid) -> None:
    q, dq, phi = grid
    # |φ(q̃, 0)| lies between the centres of row Z's consequents: 0 and Y1
    on_axis = sfc.evaluate_many(q[:, 0], 0.0)
    assert np.all(np.abs(on_axis) <= sfc.output_nm[1] + 1e-12)
    # φ is non-decreasing in each input (the rule table's monotonicity carried through)
    assert np.all(np.diff(phi, axis=0) >= -1e-12)
    assert np.all(np.diff(phi, axis=1) >= -1e-12)


def test_saturation_beyond_p3(sfc: SectorialFuzzy) -> None:
    f = sfc.compile()
    p3, r3 = sfc.error_support_deg[3], sfc.rate_support_deg_s[3]
    for dq in (-2 * r3, -0.5 * r3, 0.0, 0.3 * r3, 5 * r3):
        assert f(p3, dq) == f(10 * p3, dq) == f(1e6, dq)
        assert f(-p3, dq) == f(-1e6, dq)


def test_p2_and_p3_have_no_effect_with_table1(sfc: SectorialFuzzy, grid) -> None:
    """SEED_NOTES 001-4: Table 1 repeats rows and columns, so only P1 matters."""
    q, dq, phi = grid
    e, r = sfc.error_support_deg, sfc.rate_support_deg_s
    other = SectorialFuzzy((0.0, e[1], 2 * e[2], 3 * e[3]), (0.0, r[1], 1.5 * r[2], 9 * r[3]), sfc.output_nm, sfc.rules)
    np.testing.assert_allclose(other.evaluate_many(q, dq), phi, atol=1e-12)


def _triangular_mfs(support: tuple[float, ...]) -> tuple[MembershipFunction, ...]:
    """The construction of SEED_NOTES 001-4: triangles NS, Z, PS on 0, ±P1, ±P2; shoulders from P1 to P2."""
    _, p1, p2, _ = support
    inf = math.inf
    return (
        MembershipFunction("trapmf", (-inf, -inf, -p2, -p1)),
        MembershipFunction("trimf", (-p2, -p1, 0.0)),
        MembershipFunction("trimf", (-p1, 0.0, p1)),
        MembershipFunction("trimf", (0.0, p1, p2)),
        MembershipFunction("trapmf", (p1, p2, inf, inf)),
    )


def _triangular_variant(sfc: SectorialFuzzy) -> TakagiSugeno:
    """``sfc`` with the triangular membership functions (same rules and singletons)."""
    return TakagiSugeno(
        (
            FuzzyInput("q_err_deg", _triangular_mfs(sfc.error_support_deg)),
            FuzzyInput("dq_err_deg_s", _triangular_mfs(sfc.rate_support_deg_s)),
        ),
        0,
        sfc.as_takagi_sugeno().consequents,
    )


def test_triangular_construction_gives_the_same_phi_with_table1(sfc: SectorialFuzzy, grid) -> None:
    """The module's trapezoidal NS/PS deviate from SEED_NOTES 001-4's triangles; with Table 1 it does not show."""
    q, dq, phi = grid
    for support in (sfc.error_support_deg, sfc.rate_support_deg_s):  # the triangles are complementary too
        x = _axis(support, 2001)
        np.testing.assert_allclose(sum(mf.grade_array(x) for mf in _triangular_mfs(support)), 1.0, atol=1e-12)
        ps_trapezoid, ps_triangle = sectorial_mfs(support)[3], _triangular_mfs(support)[3]
        assert np.abs(ps_trapezoid.grade_array(x) - ps_triangle.grade_array(x)).max() > 0.5  # they do differ
    np.testing.assert_allclose(_triangular_variant(sfc).evaluate_many([q, dq]), phi, rtol=0, atol=1e-12)
    # The identity is Table 1's doing (repeated rows and columns): with a table whose rows and
    # columns all differ, the two constructions part.
    diagonal = tuple(tuple(LABELS[min(4, max(0, i + j - 2))] for j in range(5)) for i in range(5))
    other = SectorialFuzzy(sfc.error_support_deg, sfc.rate_support_deg_s, sfc.output_nm, diagonal)
    difference = _triangular_variant(other).evaluate_many([q, dq]) - other.evaluate_many(q, dq)
    assert np.abs(difference).max() > 0.1 * sfc.output_nm[1]


# -- validation ---------------------------------------------------------------------------------

BASE = tomllib.loads(CONFIG.read_text())


def _mutation(path: str, value: Any = None, delete: bool = False) -> Callable[[dict], None]:
    *parents, last = path.split(".")

    def mutate(data: dict) -> None:
        for key in parents:
            data = data[key]
        if delete:
            del data[last]
        else:
            data[last] = value

    return mutate


def _rules_with(*changes: tuple[int, int, str]) -> list[list[str]]:
    rules = [list(row) for row in TABLE1]
    for i, j, label in changes:
        rules[i][j] = label
    return rules


BAD = {
    "missing rules": (_mutation("sfc.rules", delete=True), "sfc.rules", "missing key"),
    "rules not a table": (_mutation("sfc.rules", "NB NS Z"), "sfc.rules", "list of lists"),
    "rules 4x5": (_mutation("sfc.rules", [list(r) for r in TABLE1[:4]]), "sfc.rules", "5 rows of 5"),
    "unknown label": (_mutation("sfc.rules", _rules_with((0, 0, "NM"))), "sfc.rules", "'NM' is not one of"),
    "not monotone": (_mutation("sfc.rules", _rules_with((0, 0, "Z"), (4, 4, "Z"))), "sfc.rules", "decreases"),
    "centre not Z": (_mutation("sfc.rules", _rules_with((2, 2, "PS"))), "sfc.rules", "centre rule"),
    "not odd": (_mutation("sfc.rules", _rules_with((0, 4, "PS"), (1, 4, "PS"))), "sfc.rules", "odd-symmetric"),
    "unknown sfc key": (_mutation("sfc.gain", 1.0), "sfc.gain", "unknown key"),
    "joint gap": (
        lambda d: d["sfc"].__setitem__("joint3", d["sfc"].pop("joint2")),
        "sfc.joint3",
        "joint1..joint2",
    ),
    "no joints": (lambda d: (d["sfc"].pop("joint1"), d["sfc"].pop("joint2")), "sfc.joint1", "missing key"),
    "unknown joint key": (_mutation("sfc.joint1.gain_nm", 1.0), "sfc.joint1.gain_nm", "unknown key"),
    "missing output": (_mutation("sfc.joint2.output_nm", delete=True), "sfc.joint2.output_nm", "missing key"),
    "support count": (
        _mutation("sfc.joint1.error_support_deg", [0, 6.5, 53.0]),
        "sfc.joint1.error_support_deg",
        "expected 4 numbers",
    ),
    "support not from 0": (
        _mutation("sfc.joint1.error_support_deg", [1, 6.5, 53.0, 125.0]),
        "sfc.joint1.error_support_deg",
        "P0 must be 0",
    ),
    "support not increasing": (
        _mutation("sfc.joint2.rate_support_deg_s", [0, 153.8, 153.8, 1016]),
        "sfc.joint2.rate_support_deg_s",
        "increase strictly",
    ),
    "support not numbers": (
        _mutation("sfc.joint2.rate_support_deg_s", [0, "x", 2, 3]),
        "sfc.joint2.rate_support_deg_s[1]",
        "expected a number",
    ),
    "outputs not increasing": (
        _mutation("sfc.joint2.output_nm", [0, 180, 15]),
        "sfc.joint2.output_nm",
        "increase strictly",
    ),
    "outputs not from 0": (
        _mutation("sfc.joint1.output_nm", [5, 82.29, 204.5]),
        "sfc.joint1.output_nm",
        "Y0 must be 0",
    ),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_sfc_config_names_file_and_key(case: str, tmp_path: Path) -> None:
    mutate, key, fragment = BAD[case]
    data = copy.deepcopy(BASE)
    mutate(data)
    path = tmp_path / "bad_sfc.toml"
    path.write_text(tomli_w.dumps(data))
    with pytest.raises(ConfigError) as info:
        load_sectorial(load_toml(path).table("sfc"))
    message = str(info.value)
    assert str(path) in message
    assert f": {key}: " in message, message
    assert fragment in message, message


def test_labels_order() -> None:
    assert LABELS == ("NB", "NS", "Z", "PS", "PB")
