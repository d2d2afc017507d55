"""The fault scenarios of ``hil faults run``: each injects one fault into a whole rig and checks
the safe behaviour, measuring the time to safe.

Each scenario builds a :class:`hil.faults.stand.ScenarioStand` (emulator ↔ fault proxy ↔ controller
service, Zenoh, MCAP recorder), starts a run of the rig robot's task in lockstep, injects its fault
at :data:`FAULT_AT_S` = 0.5 s (cycle 500 at 1 kHz, 200 at 400 Hz: :func:`fault_cycle`), and
checks what a bench engineer needs to be true:
the mode the service ends in, the drives' state and current in the emulator, the stop's kind,
that the recording holds the event that says why, that no resume happens by itself. Lockstep
makes a run deterministic, so a fault-free run of the same task is the reference for the ones
that must not change the result.

The scenarios act on frames by role (:mod:`drivers.frame_roles`), so each runs on every
drive protocol; where a protocol lacks what a scenario tests (a CRC, a SYNC counter, a wrapping
counter) the scenario says "n/a for <protocol>" with the reason, or checks the protocol's
equivalent and says which (CiA 402's heartbeat consumer for the command watchdog, its INT32
position wrap for the 24-bit one).

Cycle numbers, durations and thresholds derive from the rig: its period, counts per radian, its
``[safety]`` limits and its controller's figures (operational-space ``max_error_m`` or
joint-space ``rms_joint_error_deg``), so the same scenarios run on the SCARA (1 kHz) and on the
CICESE arm (400 Hz, vertical, holding at the end of a run).

Time to safe is given in cycles (plant time, deterministic) from the fault's first effect to
the cycle that sent zero current, and on the wall clock from the detection to the drives'
confirmation in STATUS. Scenarios that kill or stop the controller process need a kernel CAN
channel between processes (:mod:`hil.faults.process_scenarios`).
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, Callable

import numpy as np

from drivers.frame_roles import FrameRoles, frame_roles
from drivers.rig import Rig, load_rig
from hil.control import load_controller
from hil.control.base import Controller
from hil.faults.stand import ScenarioStand
from hil.loop.controller_loop import LoopOutcome
from hil.loop.outcome import StopKind
from hil.recording.reader import Recording
from hil.run.start import start_state
from hil.supervisor import Mode
from hil.telemetry.messages import EventKind
from hil.trajectories import load_trajectory
from hil_common.robots import load_robot

#: When faults start, into the task [s]: cycle 500 of the SCARA's 1 kHz, 200 of the CICESE's
#: 400 Hz (:func:`fault_cycle`).
FAULT_AT_S = 0.5
#: Length of each scenario's run [s].
RUN_S = 1.5


@dataclass
class Observation:
    """What a scenario saw.

    Attributes
    ----------
    observed
        One line: what happened.
    time_to_safe
        One line with units (cycles, plant and wall milliseconds), or ``-`` where nothing had
        to be made safe.
    time_to_safe_ms
        Plant milliseconds from the fault to the zero current (None: not applicable).
    checks
        Each assertion by name with its result.
    details
        Numbers for ``--json``.
    """

    observed: str = ""
    time_to_safe: str = "-"
    time_to_safe_ms: float | None = None
    checks: list[tuple[str, bool]] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)
    #: Why the scenario does not apply to the rig's protocol (None: it does).
    not_applicable: str | None = None

    def check(self, name: str, condition: bool) -> bool:
        """Record an assertion."""
        self.checks.append((name, bool(condition)))
        return bool(condition)

    @property
    def passed(self) -> bool:
        """Every check held (and there was at least one)."""
        return bool(self.checks) and all(ok for _, ok in self.checks)

    @property
    def failed_checks(self) -> list[str]:
        """The names of the checks that did not hold."""
        return [name for name, ok in self.checks if not ok]


#: A scenario run in this process on a rig: ``body(rig_name)``.
InProcessBody = Callable[[str], "Observation"]
#: A process scenario: ``body(rig_name, can_spec)`` (a kernel CAN channel two processes share).
ProcessBody = Callable[[str, str], "Observation"]


@dataclass(frozen=True)
class Scenario:
    """One fault and the safe behaviour it must lead to.

    Attributes
    ----------
    number, name
        As listed by ``hil faults run --list``.
    fault
        What is injected, one line.
    expected
        The safe behaviour, one line.
    body
        Runs it: ``body(rig_name) -> Observation``; a ``kernel-can`` one
        ``body(rig_name, can_spec) -> Observation``.
    needs
        ``kernel-can`` for the process scenarios (a CAN channel shared between processes).
    """

    number: int
    name: str
    fault: str
    expected: str
    body: InProcessBody | ProcessBody
    needs: str = ""


# -- shared steps -----------------------------------------------------------------------------


def _recorded_fault(recording: Recording | None, kind: str | None) -> bool:
    """The recording holds a ``fault`` event of the stop's kind."""
    if recording is None:
        return False
    return any(
        e.message.get("kind") == "fault" and e.message.get("data", {}).get("stop_kind") == kind
        for e in recording.events
    )


def _safe_stop(
    stand: ScenarioStand, obs: Observation, kinds: tuple[str, ...], fault_cycle: int | None = None
) -> LoopOutcome | None:
    """Wait for the safe stop and check the common facts: fault mode, the stop's kind, drives
    zeroed and out of ENABLED, and a start refused until clear-fault. Returns the outcome."""
    stand.wait_mode(("fault",))
    outcome = stand.service.last_outcome
    if not stand.drives_safe():
        stand.wait("the drives zeroed and out of enabled", stand.drives_safe, 3.0)
    obs.check("mode fault", stand.service.mode == Mode.FAULT)
    kind = outcome.stop_kind if outcome else None
    obs.check(f"stop kind in {kinds}", kind in kinds)
    obs.check("drives zero current, not enabled", stand.drives_safe())
    refused = stand.command("start")
    obs.check(
        "start refused until clear-fault", not refused["ok"] and "clear-fault first" in str(refused.get("reason"))
    )
    if outcome is not None and outcome.time_to_safe is not None:
        period_s = stand.rig.period_s
        detected = outcome.stop_cycle
        record = outcome.time_to_safe
        start = round(FAULT_AT_S / period_s) if fault_cycle is None else fault_cycle
        cycles = None if detected is None else detected - start
        confirmed = record.get("confirmed_after_ms")
        obs.time_to_safe_ms = None if cycles is None else float(cycles) * period_s * 1e3
        obs.details["time_to_safe_cycles"] = cycles
        obs.time_to_safe = f"{cycles} cycles; 0 A {record.get('zeroed_after_us') or 0:.0f} µs, drives confirmed " + (
            f"{confirmed:.1f} ms" if confirmed is not None else "never"
        )
        obs.details.update(
            stop_kind=kind, stop_reason=outcome.stop_reason, time_to_safe=record, drive_states=stand.drive_states()
        )
        obs.observed = f"{outcome.stop_reason}; drives {', '.join(stand.drive_states())}"
    return outcome


