"""Telemetry as the controller service publishes it, made from a finished loop run or from
nothing, to test and benchmark the recorder and the report without a service.

- :func:`run_samples`: the binary state samples of a :class:`~hil.loop.controller_loop.LoopOutcome`
  (one per cycle, phase 0), optionally followed by hold-phase samples;
- :func:`run_start_event`, :func:`run_end_event`: the two run events, as bytes;
- :func:`write_run`: all of that into a :class:`~hil.recording.writer.RecordingWriter`,
  through the same path as received Zenoh samples;
- :func:`synthetic_sample`, :func:`status_message`, :func:`stats_message`: a plausible
  sample, status and stats for soak tests.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Iterator

from hil.recording.writer import RecordingWriter
from hil.telemetry import messages, state
from hil.telemetry.keys import RigKeys
from hil.trajectories.base import OPERATIONAL

if TYPE_CHECKING:
    from hil.loop.controller_loop import LoopOutcome
    from hil.loop.session import RunPlan

NAN2 = (math.nan, math.nan)


def run_start_data(plan: "RunPlan", run: int) -> dict[str, Any]:
    """The data of the run-start event of ``plan`` as run number ``run``."""
    return {
        "run": run,
        "robot": plan.robot.name,
        "controller": plan.controller.name,
        "space": plan.controller.space,
        "trajectory": plan.trajectory.name,
        "period_s": plan.rig.period_s,
        "timing": plan.rig.timing,
        "gains": {},
        "rig": plan.rig.name,
        "duration_s": plan.duration_s,
    }


def run_start_event(plan: "RunPlan", run: int, stamp_ns: int) -> bytes:
    """The run-start event, as published on ``hil/<rig>/events``."""
    data = run_start_data(plan, run)
    return messages.dumps(messages.event(messages.EventKind.RUN_START, f"run {run} started", stamp_ns, **data))


def run_end_event(result: dict[str, Any], run: int, stamp_ns: int) -> bytes:
    """The run-end event carrying the controller's ``result``."""
    return messages.dumps(
        messages.event(messages.EventKind.RUN_END, f"run {run} ended", stamp_ns, run=run, result=result)
    )


def run_samples(
    plan: "RunPlan", outcome: "LoopOutcome", run: int = 1, stamp0_ns: int = 0, hold_cycles: int = 0
) -> Iterator[bytes]:
    """The binary state samples of a finished loop run, one per cycle.

    Parameters
    ----------
    plan, outcome
        What ran and what it left (:func:`hil.loop.session.run_in_process`).
    run
        The run number to put in the samples.
    stamp0_ns
        ``stamp_ns`` of cycle 0; cycle k is stamped ``stamp0_ns + k·T`` [ns].
    hold_cycles
        Hold-phase samples to add after the trajectory (phase 1, the last point held, with
        large errors so that any report that counts them is visibly wrong).
    """
    series, times = outcome.run, outcome.times
    arm = plan.robot.arm
    joints = plan.rig.joints
    period_ns = int(round(plan.rig.period_s * 1e9))
    operational = plan.controller.space == OPERATIONAL
    n = len(series.time_s)
    for k in range(n):
        q = (float(series.q_rad[k, 0]), float(series.q_rad[k, 1]))
        ref = (float(series.reference[k, 0]), float(series.reference[k, 1]))
        pos = (float(series.position[k, 0]), float(series.position[k, 1]))
        tau = (float(series.torque_nm[k, 0]), float(series.torque_nm[k, 1]))
        sat = bool(series.saturated[k])
        yield state.encode(
            run,
            k,
            state.PHASE_TRAJECTORY,
            float(series.time_s[k]),
            stamp0_ns + k * period_ns,
            int(times.lateness_ns[k]),
            int(series.compute_ns[k]),
            int(times.latency_ns[k]),
            q,
            (float(series.dq_rad_s[k, 0]), float(series.dq_rad_s[k, 1])),
            NAN2 if operational else ref,
            pos if operational else arm.forward_kinematics(q),
            ref if operational else NAN2,
            (ref[0] - pos[0], ref[1] - pos[1]),
            tau,
            (joints[0].current_a(tau[0]), joints[1].current_a(tau[1])),
            (sat, sat),
        )
    for h in range(hold_cycles):
        k = n + h
        yield state.encode(
            run,
            k,
            state.PHASE_HOLD,
            k * plan.rig.period_s,
            stamp0_ns + k * period_ns,
            0,
            0,
            0,
            (1.0, 1.0),
            (0.0, 0.0),
            NAN2 if operational else (2.0, 2.0),
            (0.5, 0.5),
            (1.5, 1.5) if operational else NAN2,
            (1.0, 1.0),
            (100.0, 100.0),
            (10.0, 10.0),
            (True, True),
        )


