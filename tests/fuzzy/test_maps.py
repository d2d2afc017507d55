"""Map files: the transcribed Tables 6-14, the Jᵀ check against Table 2, round trip, validation."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import tomli_w

from hil.fitting.quality import element_rms
from hil.fuzzy.maps import ELEMENTS, FuzzyMatrixMap, Workspace, dumps_map, load_map, to_polar, write_map
from hil.fuzzy.takagi_sugeno import FuzzyDomainError
from hil_common.config import ConfigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "fuzzy"
JT = CONFIGS / "jt_table6.toml"
ACCURATE = CONFIGS / "bjinv_accurate_tables7-10.toml"
LOW_COST = CONFIGS / "bjinv_lowcost_tables11-14.toml"
ALL_MAPS = [JT, ACCURATE, LOW_COST]
L1 = L2 = 0.25  # SCARA link lengths [m], paper 000 Table 1


def exact_jt(angle: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Jᵀ of the SCARA on the elbow branch q2 < 0 (SEED_NOTES 000-2), shape (N, 2, 2)."""
    q2 = -np.arccos((radius**2 - L1**2 - L2**2) / (2 * L1 * L2))
    q1 = angle - np.arctan2(L2 * np.sin(q2), L1 + L2 * np.cos(q2))
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    jacobian = np.stack(
        [np.stack([-L1 * s1 - L2 * s12, -L2 * s12], -1), np.stack([L1 * c1 + L2 * c12, L2 * c12], -1)], -2
    )
    return np.swapaxes(jacobian, -1, -2)


# -- the transcription --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("path", "shapes", "order", "kind"),
    [
        (JT, {key: (3,) for key in ELEMENTS}, 0, "trimf"),
        (ACCURATE, {key: (3, 3) for key in ELEMENTS}, 1, "gbellmf"),
        (LOW_COST, {(1, 1): (3, 2), (1, 2): (2, 2), (2, 1): (2, 2), (2, 2): (2, 2)}, 0, "trimf"),
    ],
)
def test_configured_maps_have_the_papers_structure(path: Path, shapes: dict, order: int, kind: str) -> None:
    fmap = load_map(path)
    assert fmap.workspace == Workspace()
    assert fmap.robot == "scara"  # paper 000's arm
    for key, ts in fmap.elements.items():
        assert tuple(len(inp.mfs) for inp in ts.inputs) == shapes[key]
        assert ts.order == order
        assert {mf.kind for inp in ts.inputs for mf in inp.mfs} == {kind}


def test_spot_values_as_printed() -> None:
    accurate = load_map(ACCURATE)
    assert accurate.elements[1, 2].consequents[3] == (-8.05774, -17.3037, 15.0041)  # Table 8 rule 4
    assert accurate.elements[1, 1].consequents[8] == (637.8705, -412.8825, -803.6321)  # Table 7 rule 9
    assert accurate.elements[2, 2].inputs[1].mfs[2].params == (0.0120, 1.9996, 0.5390)  # Table 10 r3
    low = load_map(LOW_COST)
    assert low.elements[1, 1].consequents == ((0.4878,), (-15.5197,), (-6.1488,), (-17.8846,), (-9.2307,), (-10.1661,))
    assert low.elements[2, 1].inputs[1].mfs[0].params == (0.0999, 0.4535, 0.4897)  # Table 13 r1
    jt = load_map(JT)
    assert jt.elements[1, 2].consequents == ((0.4195,), (0.3211,), (-0.0056,))  # 2nd block under "J^T11"
    assert jt.elements[2, 2].inputs[0].mfs[0].params == (-0.7853, -0.1079, 0.8613)  # block "J^T21"


def test_jt_map_rms_error_matches_table2_with_21_22_swapped() -> None:
    """RMS error of the Table 6 map vs the exact Jᵀ on a 1 mm Cartesian grid (SEED_NOTES 000-6, 000-7).

    Measured: (1,1) 0.0404, (1,2) 0.0404, (2,1) 0.0464, (2,2) 0.0245 [m]. Table 2 prints
    0.040, 0.040, 0.024, 0.046: the last two are swapped.
    """
    fmap = load_map(JT)
    angle, radius = to_polar(*fmap.workspace.cartesian_grid(0.001))
    by_element = element_rms(fmap.evaluate_grid(angle, radius), exact_jt(angle, radius))
    rms = np.array([[by_element["11"], by_element["12"]], [by_element["21"], by_element["22"]]])
    print("Jᵀ map RMS error per element [m]:", np.round(rms, 4).tolist())
    table2_repaired = np.array([[0.040, 0.040], [0.046, 0.024]])
    np.testing.assert_allclose(rms, table2_repaired, rtol=0.25)
    np.testing.assert_allclose(rms, table2_repaired, rtol=0.03)  # in fact within 3 %
    table2_as_printed = np.array([[0.040, 0.040], [0.024, 0.046]])
    assert np.all(np.abs(rms - table2_as_printed)[1] / table2_as_printed[1] > 0.4)  # the swap is real


