"""The 10-minute realtime soak (marked ``soak``, not in the default run):
``pytest -m soak tests/faults/test_soak.py -s``; ``HIL_SOAK_S`` shortens it for a try."""

from __future__ import annotations

import json
import os

import pytest

from hil.faults.soak import plan_faults, run_soak

SOAK_S = float(os.environ.get("HIL_SOAK_S", "600"))
#: RSS may grow by at most this over the soak [MB] (per-run arrays are allocated per run).
RSS_GROWTH_MB = 30.0


def test_the_fault_plan_is_seeded_and_spread_over_the_run():
    plan = plan_faults(600.0, (3.0, 6.0), seed=1)
    assert plan == plan_faults(600.0, (3.0, 6.0), seed=1) and plan != plan_faults(600.0, (3.0, 6.0), seed=2)
    gaps = [b.at_s - a.at_s for a, b in zip(plan, plan[1:])]
    assert 3.0 <= min(gaps) and max(gaps) <= 6.0 and plan[-1].at_s <= 598.0 and len(plan) >= 100
    assert {f.spec.split(":")[0] for f in plan} == {
        "encoder-freeze",
        "encoder-jump",
        "drive-fault",
        "drive-silent",
        "corrupt",
        "drop",
        "error-frames",
        "bus-off",
    }


@pytest.mark.soak
def test_soak_every_safe_stop_is_explained_and_memory_stays_flat(tmp_path):
    report = run_soak(SOAK_S, seed=1, workdir=tmp_path).as_dict()
    print(json.dumps(report, indent=1, default=str))
    assert report["unexplained"] == [], report["unexplained"]
    assert report["safe_stops"] >= 10 and report["runs"] >= 10
    assert report["rss_mb_end"] - report["rss_mb_start"] <= RSS_GROWTH_MB
    assert report["recorded_events"] > 0
