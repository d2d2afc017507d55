"""The precomputed-table form of a fuzzy map agrees with the exact inference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.fuzzy.maps import load_map
from hil.fuzzy.tabulated import max_table_error, tabulate
from hil_common import CONFIG_DIR

ACCURATE = CONFIG_DIR / "fuzzy" / "bjinv_accurate_tables7-10.toml"


@pytest.fixture(scope="module")
def accurate():
    return load_map(ACCURATE)


def test_table_is_exact_on_its_nodes(accurate):
    table = tabulate(accurate, math.radians(1.0), 1e-3)
    ws = accurate.workspace
    for angle, radius in [
        (ws.angle_min_rad, ws.radius_min_m),
        (math.radians(30.0), 0.395),
        (ws.angle_max_rad, ws.radius_max_m),
    ]:
        # rtol 1e-6: at the upper edges the lookup stays 1e-6 of a cell inside the table.
        np.testing.assert_allclose(table(angle, radius), accurate.evaluate(angle, radius), rtol=1e-6)


def test_default_table_error_is_far_below_the_maps_own_error(accurate):
    error = max_table_error(accurate, tabulate(accurate), samples=5000)
    # Table 3's RMS errors of the map against B·J⁻¹ are 0.05-0.1; the table adds < 0.01.
    assert error < 0.01


def test_coarser_tables_are_less_accurate(accurate):
    fine = max_table_error(accurate, tabulate(accurate, math.radians(0.5), 1e-3), samples=3000)
    coarse = max_table_error(accurate, tabulate(accurate, math.radians(4.0), 8e-3), samples=3000)
    assert coarse > 4 * fine


def test_outside_the_workspace_the_table_holds_its_edge(accurate):
    table = tabulate(accurate)
    ws = accurate.workspace
    np.testing.assert_allclose(
        table(ws.angle_max_rad + 0.3, ws.radius_max_m + 0.05), table(ws.angle_max_rad, ws.radius_max_m), rtol=1e-5
    )


def test_non_positive_steps_are_refused(accurate):
    with pytest.raises(ValueError, match="positive"):
        tabulate(accurate, 0.0, 1e-3)
