"""``hil bench controllers`` prints finite numbers for every law and the ratio to pd-mbt."""

from __future__ import annotations

import json

from hil.cli import main


def test_bench_controllers_small_run_prints_every_law(capsys, tmp_path):
    assert main(["bench", "controllers", "--batches", "3", "--cases", "20", "--out", str(tmp_path), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    laws = record["laws"]
    assert set(laws) == {
        "pd",
        "pd-mbt",
        "pd-fm-accurate",
        "pd-fm-lowcost",
        "pd-ff",
        "sfc-ff",
        "pd-fm-accurate (exact maps)",
    }
    assert laws["pd-mbt"]["ratio_to_pd_mbt"] == 1.0
    for entry in laws.values():
        assert 0 < entry["median_us"] <= entry["p99_us"]
        assert entry["operations"]["total"] > 10
    # PD needs no inertia matrix and no inverse Jacobian: fewer operations than PD+MBT.
    assert laws["pd"]["operations"]["total"] < laws["pd-mbt"]["operations"]["total"]
    assert "cpu" in record["machine"] and record["command"].startswith("hil bench")
    assert (tmp_path / "controllers.md").read_text().count("|") > 20


def test_bench_refuses_zero_batches_as_bad_input(capsys):
    assert main(["bench", "controllers", "--batches", "0", "--no-write"]) == 2
    assert "--batches" in capsys.readouterr().err
