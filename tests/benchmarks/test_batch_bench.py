"""``hil bench batch``: the suite times every paper controller vectorised and scalar and reports
runs per minute; the numbers themselves are read off ``benchmarks/results/batch.md``, not
asserted (a timed test would pass or fail with the machine's load)."""

from __future__ import annotations

from hil.benchmarks.batch import benchmark_batch, candidates, format_batch
from hil.cli.bench import SUITES
from hil.control import load_controller
from hil.control.registry import PAPER_CONTROLLERS
from hil_common.robots import load_robot


def test_the_suite_covers_every_paper_controller_with_three_rates() -> None:
    results = benchmark_batch(repeats=1, population=3, duration_s=0.01)
    expected = [name for names in PAPER_CONTROLLERS.values() for name in names]
    assert list(results["runs"]) == expected
    for run in results["runs"].values():
        assert run["population"] == 3 and run["cycles"] >= 4
        rates = run["runs_per_min"]
        assert set(rates) == {"vectorised_1_process", "vectorised_2_processes", "scalar_1_process"}
        assert all(rate > 0.0 for rate in rates.values())
    table = format_batch(results)
    assert all(f"| {name} |" in table for name in expected)
    assert "target ≥ 1000 runs/min" in table
    assert "batch" in SUITES


def test_candidates_spread_the_parameters_of_every_law() -> None:
    for robot_name, names in PAPER_CONTROLLERS.items():
        robot = load_robot(robot_name)
        for name in names:
            members = candidates(load_controller(name, robot), 3)
            assert len(members) == 3
            assert members[0].params != members[2].params, name