def write_run(
    writer: RecordingWriter,
    plan: "RunPlan",
    result: dict[str, Any],
    outcome: "LoopOutcome",
    run: int = 1,
    rig: str | None = None,
    hold_cycles: int = 0,
    with_start: bool = True,
    with_end: bool = True,
    receive0_ns: int = 1_000_000_000,
) -> int:
    """Write one run's telemetry into ``writer`` as the recorder would have received it:
    run-start event, one state sample per cycle (plus ``hold_cycles``), run-end event.

    Returns the number of state samples written. Receive times are ``receive0_ns + k·T``.
    """
    keys = RigKeys(rig or plan.rig.name)
    period_ns = int(round(plan.rig.period_s * 1e9))
    now = receive0_ns
    if with_start:
        writer.write_zenoh(keys.events, run_start_event(plan, run, now), messages.JSON_ENCODING, now)
    count = 0
    for payload in run_samples(plan, outcome, run, receive0_ns, hold_cycles):
        now = receive0_ns + count * period_ns
        writer.write_zenoh(keys.state, payload, state.BINARY_ENCODING, now)
        count += 1
        if count == len(outcome.run.time_s) and with_end:
            writer.write_zenoh(keys.events, run_end_event(result, run, now), messages.JSON_ENCODING, now)
    return count


def synthetic_sample(
    run: int, cycle: int, period_s: float, stamp_ns: int, phase: int = state.PHASE_TRAJECTORY
) -> bytes:
    """A plausible operational-space state sample of cycle ``cycle`` (a slow circle)."""
    t = cycle * period_s
    c, s = math.cos(t), math.sin(t)
    x = (0.5 + 0.1 * c, 0.2 + 0.1 * s)
    x_d = (x[0] + 1e-4, x[1] - 1e-4)
    return state.encode(
        run,
        cycle,
        phase,
        t,
        stamp_ns,
        1500,
        20_000,
        60_000,
        (0.3 * c, 0.6 * s),
        (-0.3 * s, 0.6 * c),
        NAN2,
        x,
        x_d,
        (1e-4, -1e-4),
        (2.0 * s, -c),
        (0.1 * s, -0.05 * c),
        (False, False),
    )


def status_message(rig: str, run: int, cycle: int, stamp_ns: int) -> bytes:
    """A status message of a running service."""
    return messages.dumps(
        {
            "rig": rig,
            "mode": "running",
            "holding": False,
            "controller": "pd",
            "space": "operational",
            "trajectory": "synthetic",
            "run": run,
            "cycle": cycle,
            "t_s": None,
            "end_of_run": "hold",
            "timing": "realtime",
            "stop_reason": None,
            "drives": [],
            "bad_frames": {},
            "encoder_misses": [0, 0],
            "stamp_ns": stamp_ns,
        }
    )


def stats_message(cycles: int, stamp_ns: int) -> bytes:
    """A stats message of a one-second window."""
    values: dict[str, Any] = {name: 0.0 for name, _, _ in messages.STATS_KEYS}
    values.update(window_s=1.0, cycles=cycles, telemetry_published=cycles, stamp_ns=stamp_ns)
    return messages.dumps(values)