def _check_recorded(stand: ScenarioStand, obs: Observation, kind: str | None) -> None:
    """Check that the closed stand's recording says why the run stopped: a ``fault`` event of
    the stop's ``kind`` (nothing to check for None: the run did not stop)."""
    if kind is not None:
        obs.check("the recording holds the fault event", _recorded_fault(stand.recording, kind))


def _fault_run(
    rig: str,
    kinds: tuple[str, ...],
    *,
    emulator_faults: tuple[str, ...] = (),
    bus_faults: tuple[str, ...] = (),
    controller: str | Controller | None = None,
    fault_cycle: int | None = None,
    rig_override: Rig | None = None,
) -> tuple[Observation, LoopOutcome | None]:
    """A run that must end in a safe stop of one of ``kinds``."""
    obs = Observation()
    with ScenarioStand(
        rig_override or scenario_rig(rig),
        emulator_faults=emulator_faults,
        bus_faults=bus_faults,
        controller=controller,
        duration_s=RUN_S,
    ) as stand:
        stand.start_run()
        outcome = _safe_stop(stand, obs, kinds, fault_cycle)
        obs.details["drive_faults"] = stand.emulator.summary()["faults"]
    _check_recorded(stand, obs, outcome.stop_kind if outcome else None)
    return obs, outcome


def _clean_run_outcome(stand: ScenarioStand, obs: Observation) -> LoopOutcome | None:
    """Wait for the run to end by itself (holding), checking it was not stopped."""
    stand.wait("the trajectory's end", lambda: stand.service.holding or stand.service.mode == Mode.FAULT, 30.0)
    stand.wait("the run-end summary", lambda: stand.service.last_result is not None, 10.0)
    obs.check("the run completed (holding, not in fault)", stand.service.holding and stand.service.mode == Mode.IDLE)
    return stand.service.last_outcome


@lru_cache(maxsize=4)
def scenario_rig(rig_name: str) -> Rig:
    """The rig as the scenarios run it: lockstep, a lost ENCODER frame given up after 0.1 s
    (threads of one process hand a frame over in well under a millisecond, but a loaded CI
    host stalls them for tens) and the lockstep wall-clock watchdog at 0.5 s (a silent
    controller, not a host stall)."""
    rig = load_rig(rig_name)
    return replace(
        rig,
        timing="lockstep",
        loop=replace(rig.loop, lockstep_deadline_s=0.1),
        emulator=replace(rig.emulator, lockstep_wall_watchdog_s=0.5),
    )


@lru_cache(maxsize=8)
def roles_of(rig_name: str) -> FrameRoles:
    """The rig protocol's frames by role."""
    return frame_roles(scenario_rig(rig_name))


def cycles_of(rig: str, seconds: float) -> int:
    """``seconds`` of plant time in the rig's control periods (rounded)."""
    return int(round(seconds / scenario_rig(rig).period_s))


def fault_cycle(rig: str) -> int:
    """The cycle (SYNC number) at which faults start: :data:`FAULT_AT_S` into the task."""
    return cycles_of(rig, FAULT_AT_S)


def fault_sync(rig: str) -> int:
    """Proxy faults count SYNCs from 1: the SYNC of cycle k is the (k + 1)-th."""
    return fault_cycle(rig) + 1


def counts_per_rad(rig: str, joint: int) -> float:
    """Encoder counts per joint radian of ``joint`` (0-based) [counts/rad]."""
    drive = scenario_rig(rig).joints[joint]
    return float(drive.counts_from_home(1.0) - drive.counts_from_home(0.0))


def jump_counts(rig: str, joint: int) -> int:
    """The size of scenario 12's jump [counts]: three times the rig's ``encoder_jump_rad`` of
    ``joint`` (0-based), rounded up to 10 000 counts (10 000 = 0.15 rad on the SCARA, 3.1 × its
    0.05 rad; 50 000 = 0.31 rad on the CICESE arm, 3.1 × its 0.1 rad)."""
    safety = scenario_rig(rig).safety
    assert safety is not None
    return int(math.ceil(3.0 * safety.encoder_jump_rad[joint] * abs(counts_per_rad(rig, joint)) / 10_000) * 10_000)


def figures(result: dict[str, Any]) -> list[str]:
    """The tracking figures a run reports (operational-space ``max_error_m`` …, or joint-space
    ``rms_joint_error_deg``), in the order the scenarios quote them."""
    return [
        key
        for key in ("max_error_m", "rms_error_m", "var_error_m2", "rms_joint_error_deg", "peak_torque_nm")
        if result.get(key) is not None
    ]


def _error_versus(result: dict[str, Any], ref: dict[str, Any]) -> str:
    """``max error X m (fault-free Y)`` of an operational-space run, or the joint-space figure."""
    if ref.get("max_error_m") is not None:
        return f"max error {result.get('max_error_m')} m (fault-free {ref.get('max_error_m')})"
    return f"{headline(result)} (fault-free {headline(ref).partition(' ')[2]})"


def headline(result: dict[str, Any]) -> str:
    """The run's first tracking figure, as ``name value``."""
    keys = figures(result)
    if not keys:
        return "no tracking figure"
    value = result[keys[0]]
    shown = f"[{', '.join(f'{v:.4g}' for v in value)}]" if isinstance(value, (list, tuple)) else f"{value:.4g}"
    return f"{keys[0]} {shown}"