def test_exact_jt_is_the_transposed_jacobian() -> None:
    angle, radius = np.array([0.3, 1.2]), np.array([0.3, 0.45])
    jt = exact_jt(angle, radius)
    x, y = radius * np.cos(angle), radius * np.sin(angle)
    np.testing.assert_allclose(jt[:, 0, 0], -y, atol=1e-15)
    np.testing.assert_allclose(jt[:, 0, 1], x, atol=1e-15)


def test_low_cost_vs_accurate_map_reproduces_table4() -> None:
    """The accurate map (Table 3 errors 0.05-0.1) stands in for the exact B·J⁻¹: the low-cost map's
    RMS deviation from it on a 5 mm grid is 0.578, 0.571, 0.424, 0.648 against Table 4's
    0.563, 0.575, 0.424, 0.646 — both transcriptions check out (and Table 4 is not swapped).
    """
    angle, radius = to_polar(*Workspace().cartesian_grid(0.005))
    accurate = load_map(ACCURATE).evaluate_grid(angle, radius)
    low = load_map(LOW_COST).evaluate_grid(angle, radius)
    rms = np.sqrt(np.mean((accurate - low) ** 2, axis=0))
    print("low-cost vs accurate B·J⁻¹ RMS:", np.round(rms, 3).tolist())
    np.testing.assert_allclose(rms, [[0.563, 0.575], [0.424, 0.646]], rtol=0.05)


