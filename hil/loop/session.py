"""One controller run, wired: rig, robot, law and trajectory resolved and checked, a bus
given, the loop run, the result summarised with the same keys as ``hil simulate --json``.

``hil run``, ``hil demo`` and ``hil bench lockstep`` all go through :func:`plan_run` and
:func:`run_plan`; only how the bus (and the emulator behind it) comes about differs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Sequence

import can

from drivers.registry import protocol
from drivers.rig import Rig, load_rig
from drivers.transport import open_bus, parse_can_spec
from hil.control import load_controller
from hil.control.base import Controller
from hil.fitting.quality import assess_map
from hil.loop.controller_loop import ControllerLoop
from hil.loop.outcome import LoopOutcome
from hil.run import metrics
from hil.run.record import summarise
from hil.run.start import check_reachable, check_start, start_state
from hil.trajectories import load_trajectory
from hil.trajectories.base import Trajectory
from hil_common.robots import Robot, load_robot
from plant_emulator.cohosted import CoHostedBus, LeanVirtualBus, emulator_turn

if TYPE_CHECKING:
    from hil_common.fault_spec import FaultSpec
    from plant_emulator.faults import EmulatorFaults


@dataclass(frozen=True)
class RunPlan:
    """Everything a run needs except the bus.

    Attributes
    ----------
    rig, robot, controller, trajectory
        Resolved and checked.
    duration_s
        Run length [s].
    realtime
        Paced by the wall clock (True) or lockstep.
    start
        The start the emulator is asked for (``on-trajectory``, ``hanging`` or ``Q1,Q2``).
    ideal_sensors
        Whether the rig's sensors were replaced by ideal ones, homed at the start pose
        (:meth:`Rig.with_ideal_sensors`).
    """

    rig: Rig
    robot: Robot
    controller: Controller
    trajectory: Trajectory
    duration_s: float
    realtime: bool
    start: str
    ideal_sensors: bool


def resolve_rig(name: str, can_spec: str | None = None, realtime: bool | None = None) -> Rig:
    """A rig file with the command line's overrides: ``--can INTERFACE:CHANNEL``,
    ``--realtime`` / ``--lockstep``."""
    rig = load_rig(name)
    if can_spec is not None:
        interface, channel = parse_can_spec(can_spec)
        rig = replace(rig, bus=replace(rig.bus, interface=interface, channel=channel))
    if realtime is not None:
        rig = replace(rig, timing="realtime" if realtime else "lockstep")
    return rig


def plan_run(
    rig: Rig,
    controller: str | None = None,
    trajectory: str | None = None,
    duration_s: float | None = None,
    start: str | None = None,
    ideal_sensors: bool = False,
) -> RunPlan:
    """Resolve and check a run before any frame is sent.

    Raises
    ------
    ConfigError, PairingError, TrajectoryError, StartError
        Bad input, with the file, key or point named.
    """
    robot = load_robot(rig.robot)
    law = load_controller(controller or rig.controller, robot)
    path = load_trajectory(trajectory or robot.trajectory, duration_s)
    start = start or robot.start
    check_reachable(robot.arm, path, robot.min_abs_sin_q2, path.duration_s, law.maps)
    q0, _ = start_state(robot.arm, path, start)
    check_start(robot.arm, path, q0, robot.min_abs_sin_q2)
    if ideal_sensors:
        rig = rig.with_ideal_sensors(q0)  # homed at the start pose, as the emulator does
    return RunPlan(rig, robot, law, path, path.duration_s, rig.timing == "realtime", start, ideal_sensors)


def controller_filters(rig: Rig) -> list[dict[str, Any]] | None:
    """The receive filters of the rig's protocol for the controller's bus (None: all frames)."""
    return protocol(rig.drive.protocol).controller_class().receive_filters(rig)


def open_controller_bus(rig: Rig) -> can.BusABC:
    """The rig's bus with the controller's receive filters (its protocol's)."""
    return open_bus(rig.bus.interface, rig.bus.channel, rig.bus.bitrate_bit_s, controller_filters(rig))


def run_plan(plan: RunPlan, bus: can.BusABC) -> tuple[dict[str, Any], LoopOutcome]:
    """Run the controller over ``bus``; returns the result dict and the loop's outcome.

    Raises
    ------
    DriveError, RigMismatchError
        When the drives cannot be started.
    """
    begun = time.perf_counter()
    loop = ControllerLoop(plan.rig, plan.robot, plan.controller, plan.trajectory, bus, plan.duration_s, plan.realtime)
    outcome = loop.run()
    wall = time.perf_counter() - begun
    return result_of(plan, outcome, wall), outcome


def result_of(plan: RunPlan, outcome: LoopOutcome, wall_s: float) -> dict[str, Any]:
    """The result dict of a loop run: ``hil simulate --json``'s keys first, then the loop's."""
    rig = plan.rig
    if len(outcome.run.time_s):
        result = summarise(plan.robot, plan.controller, outcome.run, rig.period_s)
    else:  # stopped before its first command: the same keys, no figures
        result = metrics.empty_result()
        result.update(robot=plan.robot.name, controller=plan.controller.name, duration_s=0.0, period_s=rig.period_s)
    result.update(
        trajectory=plan.trajectory.name,
        start=plan.start,
        integrator_substeps=plan.robot.integrator_substeps,
        coulomb_friction_nm=list(plan.robot.arm.coefficients.coulomb_friction_nm),
        map_psi_max={m.matrix: assess_map(m, plan.robot.arm).psi_max for m in plan.controller.maps} or None,
        wall_s=wall_s,
    )
    result.update(outcome.times.summary(rig.timing))
    result.update(
        rig=rig.name,
        can=f"{rig.bus.interface}:{rig.bus.channel}",
        ideal_sensors=plan.ideal_sensors,
        counts_per_rad=[j.counts_per_rad for j in rig.joints],
        velocity_source=rig.velocity_source,
        velocity_estimator=rig.loop.velocity_estimator,
        velocity_cutoff_hz=rig.loop.velocity_cutoff_hz,
        stop_reason=outcome.stop_reason,
        encoder_misses=outcome.encoder_misses,
        rejected_frames=outcome.rejected,
        realtime_notes=outcome.notes,
        rss_mb_start=outcome.rss_mb_start,
        rss_mb_end=outcome.rss_mb_end,
        # the move to the trajectory's first point before its time started (not in the figures)
        approach=None if outcome.approach is None else outcome.approach.as_dict(),
    )
    return result


def cohosted_bus(
    rig: Rig,
    robot: Robot,
    trajectory: Trajectory,
    start: str,
    faults: EmulatorFaults | Sequence[FaultSpec] | None = None,
) -> tuple[Rig, CoHostedBus, can.BusABC]:
    """The emulator of ``rig`` inside this process, on python-can's virtual bus, turned by the
    controller's reads (no threads: :class:`plant_emulator.cohosted.CoHostedBus`).

    Parameters
    ----------
    rig, robot, trajectory, start
        What to emulate, and the start pose (as ``--start``) on ``trajectory``.
    faults
        Faults the emulator injects (:class:`plant_emulator.faults.EmulatorFaults`, or specs
        validated here); ``None``: none.

    Raises
    ------
    FaultSpecError
        For a fault spec that cannot be injected on this rig.

    Returns
    -------
    The rig on that bus, the controller's bus and the emulator's bus (shut both down after use;
    the emulator is reachable as ``controller_bus.emulator``).
    """
    from plant_emulator.emulator import Emulator

    channel = "hil-in-process"  # one name, so that two runs give the same result
    rig = replace(rig, bus=replace(rig.bus, interface="virtual", channel=channel))
    q0, dq0 = start_state(robot.arm, trajectory, start)
    emulator_bus = LeanVirtualBus(channel=channel)
    try:
        emulator = Emulator(rig, robot, emulator_bus, q0, dq0, faults=faults)
    except Exception:  # e.g. a fault spec that does not fit the rig: leave no bus open
        emulator_bus.shutdown()
        raise
    controller_bus = CoHostedBus(
        LeanVirtualBus(channel=channel),
        emulator_turn(emulator, emulator_bus, rig.period_s),
        can_filters=controller_filters(rig),
    )
    controller_bus.emulator = emulator
    emulator.poll(0.0)  # first STATUS frames out
    return rig, controller_bus, emulator_bus


def run_in_process(
    plan: RunPlan,
    faults: EmulatorFaults | Sequence[FaultSpec] | None = None,
) -> tuple[dict[str, Any], LoopOutcome, dict[str, Any]]:
    """Emulator and controller in this process over python-can's virtual bus
    (:func:`cohosted_bus`, injecting ``faults``); returns the result, the outcome and the
    emulator's summary."""
    rig, controller_bus, emulator_bus = cohosted_bus(plan.rig, plan.robot, plan.trajectory, plan.start, faults)
    try:
        result, outcome = run_plan(replace(plan, rig=rig), controller_bus)
        return result, outcome, controller_bus.emulator.summary()
    finally:
        controller_bus.shutdown()
        emulator_bus.shutdown()