def not_applicable(rig: str, why: str) -> Observation:
    """A scenario that does not apply to ``rig``'s protocol, and why."""
    protocol = roles_of(rig).protocol
    return Observation(observed=f"n/a for {protocol}: {why}", not_applicable=f"n/a for {protocol}: {why}")


#: Fault names of a drive's own command watchdog or heartbeat consumer, per protocol.
_WATCHDOG_FAULT = re.compile(r"watchdog|heartbeat|life ?guard", re.IGNORECASE)


@lru_cache(maxsize=8)
def reference(rig_name: str, controller: str | None = None) -> dict[str, Any]:
    """The fault-free run of the scenarios' task (with the rig's law, or ``controller``): its
    result, largest per-cycle steps and its torques (``torque_nm``, shape (cycles, 2) [N·m])."""
    with ScenarioStand(scenario_rig(rig_name), controller=controller, duration_s=RUN_S) as stand:
        stand.start_run()
        obs = Observation()
        _clean_run_outcome(stand, obs)
        result = dict(stand.service.last_result or {})
        outcome = stand.service.last_outcome
    q1 = outcome.run.q_rad[:, 0] if outcome is not None else np.zeros(1)
    torque = outcome.run.torque_nm if outcome is not None else np.zeros((1, 2))
    return {
        "result": result,
        "q1_min": float(q1.min()),
        "q1_max": float(q1.max()),
        "torque_nm": torque,
        **_steps(outcome),
    }


@lru_cache(maxsize=8)
def switch_target(rig: str) -> str:
    """The law scenario 14 switches to: ``pd`` where it has gains for the rig's robot (the SCARA),
    else the first controller file of ``configs/controllers`` for the robot other than the rig's
    own (``pd-ff`` on the CICESE arm, whose rig runs ``sfc-ff``).

    Raises
    ------
    LookupError
        When the robot has no second law.
    """
    from hil.control.registry import PairingError
    from hil_common import CONFIG_DIR

    base = scenario_rig(rig)
    robot = load_robot(base.robot)
    names = ["pd"] + sorted(path.stem for path in (CONFIG_DIR / "controllers").glob("*.toml"))
    for name in names:
        if name == base.controller:
            continue
        try:
            load_controller(name, robot)
        except PairingError:
            continue
        return name
    raise LookupError(f"no controller file for robot {base.robot!r} other than {base.controller!r}")


def law_gap_nm(rig: str, other: str) -> float:
    """The largest difference between the torques of the rig's law and of ``other`` over the
    fault-free task from :func:`fault_cycle` on [N·m] (what a switch between them must blend:
    35 N·m between the SCARA's pd-fm-lowcost and pd)."""
    own, theirs = reference(rig)["torque_nm"], reference(rig, other)["torque_nm"]
    n, start = min(len(own), len(theirs)), fault_cycle(rig)
    return float(np.abs(own[start:n] - theirs[start:n]).max()) if n > start else math.nan


def _scalars(ref: dict[str, Any]) -> dict[str, Any]:
    """A reference without its per-cycle arrays (for ``details``)."""
    return {k: v for k, v in ref.items() if not isinstance(v, np.ndarray)}


def _steps(outcome: LoopOutcome | None) -> dict[str, Any]:
    """Largest per-cycle changes of the velocity estimate and the torque of a run."""
    if outcome is None or len(outcome.run.time_s) < 2:
        return {"dq_step_max": math.nan, "tau_step_max": math.nan, "cycles": 0}
    dq, tau = outcome.run.dq_rad_s, outcome.run.torque_nm
    return {
        "dq_step_max": float(np.abs(np.diff(dq, axis=0)).max()),
        "tau_step_max": float(np.abs(np.diff(tau, axis=0)).max()),
        "cycles": len(outcome.run.time_s),
    }


def _same_result(obs: Observation, rig: str, result: dict[str, Any]) -> None:
    """The run's tracking figures equal the fault-free run's."""
    ref = reference(rig)["result"]
    keys = figures(ref)
    obs.check(f"result equals the fault-free run ({', '.join(keys)})", all(result.get(k) == ref.get(k) for k in keys))
    obs.details["reference"] = {k: ref.get(k) for k in keys}
    obs.details["result"] = {k: result.get(k) for k in keys}


# -- the scenarios ----------------------------------------------------------------------------


def commands_stop(rig: str) -> Observation:
    """2: the proxy drops every CURRENT_CMD from cycle 500 while SYNC and DRIVE_CONTROL pass."""
    obs = Observation()
    roles = roles_of(rig)
    # what the drives' watchdog watches: the commands (hil-drive, ODrive), or the controller's
    # heartbeat (CiA 402's consumer heartbeat: a CANopen drive does not watch its RPDOs)
    feed = "current-cmd" if roles.ids("watchdog-feed") == roles.ids("command") else "watchdog-feed"
    with ScenarioStand(
        scenario_rig(rig),
        bus_faults=(f"drop:frame={feed},direction=to-drives,at_sync={fault_sync(rig)}",),
        duration_s=RUN_S,
    ) as stand:
        stand.start_run()
        outcome = _safe_stop(stand, obs, ("drive-fault",))
        faults = stand.emulator.summary()["faults"]
        watchdog = [f for f in faults if _WATCHDOG_FAULT.search(str(f["fault"]))]
        period, limit = stand.rig.period_s, stand.rig.watchdog_s
        last_command_s = (
            fault_cycle(rig) - 1
        ) * period  # the last command accepted holds from the SYNC before the fault's
        trip_s = [f["plant_time_s"] - last_command_s for f in watchdog]
        obs.check("both drives tripped their watchdog", len(watchdog) == 2)
        obs.check(
            f"within watchdog_s + one period ({(limit + period) * 1e3:g} ms plant)",
            bool(trip_s) and max(trip_s) <= limit + period + 1e-9,
        )
        # up to the trip: CiA 402's heartbeat consumer runs on the wall clock and may trip a few
        # cycles before watchdog_s of plant time (16 ms seen on a loaded host), ending the run
        tripped_cycle = round(min(f["plant_time_s"] for f in watchdog) / period) if watchdog else fault_cycle(rig)
        obs.check(
            f"SYNCs kept reaching the drives until the trip (other traffic continued: {stand.emulator.syncs})",
            bool(watchdog) and stand.emulator.syncs >= tripped_cycle,
        )
        if trip_s:
            obs.time_to_safe_ms = max(trip_s) * 1e3
            obs.time_to_safe = (
                f"watchdog {max(trip_s) * 1e3:.1f} ms plant after the last valid command (limit "
                f"{(limit + period) * 1e3:g} ms)"
            )
        trips = ", ".join(f"{f['plant_time_s']:.3f}" for f in watchdog)
        obs.details["dropped"] = feed
        obs.observed = (
            ""
            if feed == "current-cmd"
            else "the controller's heartbeat dropped (the drives' consumer heartbeat is CiA 402's command watchdog): "
        ) + (
            f"drives {', '.join(stand.drive_states())} at plant {trips} s; controller stop: "
            f"{outcome.stop_kind if outcome else None}"
        )
    _check_recorded(stand, obs, "drive-fault")
    return obs


