"""Fitting with the paper's setups reaches Tables 3–4 (or better), and fitted maps round-trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.fitting import fit_matrix, mapped_values, to_fuzzy_map
from hil.fitting.anfis import AnfisOptions
from hil.fitting.quality import PAPER_ERRORS, element_rms
from hil.fitting.workspace import PAPER_WORKSPACE, exact_matrices, to_polar
from hil.fuzzy.maps import load_map, write_map
from hil_common.robots import load_robot


@pytest.fixture(scope="module")
def grid() -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    x, y = PAPER_WORKSPACE.cartesian_grid(0.005)
    return x, y, exact_matrices(load_robot("scara").arm, x, y)


def _fit(key: str, epochs: int, grid):  # type: ignore[no-untyped-def]
    x, y, exact = grid
    reference = PAPER_ERRORS[key]
    results = fit_matrix(reference.specs, x, y, exact[reference.matrix], PAPER_WORKSPACE, AnfisOptions(epochs=epochs))
    models = {e: r.model for e, r in results.items()}
    return reference, models, element_rms(mapped_values(models, x, y), exact[reference.matrix])


# 40 epochs already beat the tables by 25–70 %; the default 200 of the CLI is the slow check.
@pytest.mark.parametrize("key", ["paper-accurate", "paper-lowcost"])
def test_paper_setup_reaches_the_papers_errors(key: str, grid) -> None:  # type: ignore[no-untyped-def]
    reference, _, rms = _fit(key, 40, grid)
    for element, printed in reference.rms.items():
        assert rms[element] <= 1.10 * printed, (element, rms[element], printed)


@pytest.mark.slow
@pytest.mark.parametrize("key", ["paper-jt", "paper-accurate", "paper-lowcost"])
def test_paper_setup_full_fit(key: str, grid) -> None:  # type: ignore[no-untyped-def]
    reference, _, rms = _fit(key, 200, grid)
    for element, printed in reference.rms.items():
        # Jᵀ from the angle alone has an error floor (the radius dependence): Table 2 ± rounding.
        limit = 1.03 * printed if key == "paper-jt" else 0.8 * printed
        assert rms[element] <= limit, (element, rms[element], printed)


def test_written_map_loads_back_and_evaluates_like_the_fitter(grid, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    x, y, _ = grid
    for key in ("paper-accurate", "paper-lowcost", "paper-jt"):
        reference, models, _ = _fit(key, 3, grid)
        path = tmp_path / f"{key}.toml"
        write_map(path, to_fuzzy_map(reference.matrix, "scara", models, PAPER_WORKSPACE, f"test {key}"))
        loaded = load_map(path)
        assert loaded.matrix == reference.matrix and loaded.workspace == PAPER_WORKSPACE
        assert loaded.robot == "scara"
        angle, radius = to_polar(x, y)
        own = mapped_values(models, x, y)
        np.testing.assert_allclose(loaded.evaluate_grid(angle, radius), own, rtol=1e-12, atol=1e-12)
        # and the compiled scalar evaluator the controllers call
        for n in range(0, x.size, 499):
            np.testing.assert_allclose(loaded.evaluate(angle[n], radius[n]), own[n], rtol=1e-12, atol=1e-12)
