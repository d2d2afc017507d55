"""Quality measures: Ψ, RMS per element, and the transcribed paper maps against Tables 2–4."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.fitting.quality import PAPER_ERRORS, assess, element_rms, match_paper, psi, psi_norm
from hil.fitting.workspace import PAPER_WORKSPACE, exact_matrices, to_polar
from hil_common import CONFIG_DIR
from hil_common.robots import load_robot

TRANSCRIBED = {
    "paper-jt": CONFIG_DIR / "fuzzy" / "jt_table6.toml",
    "paper-accurate": CONFIG_DIR / "fuzzy" / "bjinv_accurate_tables7-10.toml",
    "paper-lowcost": CONFIG_DIR / "fuzzy" / "bjinv_lowcost_tables11-14.toml",
}
# How closely each transcription reproduces its table (relative). Tables 6 and 11–14 give the
# printed three digits; Tables 7–10's 4-digit parameters (coefficients up to 1164 on rules that
# barely fire) land within 5 % of Table 3 (measured: 1.04, 1.05, 1.01, 1.00).
TOLERANCE = {"paper-jt": 0.025, "paper-accurate": 0.06, "paper-lowcost": 0.003}


@pytest.fixture(scope="module")
def grid() -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    x, y = PAPER_WORKSPACE.cartesian_grid(0.005)
    return x, y, exact_matrices(load_robot("scara").arm, x, y)


def test_psi_of_a_perturbed_matrix_is_the_perturbation() -> None:
    rng = np.random.default_rng(0)
    exact = rng.normal(size=(20, 2, 2)) + 3 * np.eye(2)
    perturbation = 0.1 * rng.normal(size=(20, 2, 2))
    mapped = exact @ (np.eye(2) + perturbation)  # Eqs. (13)–(14): mapped = exact (I + Ψ)
    np.testing.assert_allclose(psi(mapped, exact), perturbation, atol=1e-12)
    np.testing.assert_allclose(psi(exact, exact), 0.0, atol=1e-12)
    expected = [np.linalg.svd(p, compute_uv=False)[0] for p in perturbation]
    np.testing.assert_allclose(psi_norm(mapped, exact), expected, rtol=1e-12)


def test_element_rms() -> None:
    exact = np.zeros((4, 2, 2))
    mapped = exact.copy()
    mapped[:, 0, 1] = [1.0, -1.0, 1.0, -1.0]
    mapped[:2, 1, 0] = 2.0
    assert element_rms(mapped, exact) == {"11": 0.0, "12": 1.0, "21": pytest.approx(np.sqrt(2.0)), "22": 0.0}


def test_assess_reports_the_worst_point() -> None:
    exact = np.tile(np.eye(2), (3, 1, 1))
    mapped = exact.copy()
    mapped[1] *= 2.5  # Ψ = 1.5 I there
    quality = assess("BJinv", mapped, exact, np.array([0.3, 0.4, 0.0]), np.array([0.0, 0.1, 0.35]))
    assert quality.psi_name == "Psi2"
    assert quality.psi_max == pytest.approx(1.5)
    assert quality.psi_max_at_m == (0.4, 0.1)
    assert quality.psi_unstable_fraction == pytest.approx(1 / 3)


def test_paper_setups_match_themselves() -> None:
    for reference in PAPER_ERRORS.values():
        assert match_paper(reference.matrix, dict(reference.specs)) is reference
    lowcost = dict(PAPER_ERRORS["paper-lowcost"].specs)
    assert lowcost["11"].n_mfs == (3, 2) and lowcost["22"].n_mfs == (2, 2)
    assert match_paper("JT", lowcost) is None


@pytest.mark.parametrize("key", sorted(TRANSCRIBED))
def test_transcribed_maps_reproduce_tables_2_to_4(key: str, grid) -> None:  # type: ignore[no-untyped-def]
    path: Path = TRANSCRIBED[key]
    if not path.exists():
        pytest.skip(f"{path.name} not written yet (the fuzzy engine's transcription of paper 000)")
    from hil.fuzzy.maps import load_map

    x, y, exact = grid
    fmap = load_map(path)
    reference = PAPER_ERRORS[key]
    angle, radius = to_polar(x, y)
    quality = assess(fmap.matrix, fmap.evaluate_grid(angle, radius), exact[fmap.matrix], x, y)
    for element, printed in reference.rms.items():
        assert quality.rms[element] == pytest.approx(printed, rel=TOLERANCE[key]), element
    if key == "paper-jt":
        # SEED_NOTES 000-10: the printed Jᵀ map breaks ‖Ψ1‖ < 1 near the outer radius.
        assert quality.psi_max > 1.0
        x_peak, y_peak = quality.psi_max_at_m
        assert np.hypot(x_peak, y_peak) > 0.48
    else:
        assert quality.psi_max < 1.0