def encoder_bursts(rig: str) -> Observation:
    """4: bursts of lost ENCODER frames: short ones are held over, N in a row stop the run."""
    misses = scenario_rig(rig).loop.max_consecutive_misses
    short = misses - 1
    first = cycles_of(rig, 0.2)  # the short bursts at 0.2 s and 0.35 s, the long one at FAULT_AT_S
    obs, outcome = _fault_run(
        rig,
        ("encoder-missing",),
        bus_faults=(
            f"drop:frame=encoder,node=1,direction=to-controller,at_sync={first + 1},burst={short}",
            f"drop:frame=encoder,node=1,direction=to-controller,at_sync={cycles_of(rig, 0.35) + 1},burst={short}",
            f"drop:frame=encoder,node=1,direction=to-controller,at_sync={fault_sync(rig)},burst=50",
        ),
        fault_cycle=fault_cycle(rig) + misses - 1,
    )
    if outcome is not None:
        q = outcome.run.q_rad[:, 0]
        held = bool(np.all(q[first : first + short] == q[first - 1])) if len(q) > first + short else False
        obs.check(f"a burst of {short} is held over (the angle stays at its last value)", held)
        obs.check(
            f"the run went on past both short bursts ({outcome.encoder_misses[0]} misses counted)",
            len(q) >= fault_cycle(rig) and outcome.encoder_misses[0] >= 2 * short + misses,
        )
        obs.check(
            f"safe stop after {misses} misses in a row",
            outcome.stop_cycle == fault_cycle(rig) + misses - 1,
        )
    return obs


def _late_and_reordered(rig: str) -> tuple[str, ...]:
    """Scenario 5's faults: every 0.1 s from :data:`FAULT_AT_S` node 1's ENCODER 150 ms late (later
    than the deadline: it answers an older SYNC when it arrives), and 50 ms after each, node 2's
    held back and sent after the next frame that passes."""
    every = cycles_of(rig, 0.1)
    return (
        f"delay:frame=encoder,node=1,direction=to-controller,delay_s=0.15,at_sync={fault_sync(rig)},burst=1,every={every}",
        f"reorder:frame=encoder,node=2,direction=to-controller,at_sync={fault_sync(rig) + cycles_of(rig, 0.05)},burst=1,every={every}",
    )


def delayed_reordered(rig: str) -> Observation:
    """5: late and reordered ENCODER frames are rejected by their SYNC counter; no velocity spike."""
    if "counter" not in roles_of(rig).detects:
        return _late_without_counter(rig)
    obs = Observation()
    base = scenario_rig(rig)
    with ScenarioStand(
        base,
        bus_faults=_late_and_reordered(rig),
        duration_s=RUN_S,
    ) as stand:
        stand.start_run()
        outcome = _clean_run_outcome(stand, obs)
        rejected = stand.service.drives.health.rejected
        steps = _steps(outcome)
        ref = reference(rig)
        obs.check(f"late and reordered frames rejected as stale ({rejected['stale']})", rejected["stale"] >= 4)
        # A rejected frame holds the cycle's velocity over; the next estimate spans two periods, so
        # its step is up to two cycles' worth of the fault-free change (a late frame taken as fresh
        # would step by the whole velocity: 150 ms old). The vertical arm under gravity uses that
        # much (1.5 × on the CICESE arm), the SCARA barely any.
        obs.check(
            f"largest velocity step {steps['dq_step_max']:.3f} rad/s ≤ 2 × the fault-free "
            f"{ref['dq_step_max']:.3f} (a held-over cycle: the next estimate spans two periods)",
            steps["dq_step_max"] <= 2.0 * ref["dq_step_max"],
        )
        obs.observed = (
            f"{rejected['stale']} stale frames rejected, {sum(outcome.encoder_misses) if outcome else '?'} "
            f"cycles held over; largest q̇ step {steps['dq_step_max']:.3f} rad/s (fault-free "
            f"{ref['dq_step_max']:.3f})"
        )
        obs.details.update(rejected=dict(rejected), steps=steps, reference_steps=_scalars(ref))
    return obs


_STOPS_ON_BAD_READING = (
    "encoder-jump",
    "position",
    "workspace",
    "velocity",
    "torque-rate",
    "corrupted-frames",
    "drive-fault",
    "encoder-missing",
    "encoder-frozen",
)


def _ends_safe(stand: ScenarioStand, obs: Observation) -> LoopOutcome | None:
    """Wait for the run's end or a safe stop; check that either the run completed or it stopped
    with the drives safe. Notes which in ``details``."""
    stand.wait(
        "the trajectory's end or a safe stop", lambda: stand.service.holding or stand.service.mode == Mode.FAULT, 30.0
    )
    stand.wait("the run-end summary", lambda: stand.service.last_result is not None, 10.0)
    outcome = stand.service.last_outcome
    stopped = stand.service.mode == Mode.FAULT
    if stopped and not stand.drives_safe():
        stand.wait("the drives zeroed and out of enabled", stand.drives_safe, 3.0)
    completed = stand.service.holding and stand.service.mode == Mode.IDLE
    kind = outcome.stop_kind if outcome and stopped else None
    obs.check(
        "the run completed, or stopped safely (drives zero torque, not enabled)",
        completed or (stopped and stand.drives_safe() and kind in _STOPS_ON_BAD_READING),
    )
    obs.details.update(
        completed=completed, stop_kind=kind, stop_reason=outcome.stop_reason if outcome and stopped else None
    )
    return outcome


