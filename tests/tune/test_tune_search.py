"""The search on an analytic problem (a fake executor): seeded runs repeat, a resumed run equals
an uninterrupted one, NSGA-II returns a non-dominated front, GA approaches the optimum."""

from __future__ import annotations

import numpy as np
import pytest

from hil.tune import search
from hil.tune.evaluate import EvalSpec
from hil.tune.objectives import PENALTY
from hil.tune.space import read_space
from hil_common import CONFIG_DIR
from hil_common.config import Table, load_toml

PD_FF = CONFIG_DIR / "controllers" / "pd-ff.toml"
OPTIMUM = np.array([70.0, 40.0])


class Analytic:
    """Results as a run would give them, from a formula of the candidate: rms_error is the distance
    to :data:`OPTIMUM`, torque_variation grows with the gains (so the two conflict); a candidate
    with kp1 > 190 'fails'."""

    name = "analytic"

    def __init__(self) -> None:
        self.calls = 0

    def evaluate(self, spec, candidates):
        self.calls += 1
        results = []
        for kp1, kp2 in candidates:
            if kp1 > 190.0:
                results.append({"error": "stopped"})
                continue
            distance = float(np.hypot(kp1 - OPTIMUM[0], kp2 - OPTIMUM[1]))
            results.append({"rms_joint_error_deg": [distance, distance], "torque_variation_nm": [kp1 + kp2, 0.0]})
        return results

    def close(self):
        pass


def _spec() -> EvalSpec:
    document = load_toml(PD_FF).data
    space = read_space(
        Table(
            {"parameters": {"gains.kp_nm_per_rad[0]": [5.0, 200.0], "gains.kp_nm_per_rad[1]": [1.0, 150.0]}}, "s.toml"
        ),
        document,
        str(PD_FF),
    )
    return EvalSpec(
        robot="cicese",
        controller_document=document,
        controller_path=str(PD_FF),
        space=space,
        trajectory="kelly-joint",
        duration_s=1.0,
        period_s=0.0025,
        substeps=16,
        start="hanging",
    )


def _run(objectives, generations, seed=3, checkpoint=None, interrupt_after=None):
    spec = _spec()
    setup = {"seed": seed, "objectives": list(objectives)}
    algorithm, state = search.start(spec, len(objectives), 8, seed, setup)
    if interrupt_after is None:
        return search.run(algorithm, state, spec, objectives, Analytic(), generations, checkpoint, lambda g: None)
    search.run(algorithm, state, spec, objectives, Analytic(), interrupt_after, checkpoint, lambda g: None)
    del algorithm, state  # the process ends: only the file remains
    algorithm, state = search.resume(checkpoint, setup)
    return search.run(algorithm, state, spec, objectives, Analytic(), generations, checkpoint, lambda g: None)


def test_the_same_seed_gives_the_same_search_and_another_seed_another():
    first, again, other = _run(("rms_error",), 5), _run(("rms_error",), 5), _run(("rms_error",), 5, seed=4)
    assert np.array_equal(first.x, again.x) and first.state.evaluated_x == again.state.evaluated_x
    assert first.state.evaluated_x != other.state.evaluated_x


def test_a_resumed_search_equals_an_uninterrupted_one(tmp_path):
    whole = _run(("rms_error",), 6)
    resumed = _run(("rms_error",), 6, checkpoint=tmp_path / "c.pkl", interrupt_after=2)
    assert resumed.state.evaluated_x == whole.state.evaluated_x
    assert resumed.state.evaluated_f == whole.state.evaluated_f
    assert np.array_equal(resumed.x, whole.x) and np.array_equal(resumed.f, whole.f)
    assert [g.index for g in resumed.state.history] == list(range(1, 7))


def test_resuming_another_setup_is_refused(tmp_path):
    _run(("rms_error",), 1, checkpoint=tmp_path / "c.pkl", interrupt_after=1)
    with pytest.raises(search.CheckpointError, match="seed was 3, now 9"):
        search.resume(tmp_path / "c.pkl", {"seed": 9, "objectives": ["rms_error"]})
    (tmp_path / "junk.pkl").write_bytes(b"not a pickle")
    with pytest.raises(search.CheckpointError, match="not a hil tune checkpoint"):
        search.resume(tmp_path / "junk.pkl", {})


def test_ga_approaches_the_optimum_and_failures_are_kept():
    found = _run(("rms_error",), 15)
    history = found.state.history
    assert found.x.shape == (1, 2) and found.f[0, 0] < 3.0, found  # from ~50 at random
    assert history[-1].best[0] <= history[0].best[0]
    assert all(later.best[0] <= earlier.best[0] for earlier, later in zip(history, history[1:]))
    assert history[-1].evaluations == len(found.state.evaluated_x)
    assert all(f["error"] == "stopped" and f["values"][0] > 190 for f in found.state.failures)


def test_nsga2_front_is_non_dominated_and_sorted():
    found = _run(("rms_error", "torque_variation"), 8)
    f = found.f
    assert len(f) >= 3 and np.all(f < PENALTY)
    assert np.all(np.diff(f[:, 0]) >= 0)
    for i in range(len(f)):
        others = np.delete(f, i, axis=0)
        assert not np.any(np.all(others <= f[i], axis=1) & np.any(others < f[i], axis=1)), f[i]
    chosen = search.compromise(f)
    assert 0 <= chosen < len(f)


def test_compromise_is_nearest_the_ideal_point():
    front = np.array([[0.0, 10.0], [4.0, 4.0], [10.0, 0.0]])
    assert search.compromise(front) == 1
