"""The loop's telemetry sample, field by field: what a lockstep run over the co-hosted emulator
hands the publisher agrees with what the run recorded (the loop builds the sample in field order,
so this is what catches two fields swapped), for a joint-space and an operational-space law."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from hil.loop.controller_loop import ControllerLoop, LoopOutcome, ServiceHooks
from hil.loop.session import cohosted_bus, plan_run, resolve_rig
from hil.telemetry.state import PHASE_TRAJECTORY, CycleSample
from hil.trajectories.base import OPERATIONAL

RUN = 7


def samples_of(rig_name: str, law: str, duration_s: float) -> tuple[list[CycleSample], LoopOutcome, bool]:
    """A lockstep run with service hooks: its samples, its outcome, whether its law is operational."""
    plan = plan_run(resolve_rig(rig_name), law, None, duration_s)
    rig, bus, emulator_bus = cohosted_bus(plan.rig, plan.robot, plan.trajectory, plan.start)
    samples: deque[CycleSample] = deque()
    hooks = ServiceHooks(
        run_number=RUN,
        samples=samples,
        inbox=deque(),
        end_of_run="disable",
        blend_cycles=50,
        on_trajectory_end=lambda outcome: None,
    )
    try:
        loop = ControllerLoop(rig, plan.robot, plan.controller, plan.trajectory, bus, plan.duration_s, False, hooks)
        outcome = loop.run()
    finally:
        bus.shutdown()
        emulator_bus.shutdown()
    return list(samples), outcome, plan.trajectory.space == OPERATIONAL


@pytest.mark.parametrize("rig_name, law", [("cicese", "sfc-ff"), ("scara", "pd-mbt")])
def test_each_field_of_the_sample_is_what_the_run_recorded(rig_name, law):
    samples, outcome, operational = samples_of(rig_name, law, 0.3)
    run = outcome.run
    assert len(samples) == len(run.time_s) > 0 and all(type(s) is CycleSample for s in samples)
    pairs = {
        "q_rad": run.q_rad,
        "dq_rad_s": run.dq_rad_s,
        "reference": run.reference,
        "position": run.position,
        "tau_nm": run.torque_nm,
    }
    for name, recorded in pairs.items():
        assert np.array_equal(np.array([getattr(s, name) for s in samples]), recorded), name
    assert [s.t_s for s in samples] == run.time_s.tolist()
    assert [s.compute_ns for s in samples] == run.compute_ns.tolist()
    assert [any(s.saturated) for s in samples] == run.saturated.tolist()
    assert {(s.run, s.phase, s.operational) for s in samples} == {(RUN, PHASE_TRAJECTORY, operational)}
    assert [s.cycle for s in samples] == list(range(len(samples)))
    stamps = [s.stamp_ns for s in samples]
    assert stamps == sorted(set(stamps)), "one SYNC instant per cycle, increasing"
    assert {s.lateness_ns for s in samples} == {0}, "lockstep is never late"
    assert all(s.latency_ns > 0 for s in samples), "SYNC to the last CURRENT_CMD takes time"
    # the current is the torque over the drive's torque constant, gear and direction: one ratio
    # per joint, and not the torque itself
    currents, torques = np.array([s.current_a for s in samples]), run.torque_nm
    assert not np.allclose(currents, torques)
    moving = np.abs(torques) > 1e-6
    for joint in (0, 1):
        ratio = currents[moving[:, joint], joint] / torques[moving[:, joint], joint]
        assert ratio.size and np.allclose(ratio, ratio[0]), joint


def test_the_two_laws_above_cover_both_spaces():
    assert samples_of("cicese", "sfc-ff", 0.01)[2] is False and samples_of("scara", "pd-mbt", 0.01)[2] is True