def _late_without_counter(rig: str) -> Observation:
    """5 on a protocol whose samples do not name their SYNC (CANopen, ODrive): a late frame
    arriving before the fresh one is taken as the cycle's reading. What it does to the run is
    measured; it must end safe."""
    obs = Observation()
    with ScenarioStand(
        scenario_rig(rig),
        bus_faults=_late_and_reordered(rig),
        duration_s=RUN_S,
    ) as stand:
        stand.start_run()
        outcome = _ends_safe(stand, obs)
        rejected = stand.service.drives.health.rejected
        late = {k: rejected[k] for k in ("stale", "repeated") if k in rejected}
        steps, ref = _steps(outcome), reference(rig)
        faults = stand.proxy.summary()["faults"]
        how = (
            f"stopped: {obs.details['stop_reason']}"
            if obs.details["stop_kind"]
            else f"completed; largest q̇ step {steps['dq_step_max']:.3f} rad/s (fault-free {ref['dq_step_max']:.3f}), "
            + _error_versus(stand.service.last_result or {}, ref["result"])
        )
        obs.observed = (
            f"no SYNC counter: {faults[0]['delayed']} delayed, {faults[1]['reordered']} reordered; the "
            f"controller counted {late or 'nothing'} (a late frame before the fresh one is a reading); {how}"
        )
        obs.details.update(rejected=dict(rejected), steps=steps, reference_steps=_scalars(ref), proxy=faults)
    return obs


def duplicates(rig: str) -> Observation:
    """6: every frame duplicated for 300 cycles, both ways: the copies are ignored."""
    obs = Observation()
    if "counter" in roles_of(rig).detects:
        faults: tuple[str, ...] = (f"duplicate:frame=any,direction=both,at_sync={fault_sync(rig)},burst=1500",)
    else:
        # Without a counter a copy of the sample request cannot be told from the next one: the
        # lockstep emulator would advance its plant a second period (on a real bus the drives
        # answer twice, which the controller rejects as repeated). Every other frame is copied.
        faults = tuple(
            f"duplicate:frame={frame},direction={direction},at_sync={fault_sync(rig)},burst={burst}"
            for frame, direction, burst in (
                ("encoder", "to-controller", 600),
                ("current-cmd", "to-drives", 600),
                ("status", "to-controller", 50),
                ("watchdog-feed", "to-drives", 300),
            )
        )
    with ScenarioStand(scenario_rig(rig), bus_faults=faults, duration_s=RUN_S) as stand:
        stand.start_run()
        _clean_run_outcome(stand, obs)
        controller = stand.service.drives.health.rejected.get("repeated", 0)
        drives = sum(d["rejected_frames"].get("repeated", 0) for d in stand.emulator.summary()["drives"])
        syncs = stand.emulator.summary()["bus_rejected_frames"].get("repeated", 0)
        if "counter" in roles_of(rig).detects:
            obs.check(f"the controller rejected the repeated ENCODER frames ({controller})", controller >= 200)
            obs.check(f"the drives rejected the repeated commands ({drives})", drives >= 200)
            obs.check(f"the drives ignored the repeated SYNCs ({syncs})", syncs >= 100)
        else:  # no counters: a copy is the same value again; what counts is the result
            obs.details.update(repeated={"controller": controller, "drives": drives, "sample_requests": syncs})
        _same_result(obs, rig, stand.service.last_result or {})
        copies = sum(f["duplicated"] for f in stand.proxy.summary()["faults"])
        obs.observed = (
            (
                f"{controller} repeats rejected by the controller, {drives} commands and {syncs} SYNCs by the "
                "drives; result unchanged"
            )
            if "counter" in roles_of(rig).detects
            else (
                f"{copies} copies of samples, commands, status and heartbeats (not of the sample request: no counter); "
                f"{controller} repeated samples rejected by the controller; result "
                + ("unchanged" if obs.passed else "changed")
            )
        )
    return obs


def corrupted(rig: str) -> Observation:
    """7: every other ENCODER frame of node 1 has bits flipped: CRC rejects, fault after N."""
    if "crc" not in roles_of(rig).detects:
        return _corrupted_without_crc(rig)
    limit = scenario_rig(rig).safety.bad_frame_limit  # type: ignore[union-attr]
    obs, outcome = _fault_run(
        rig,
        ("corrupted-frames",),
        bus_faults=(
            f"corrupt:frame=encoder,node=1,direction=to-controller,bits=3,at_sync={fault_sync(rig)},burst=1,every=2",
        ),
    )
    if outcome is not None:
        crc = outcome.rejected.get("crc", 0)
        obs.check(f"rejected by CRC ({crc}), never acted on", crc == limit + 1)
        obs.details["rejected"] = outcome.rejected
    return obs


