"""hil bench lockstep: the comparison arithmetic and the table (the runs themselves are covered
by tests/loop/test_closed_loop.py)."""

import math

import pytest

from hil.benchmarks.lockstep import fidelity, format_lockstep, relative_differences
from hil.control import available_controllers


def test_relative_differences_per_figure_and_joint():
    ref = {"max_error_m": 0.02, "peak_torque_nm": [10.0, 0.0]}
    other = {"max_error_m": 0.021, "peak_torque_nm": [9.0, 1.0]}
    d = relative_differences(ref, other, ("max_error_m", "peak_torque_nm"))
    assert d["max_error_m"] == [pytest.approx(0.05)]
    assert d["peak_torque_nm"][0] == pytest.approx(-0.1) and math.isnan(d["peak_torque_nm"][1])


def test_cicese_fidelity_rows_and_table():
    assert available_controllers("cicese")[:2] == ["pd-ff", "sfc-ff"]  # the papers' first, then tuned files
    rows = fidelity("cicese", ["pd-ff", "sfc-ff"])
    assert [r["controller"] for r in rows] == ["pd-ff", "sfc-ff"]
    for row in rows:
        assert row["stop_reasons"] == [None, None]
        worst = max(abs(v) for values in row["ideal_vs_simulate"].values() for v in values if not math.isnan(v))
        assert worst < 0.01  # ideal sensors reproduce the simulator on every figure
    speed = {
        "rig": "scara",
        "controller": "pd-fm-lowcost",
        "simulated_s": 20.0,
        "cycles": 20000,
        "wall_s_median": 1.0,
        "wall_s_max": 1.1,
        "realtime_factor": 20.0,
        "cycle_us_median": 50.0,
        "rss_mb_end": 48.0,
    }
    table = format_lockstep({"speed": speed, "fidelity": rows})
    assert "**20.0× real time**" in table
    assert table.count("| cicese |") == 6  # 2 controllers × 3 joint-space figures