# -- evaluation paths ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", ALL_MAPS, ids=lambda p: p.stem)
@pytest.mark.parametrize("strategy", ["auto", "unrolled"])
def test_evaluate_matches_grid_and_reference(path: Path, strategy: str) -> None:
    fmap = load_map(path)
    rng = np.random.default_rng(3)
    angle = rng.uniform(0.0, math.pi / 2, 300)
    radius = rng.uniform(0.295, 0.495, 300)
    grid = fmap.evaluate_grid(angle, radius)
    f = fmap.compile(strategy)
    compiled = np.array([f(a, r) for a, r in zip(angle.tolist(), radius.tolist())])
    evaluated = np.array([fmap.evaluate(a, r) for a, r in zip(angle.tolist(), radius.tolist())])
    reference = np.array(
        [
            [
                [
                    fmap.elements[i, j].evaluate(
                        *({"angle": a, "radius": r}[inp.name] for inp in fmap.elements[i, j].inputs)
                    )
                    for j in (1, 2)
                ]
                for i in (1, 2)
            ]
            for a, r in zip(angle, radius)
        ]
    )
    for actual in (grid, compiled, evaluated):
        np.testing.assert_allclose(actual, reference, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("path", [JT, LOW_COST], ids=lambda p: p.stem)
def test_outside_the_fuzzy_domain_raises(path: Path) -> None:
    fmap = load_map(path)
    with pytest.raises(FuzzyDomainError, match=r"angle_rad=-1\.0"):
        fmap.evaluate(-1.0, 0.4)
    with pytest.raises(FuzzyDomainError):
        fmap.evaluate_grid([-1.0], [0.4])


# -- round trip ---------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ALL_MAPS, ids=lambda p: p.stem)
def test_write_load_round_trip(path: Path, tmp_path: Path) -> None:
    fmap = load_map(path)
    out = tmp_path / "copy.toml"
    write_map(out, fmap, comment="written by the round-trip test\nsecond line")
    again = load_map(out)
    assert again == fmap
    assert out.read_text().startswith("# written by the round-trip test\n# second line\n")
    assert dumps_map(again) == dumps_map(fmap)


def test_map_needs_all_four_elements() -> None:
    fmap = load_map(JT)
    with pytest.raises(ValueError, match="elements must be exactly"):
        FuzzyMatrixMap("JT", "scara", "x", Workspace(), {(1, 1): fmap.elements[1, 1]})


def test_map_needs_a_robot() -> None:
    fmap = load_map(JT)
    with pytest.raises(ValueError, match="robot must name"):
        FuzzyMatrixMap("JT", " ", "x", Workspace(), fmap.elements)


def test_robot_is_written_after_the_matrix() -> None:
    text = dumps_map(load_map(LOW_COST))
    assert text.startswith('matrix = "BJinv"\nrobot = "scara"\nsource = ')


# -- validation ---------------------------------------------------------------------------------

BASE = tomllib.loads(LOW_COST.read_text())


def _set(path: str, value: Any) -> Callable[[dict], None]:
    *parents, last = path.split(".")

    def mutate(data: dict) -> None:
        for key in parents:
            data = data[key]
        data[last] = value

    return mutate


def _delete(path: str) -> Callable[[dict], None]:
    *parents, last = path.split(".")

    def mutate(data: dict) -> None:
        for key in parents:
            data = data[key]
        del data[last]

    return mutate


BAD_MAPS = {
    "unknown top key": (_set("extra", 1), "extra", "unknown key"),
    "missing source": (_delete("source"), "source", "missing key"),
    "missing robot": (_delete("robot"), "robot", "missing key"),
    "robot not a string": (_set("robot", 1), "robot", "expected a string"),
    "empty robot": (_set("robot", ""), "robot", "must name the robot"),
    "bad matrix": (_set("matrix", "J"), "matrix", "must be one of"),
    "unknown workspace key": (_set("workspace.angle_min_deg", 0.0), "workspace.angle_min_deg", "unknown key"),
    "empty workspace": (_set("workspace.radius_max_m", 0.1), "workspace", "empty"),
    "wrong type order": (_set("elements.11.order", "0"), "elements.11.order", "expected an integer"),
    "order 2": (_set("elements.11.order", 2), "elements.11.order", "must be 0 or 1"),
    "missing element": (_delete("elements.22"), "elements.22", "missing key"),
    "unknown element": (_set("elements.13", {}), "elements.13", "unknown key"),
    "unknown element key": (_set("elements.12.gain", 1.0), "elements.12.gain", "unknown key"),
    "unknown input": (_set("elements.11.inputs", ["angle", "height"]), "elements.11.inputs", "unknown input"),
    "repeated input": (_set("elements.11.inputs", ["angle", "angle"]), "elements.11.inputs", "repeat"),
    "mf for unlisted input": (_set("elements.21.inputs", ["angle"]), "elements.21.mf.radius", "unknown key"),
    "missing mf table": (_delete("elements.21.mf.radius"), "elements.21.mf.radius", "missing key"),
    "unknown mf type": (_set("elements.11.mf.angle.type", "gaussmf"), "elements.11.mf.angle.type", "must be one of"),
    "params out of order": (
        _set(
            "elements.11.mf.angle.params",
            [[-0.7853, -0.0015, 0.7879], [0.7846, 0.0011, 1.5702], [0.7844, 1.5716, 2.3561]],
        ),
        "elements.11.mf.angle.params[1]",
        "out of order",
    ),
    "params wrong width": (
        _set("elements.12.mf.radius.params", [[0.0978, 0.4323], [0.2446, 0.5457, 0.6949]]),
        "elements.12.mf.radius.params[0]",
        "expected 3 numbers",
    ),
    "params not numbers": (
        _set("elements.12.mf.radius.params", [[0.0978, "a", 0.4919], [0.2446, 0.5457, 0.6949]]),
        "elements.12.mf.radius.params[0][1]",
        "expected a number",
    ),
    "gbellmf slope": (
        lambda d: (
            _set("elements.11.mf.radius.type", "gbellmf")(d),
            _set("elements.11.mf.radius.params", [[0.1, 0.0, 0.3], [0.1, 2.0, 0.5]])(d),
        ),
        "elements.11.mf.radius.params[0]",
        "slope b must be positive",
    ),
    "gbellmf half-width too small": (
        # 1/a² overflows: the generated evaluator would embed inf (and fail at its first call)
        lambda d: (
            _set("elements.11.mf.angle.type", "gbellmf")(d),
            _set("elements.11.mf.angle.params", [[1e-160, 2.0, 0.0], [0.4, 2.0, 0.79], [0.4, 2.0, 1.57]])(d),
        ),
        "elements.11.mf.angle.params[0]",
        "1/a² would overflow",
    ),
    "trimf side overflows": (
        _set("elements.12.mf.radius.params", [[-1.5e308, 1.5e308, 1.6e308], [0.2446, 0.5457, 0.6949]]),
        "elements.12.mf.radius.params[0]",
        "overflows",
    ),
    "piecewise table not finite": (
        # valid parameters, but a side of 5e-324 gives the exact piecewise table an infinite slope
        _set("elements.21.mf.radius.params", [[0.0, 5e-324, 1.0], [0.2446, 0.5457, 0.6949]]),
        "elements.21",
        "non-finite coefficient",
    ),
    "too few consequent rows": (
        _set("elements.11.consequents", [[1.0]] * 5),
        "elements.11.consequents",
        "expected 6 rows",
    ),
    "too many consequent rows": (
        _set("elements.22.consequents", [[1.0]] * 5),
        "elements.22.consequents",
        "expected 4 rows",
    ),
    "consequent row width": (
        _set("elements.12.consequents", [[1.0, 2.0], [1.0], [1.0], [1.0]]),
        "elements.12.consequents[0]",
        "expected 1 numbers",
    ),
    "order 1 needs width 3": (_set("elements.12.order", 1), "elements.12.consequents[0]", "expected 3 numbers"),
    "inputs not strings": (_set("elements.11.inputs", "angle"), "elements.11.inputs", "list of strings"),
}


@pytest.mark.parametrize("case", BAD_MAPS)
def test_bad_map_file_names_file_and_key(case: str, tmp_path: Path) -> None:
    mutate, key, fragment = BAD_MAPS[case]
    data = copy.deepcopy(BASE)
    mutate(data)
    path = tmp_path / "bad_map.toml"
    path.write_text(tomli_w.dumps(data))
    with pytest.raises(ConfigError) as info:
        load_map(path)
    message = str(info.value)
    assert str(path) in message
    assert f": {key}: " in message, message
    assert fragment in message, message


def test_unreadable_map_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("matrix = \n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_map(path)
    with pytest.raises(ConfigError, match="no such file"):
        load_map(tmp_path / "absent.toml")