def _corrupted_without_crc(rig: str) -> Observation:
    """7 on a protocol without CRC: the same corruption in the closed loop must end safe; and
    the census of :func:`hil.faults.corruption.census` says how many corrupted samples the
    protocol's checks reject, how many the supervisor catches, and how many are accepted."""
    from hil.faults.corruption import census

    obs = Observation()
    with ScenarioStand(
        scenario_rig(rig),
        bus_faults=(
            f"corrupt:frame=encoder,node=1,direction=to-controller,bits=3,at_sync={fault_sync(rig)},burst=1,every=2",
        ),
        duration_s=RUN_S,
    ) as stand:
        stand.start_run()
        outcome = _ends_safe(stand, obs)
        rejected = {k: v for k, v in (outcome.rejected if outcome else {}).items() if v}
        corrupted = stand.proxy.summary()["faults"][0]["corrupted"]
    _check_recorded(stand, obs, obs.details.get("stop_kind"))
    if outcome is not None and obs.details.get("stop_kind"):
        period_s = scenario_rig(rig).period_s
        detected = outcome.stop_cycle
        cycles = None if detected is None else detected - fault_cycle(rig)
        obs.details["time_to_safe_cycles"] = cycles
        obs.time_to_safe_ms = None if cycles is None else cycles * period_s * 1e3
        obs.time_to_safe = f"{cycles:.0f} cycles" if cycles is not None else "-"
    one, three = census(rig, bits=1), census(rig, bits=3)
    obs.details.update(rejected=rejected, corrupted=corrupted, census_1bit=one, census_3bit=three)
    loop = (
        f"stopped after {corrupted} corrupted ({obs.details['stop_kind']}: {obs.details['stop_reason']})"
        if obs.details.get("stop_kind")
        else f"completed with {corrupted} corrupted"
    )
    obs.observed = (
        f"no CRC: {loop}; rejected {rejected or 'none'}. Census of {one['frames']} samples, 1 bit: "
        f"{one['rejected']} rejected, {one['caught']} caught by the supervisor's jump limit, "
        f"{one['accepted']} accepted ({one['accepted_moved']} with a position error, max "
        f"{one['accepted_max_rad']:.2e} rad = {one['accepted_tip_max_m'] * 1e3:.1f} mm at the tip; "
        f"{one['accepted_other']} other fields only); 3 bits: {three['rejected']}/{three['caught']}/"
        f"{three['accepted']} (max {three['accepted_max_rad']:.2e} rad)"
    )
    return obs


def spoofed(rig: str) -> Observation:
    """8: node 2's ENCODER payload sent as node 1's id, and node 1's as a foreign node 3."""
    roles = roles_of(rig)
    if "crc" not in roles.detects:
        return _spoofed_without_crc(rig, roles)
    obs = Observation()
    with ScenarioStand(
        scenario_rig(rig),
        bus_faults=(
            f"spoof:frame=encoder,node=2,direction=to-controller,as_id=0x181,at_sync={fault_sync(rig)},burst=10",
            f"spoof:frame=encoder,node=1,direction=to-controller,as_id=0x183,at_sync={fault_sync(rig)},burst=10",
        ),
        duration_s=RUN_S,
    ) as stand:
        stand.start_run()
        _clean_run_outcome(stand, obs)
        client = stand.service.drives.health
        obs.check(f"wrong-node payloads fail node 1's CRC ({client.rejected['crc']})", client.rejected["crc"] == 10)
        obs.check(f"the foreign node is seen and counted ({sorted(client.foreign_nodes)})", client.foreign_nodes == {3})
        _same_result(obs, rig, stand.service.last_result or {})
        obs.observed = (
            f"{client.rejected['crc']} CRC rejects, {client.rejected['unknown-id']} unknown ids, "
            f"foreign nodes {sorted(client.foreign_nodes)}; result unchanged"
        )
    return obs


def _spoofed_without_crc(rig: str, roles: FrameRoles) -> Observation:
    """8 on a protocol without a CRC over the id: node 2's payload under node 1's id is n/a
    (nothing can tell it from node 1's own); node 1's sample under a foreign node's id must be
    seen, counted, and change nothing."""
    obs = Observation()
    foreign = min(roles.ids("sample", 3) or {0})
    with ScenarioStand(
        scenario_rig(rig),
        bus_faults=(
            f"spoof:frame=encoder,node=1,direction=to-controller,as_id=0x{foreign:03X},at_sync={fault_sync(rig)},burst=10",
        ),
        duration_s=RUN_S,
    ) as stand:
        stand.start_run()
        _clean_run_outcome(stand, obs)
        client = stand.service.drives.health
        obs.check(f"the foreign node is seen and counted ({sorted(client.foreign_nodes)})", client.foreign_nodes == {3})
        _same_result(obs, rig, stand.service.last_result or {})
        obs.observed = (
            f"{client.rejected['unknown-id']} unknown ids, foreign nodes {sorted(client.foreign_nodes)}; "
            f"result unchanged. Node 2's payload as node 1's: n/a for {roles.protocol} (no CRC over the id: "
            "it is a reading of node 1)"
        )
    return obs


def babbling(rig: str) -> Observation:
    """9: a node babbles on id 0x180 (the highest-priority id the controller's filters pass)."""
    obs = Observation()
    babble_id = roles_of(rig).babble_id
    with ScenarioStand(
        scenario_rig(rig),
        bus_faults=(f"babble:id=0x{babble_id:03X},rate_hz=8000,direction=to-controller,at_s=0",),
        duration_s=RUN_S,
    ) as stand:
        stand.start_run()
        # Safe either way: the run completes, or, when a host stall let the babble pile up
        # beyond what the bounded reads drain, it stops for lost ENCODER frames, drives safe.
        stand.wait(
            "the trajectory's end or a safe stop",
            lambda: stand.service.holding or stand.service.mode == Mode.FAULT,
            30.0,
        )
        stand.wait("the run-end summary", lambda: stand.service.last_result is not None, 10.0)
        outcome = stand.service.last_outcome
        starved = (
            stand.service.mode == Mode.FAULT and outcome is not None and outcome.stop_kind == StopKind.ENCODER_MISSING
        )
        if starved:
            stand.wait("the drives zeroed and out of enabled", stand.drives_safe, 3.0)
        obs.check(
            "the run completed, or stopped safely for lost ENCODER frames",
            (stand.service.holding and stand.service.mode == Mode.IDLE) or (starved and stand.drives_safe()),
        )
        client = stand.service.drives.health
        anomalies = stand.events_of(EventKind.RATE_ANOMALY)
        obs.check(
            f"babble counted as unknown ids ({client.rejected['unknown-id']})", client.rejected["unknown-id"] > 1000
        )
        obs.check("a rate-anomaly event", len(anomalies) >= 1)
        busy_us = (stand.service.last_result or {}).get("busy_us_max")
        busy_ms = math.nan if busy_us is None else float(busy_us) / 1e3
        bound_ms = stand.rig.loop.lockstep_deadline_s * 1e3 + 10.0  # the ENCODER wait, then at most 64 reads
        if busy_us is not None or not starved:
            obs.check(f"cycle time bounded (max {busy_ms:.1f} ms < {bound_ms:g} ms)", busy_ms < bound_ms)
        # else: starved before the trajectory's first cycle (the approach's cycles are not timed)
        obs.observed = (
            f"{client.rejected['unknown-id']} babble frames rejected, {len(anomalies)} rate-anomaly events, "
            f"max cycle {busy_ms:.2f} ms" + ("; starved after a stall: safe stop" if starved else "; completed")
        )
    recording = stand.recording
    obs.check(
        "the recording holds the rate-anomaly event",
        recording is not None and any(e.message.get("kind") == EventKind.RATE_ANOMALY for e in recording.events),
    )
    return obs


def wraparound(rig: str) -> Observation:
    """10: joint 1's counter starts 1000 counts below its 2**24 wrap and crosses it."""
    roles = roles_of(rig)
    modulus = roles.position_modulus
    if modulus is None:
        return not_applicable(rig, roles.notes.get("wrap", "its position does not wrap"))
    # a signed field (CiA 402's INT32) wraps at +2**31 → −2**31: shift counts by half the range
    shift = modulus // 2 if roles.position_signed else 0
    obs = Observation()
    base = scenario_rig(rig)
    robot = load_robot(base.robot)
    q0 = start_state(robot.arm, load_trajectory(robot.trajectory, RUN_S), "on-trajectory")[0]
    # the home count that puts the start 1000 counts from the wrap, on the side joint 1 moves to
    ref = reference(rig)
    up = ref["q1_max"] - q0[0] > q0[0] - ref["q1_min"]
    if shift:  # signed: 1000 counts below +2**31 or above −2**31
        near = (shift - 1000 if up else 1000 - shift) - int(base.joints[0].counts_from_home(q0[0]))
    else:
        start_count = modulus - 1000 if up else 1000
        near = (start_count - int(base.joints[0].counts_from_home(q0[0]))) % modulus
    joints = (replace(base.joints[0], home_count=near), base.joints[1])
    with ScenarioStand(replace(base, joints=joints), duration_s=RUN_S) as stand:
        stand.start_run()
        outcome = _clean_run_outcome(stand, obs)
        q = outcome.run.q_rad[:, 0] if outcome else np.zeros(1)
        counts = [joints[0].counts_from_home(v) + near for v in (q.min(), q.max())]
        obs.check("the count crossed the wrap", (min(counts) + shift) // modulus != (max(counts) + shift) // modulus)
        steps = _steps(outcome)
        ref = reference(rig)
        obs.check(
            f"no velocity spike (largest step {steps['dq_step_max']:.4f} = fault-free {ref['dq_step_max']:.4f})",
            steps["dq_step_max"] <= ref["dq_step_max"] * 1.0001,
        )
        _same_result(obs, rig, stand.service.last_result or {})
        bits = modulus.bit_length() - 1
        field = f"INT{bits}" if shift else f"mod 2**{bits}"
        obs.observed = (
            f"raw count {min(counts):.0f} → {max(counts):.0f} ({field}: "
            f"{(min(counts) + shift) % modulus - shift:.0f} → {(max(counts) + shift) % modulus - shift:.0f}); "
            "result unchanged"
        )
    return obs


def encoder_frozen(rig: str) -> Observation:
    """11: joint 1's encoder freezes at t = 0.5 s while the arm moves under the law's torque."""
    obs, outcome = _fault_run(rig, ("encoder-frozen",), emulator_faults=(f"encoder-freeze:joint=1,at_s={FAULT_AT_S}",))
    window = round(scenario_rig(rig).safety.frozen_window_s / scenario_rig(rig).period_s)  # type: ignore[union-attr]
    cycles = obs.details.get("time_to_safe_cycles")
    obs.check(
        f"within the plausibility window + 50 cycles ({window + 50})", cycles is not None and cycles <= window + 50
    )
    return obs


def encoder_jump(rig: str) -> Observation:
    """12: joint 2's count jumps by :func:`jump_counts` (10 000 counts = 0.15 rad on the SCARA) in
    one period: beyond the rig's ``encoder_jump_rad``, the check that comes before the velocity
    limit's (on the CICESE arm a smaller jump would be caught by the velocity limit instead)."""
    counts = jump_counts(rig, 1)
    obs, _ = _fault_run(
        rig, ("encoder-jump",), emulator_faults=(f"encoder-jump:joint=2,at_s={FAULT_AT_S},counts={counts}",)
    )
    cycles = obs.details.get("time_to_safe_cycles")
    obs.check("in the cycle it arrived (≤ 1 cycle)", cycles is not None and cycles <= 1)
    obs.details["jump_counts"] = counts
    return obs


def drive_fault(rig: str) -> Observation:
    """13: drive 1 trips its own protection: both axes must end safe."""
    roles = roles_of(rig)
    obs, outcome = _fault_run(rig, ("drive-fault",), emulator_faults=(f"drive-fault:joint=1,at_s={FAULT_AT_S}",))
    if roles.fault_report_s == 0.0:
        cycles = obs.details.get("time_to_safe_cycles")
        obs.check("≤ 1 cycle to zero current on both", cycles is not None and cycles <= 1)
        return obs
    # The fault reaches the controller in the drive's next periodic status (ODrive's Heartbeat),
    # sent on the wall clock: bound the wall time from the fault to its detection.
    entered = [f for f in obs.details.get("drive_faults", []) or []]
    record = (outcome.time_to_safe or {}) if outcome is not None else {}
    fault_s = [f["monotonic_s"] for f in entered]
    detected_ns = record.get("detected_ns")
    wall_ms = None if not fault_s or detected_ns is None else (detected_ns / 1e9 - min(fault_s)) * 1e3
    bound_ms = roles.fault_report_s * 1e3 + 20.0
    obs.check(
        f"detected within one status period + 20 ms on the wall clock ({wall_ms if wall_ms is None else round(wall_ms, 1)}"
        f" ms ≤ {bound_ms:g} ms)",
        wall_ms is not None and wall_ms <= bound_ms,
    )
    obs.time_to_safe += (
        f"; {wall_ms:.1f} ms wall from the fault ({roles.notes.get('drive-fault', '')})" if wall_ms else ""
    )
    return obs


def controller_switch(rig: str) -> Observation:
    """14: set-controller pd (or the robot's other law: :func:`switch_target`) mid-motion: the
    torque moves over the blend, no step beyond the bound."""
    obs = Observation()
    with ScenarioStand(scenario_rig(rig), duration_s=RUN_S) as stand:
        stand.start_run()
        publisher = stand.service.publisher
        assert publisher is not None
        switch_at = fault_cycle(rig)
        stand.wait(f"cycle {switch_at}", lambda: (publisher.last_cycle or 0) >= switch_at)
        target = switch_target(rig)
        reply = stand.command("set-controller", {"controller": target})
        obs.check("switch accepted", reply["ok"])
        outcome = _clean_run_outcome(stand, obs)
        steps = _steps(outcome)
        ref = reference(rig)
        blend = max(1, round(stand.rig.service.switch_blend_s / stand.rig.period_s))
        # the bound: the law's own largest step plus 1/blend of the largest difference of the laws
        gap = law_gap_nm(rig, target)
        bound = ref["tau_step_max"] + gap / blend
        obs.check(
            f"largest torque step {steps['tau_step_max']:.2f} N·m ≤ {bound:.2f} N·m "
            f"(fault-free {ref['tau_step_max']:.2f} + {gap:.1f} N·m / {blend} cycles)",
            steps["tau_step_max"] <= bound,
        )
        obs.observed = (
            f"{reply.get('message', '')}; largest step {steps['tau_step_max']:.2f} N·m over {steps['cycles']} cycles"
        )
        obs.details.update(steps=steps, reference_steps=_scalars(ref), bound_nm=bound, law_gap_nm=gap)
    return obs


class MisbehavingLaw:
    """A test double: the rig's law, returning ``value`` on joint 1 from cycle ``from_cycle`` on
    (NaN, inf, 1e6 N·m)."""

    def __init__(self, controller: Controller, value: float, from_cycle: int) -> None:
        self.controller, self.value, self.from_cycle = controller, value, from_cycle

    def law(self) -> Controller:
        """The misbehaving controller (each call counts its own cycles)."""
        value, inner, calls, start = self.value, self.controller.law, [0], self.from_cycle

        def law(q: Any, dq: Any, ref: Any, params: Any, memory: Any) -> Any:
            tau, memory = inner(q, dq, ref, params, memory)
            calls[0] += 1
            return ((value, tau[1]) if calls[0] > start else tau), memory

        return replace(self.controller, law=law, name=f"{self.controller.name} returning {value}")


def bad_law_output(rig: str) -> Observation:
    """15: a law returning NaN, inf or 1e6 N·m: none of it reaches the bus."""
    obs = Observation()
    robot = load_robot(scenario_rig(rig).robot)
    base = load_controller(scenario_rig(rig).controller, robot)
    lines, limit = [], scenario_rig(rig).joints[0].current_limit_a
    for value, kinds in (
        (math.nan, ("non-finite-torque",)),
        (math.inf, ("non-finite-torque",)),
        (1e6, ("torque-rate",)),
    ):
        misbehaving = MisbehavingLaw(base, value, fault_cycle(rig)).law()
        with ScenarioStand(scenario_rig(rig), controller=misbehaving, duration_s=RUN_S) as stand:
            stand.start_run()
            sub = Observation()
            outcome = _safe_stop(stand, sub, kinds)
            seen = [abs(c) for _, node, c in stand.commands_seen if node == stand.rig.joints[0].node_id]
            obs.checks += [(f"{value}: {name}", ok) for name, ok in sub.checks]
            after = [c for t, node, c in stand.commands_seen]
            obs.check(
                f"{value}: no current command beyond the joint's limit reached the drives (max {max(seen):.3f} A)",
                bool(seen) and max(seen) <= limit and all(math.isfinite(c) for c in after),
            )
            lines.append(f"{value}: {outcome.stop_kind if outcome else None}")
            obs.time_to_safe = sub.time_to_safe
            obs.time_to_safe_ms = sub.time_to_safe_ms
        _check_recorded(stand, obs, outcome.stop_kind if outcome else None)
    obs.observed = "; ".join(lines) + " — stopped before sending"
    return obs


def _cycles_text(cycles: int | None) -> str:
    """A cycle count as the tables have always shown it (``65.0``), or ``None``."""
    return "None" if cycles is None else f"{float(cycles)}"


def bus_off(rig: str) -> Observation:
    """16: bus-off, then error frames: stop commanding, fault, no automatic resume."""
    obs = Observation()
    with ScenarioStand(
        scenario_rig(rig), bus_faults=(f"bus-off:at_sync={fault_sync(rig)}",), duration_s=RUN_S
    ) as stand:
        stand.start_run()
        outcome = _safe_stop(stand, obs, ("bus-off",))
        cleared = stand.command("clear-fault")
        obs.check("clear-fault fails while the bus is off (the drives cannot answer)", not cleared["ok"])
        stand.proxy.repair()
        repaired = time.time()
        time.sleep(0.5)
        obs.check("still in fault after the bus came back (no automatic resume)", stand.service.mode == Mode.FAULT)
        obs.check(
            "no current command reached the drives after the bus came back",
            not [c for t, _, c in stand.commands_seen if t > repaired],
        )
        obs.check(
            "clear-fault, then start, works again", stand.command("clear-fault")["ok"] and stand.command("start")["ok"]
        )
        blocked = stand.proxy.summary()["directions"]["to-drives"]["blocked"]
        obs.observed += f"; {blocked} frames to the drives lost while off"
    _check_recorded(stand, obs, outcome.stop_kind if outcome else None)
    # error frames alone, beyond their limit within the window
    errors, _ = _fault_run(
        rig,
        ("error-frames",),
        bus_faults=(f"error-frames:rate_hz=500,direction=to-controller,at_sync={fault_sync(rig)}",),
    )
    obs.checks += [(f"error frames: {name}", ok) for name, ok in errors.checks]
    obs.observed += f"; error frames at 500/s: {errors.details.get('stop_kind')} after {_cycles_text(errors.details.get('time_to_safe_cycles'))} cycles"
    return obs
