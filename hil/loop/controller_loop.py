"""The controller's fixed-rate loop over the drive bus.

Per cycle k (due at t_k = k·T):

1. send SYNC: every drive latches its encoder and applies its last accepted command;
2. collect the ENCODER frames of all joints until the encoder deadline (realtime: inside the
   period; lockstep: a generous wall-clock wait, since lockstep has no period);
3. unwrap the 24-bit counts and scale them to joint angles; a joint whose frame is missing
   holds its last angle, and N misses in a row stop the run;
4. estimate q̇ (finite difference, optional low-pass: :mod:`hil.loop.estimator`), or take
   the drives' VELOCITY frames where the rig says they send them;
5. evaluate the control law on the measured state and the reference at t_k;
6. saturate at the lower of the robot's torque limit and the drive's current limit, and send
   one CURRENT_CMD per joint.

The drives are enabled at the start and disabled at the end and on every error: whatever stops
the loop, the last frames it sends are zero currents and DISABLE. Nothing here knows whether
the other end is the emulator or a real drive.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import can
import numpy as np

from drivers.client import DriveClient
from drivers.protocol import ControlCommand, DriveState, count_step
from drivers.rig import Rig
from hil.bench.machine import rss_mb
from hil.control.base import Controller, NonFiniteInputError, SingularConfigurationError
from hil.fuzzy.takagi_sugeno import FuzzyDomainError
from hil.loop.estimator import VelocityEstimator
from hil.loop.realtime import frozen_gc, sleep_until
from hil.loop.timing import CycleTimes
from hil.sim.simulate import Run
from hil.trajectories.base import OPERATIONAL, Trajectory
from plant_emulator.robots import Robot

#: How long the shut-down waits for the drives to confirm DISABLE [s].
DISABLE_CONFIRM_S = 0.5


class SafeStop(RuntimeError):
    """The loop stopped early and brought the drives to zero current, disabled; says why."""


@dataclass
class LoopOutcome:
    """What a run of the loop leaves.

    Attributes
    ----------
    run
        The time series of the cycles that ran (measured q, estimated q̇, commanded torque).
    times
        Per-cycle timing.
    stop_reason
        None when the run completed; else why it stopped safely.
    encoder_misses
        Missed ENCODER frames per joint over the run.
    rejected
        Rejected frames per kind.
    rss_mb_start, rss_mb_end
        Resident set size of the process before the first cycle (every per-cycle array
        allocated and written) and after the last [MB].
    notes
        One line each on realtime set-up (priority, memory locking).
    """

    run: Run
    times: CycleTimes
    stop_reason: str | None
    encoder_misses: list[int]
    rejected: dict[str, int]
    rss_mb_start: float
    rss_mb_end: float
    notes: list[str] = field(default_factory=list)


def torque_limits(rig: Rig, robot: Robot) -> tuple[float, float]:
    """Per joint, the lower of the robot's torque limit and what the drive's current limit
    allows [N·m]."""
    return (
        min(robot.torque_limit_nm[0], rig.joints[0].torque_limit_nm),
        min(robot.torque_limit_nm[1], rig.joints[1].torque_limit_nm),
    )


class ControllerLoop:
    """One run of a controller against the rig's drives.

    Parameters
    ----------
    rig
        Bus, drives, period, loop settings.
    robot
        The arm the controller thinks it drives (kinematics for x, torque limits).
    controller
        The law.
    trajectory
        The reference, in the controller's space.
    bus
        The drive bus.
    duration_s
        Run length [s].
    realtime
        Pace cycles by the monotonic clock (True) or run them back to back (lockstep).
    """

    def __init__(
        self,
        rig: Rig,
        robot: Robot,
        controller: Controller,
        trajectory: Trajectory,
        bus: can.BusABC,
        duration_s: float,
        realtime: bool,
    ) -> None:
        self.rig = rig
        self.robot = robot
        self.controller = controller
        self.trajectory = trajectory
        self.client = DriveClient(bus, rig)
        self.cycles = int(round(duration_s / rig.period_s))
        self.realtime = realtime
        self.notes: list[str] = []

    # -- start and stop ------------------------------------------------------------------

    def start_drives(self) -> None:
        """Wait for every drive's STATUS, check the rig agrees, enable, wait for enabled.

        Raises
        ------
        DriveError, RigMismatchError
            The reason the run cannot start.
        """
        client, timeout = self.client, self.rig.loop.startup_timeout_s
        client.wait_for_status(timeout)
        client.check_configuration()
        client.command_all(ControlCommand.ENABLE)
        client.wait_for_status(timeout, lambda status: status.state == DriveState.ENABLED)

    def stop_drives(self) -> None:
        """Zero current, then DISABLE; wait briefly for the drives to confirm. Never raises:
        it runs on the way out of every error."""
        client = self.client
        try:
            client.send_currents((0.0, 0.0))
            client.command_all(ControlCommand.DISABLE)
            client.wait_for_status(DISABLE_CONFIRM_S, lambda status: status.state != DriveState.ENABLED)
        except Exception as error:  # noqa: BLE001 - shutting down, report and go on
            self.notes.append(f"drives did not confirm the stop: {error}")

    # -- the loop ------------------------------------------------------------------------

    def run(self) -> LoopOutcome:
        """Start the drives, run every cycle, stop the drives; never leaves a current on the bus.

        Raises
        ------
        DriveError, RigMismatchError
            When the drives cannot be started (nothing was enabled, or they were stopped).
        """
        # The collector is frozen before enabling: a full collection takes longer than the
        # drives' watchdog allows between enable and the first command.
        with frozen_gc():
            try:
                self.start_drives()
                outcome = self._cycles()
            finally:
                self.stop_drives()
        outcome.notes.extend(self.notes)
        return outcome

    def _cycles(self) -> LoopOutcome:
        rig, robot, client = self.rig, self.robot, self.client
        period_s = rig.period_s
        period_ns = int(round(period_s * 1e9))
        cycles = self.cycles
        joints = rig.joints
        lim1, lim2 = torque_limits(rig, robot)
        arm = robot.arm
        operational = self.trajectory.space == OPERATIONAL
        sample = self.trajectory.sample
        law, params = self.controller.law, self.controller.params
        memory = self.controller.initial_memory()
        estimator = VelocityEstimator(period_s, rig.loop.velocity_estimator, rig.loop.velocity_cutoff_hz)
        max_misses = rig.loop.max_consecutive_misses
        deadline_s = (rig.loop.encoder_deadline_s if self.realtime else rig.loop.lockstep_deadline_s)
        times = CycleTimes(cycles, period_ns)
        # Every per-cycle record is allocated and written once here, before the first cycle,
        # so the loop's memory is flat: as hil.sim.simulate, t, q, dq, ref, pos, tau, saturated, compute.
        rows = np.full((cycles, Run.COLUMNS), np.nan)
        misses = [0, 0]
        missed_total = [0, 0]
        from_home = [0, 0]  # unwrapped counts relative to each joint's home count
        raw = [j.home_count for j in joints]
        first = True
        sampled_ns, sampled_k = 0, -1  # SYNC time and cycle of the last complete sample
        velocity_from_drive = client.velocity_from_drive
        held_dq = (0.0, 0.0)
        stop_reason: str | None = None
        clock = time.monotonic_ns
        realtime = self.realtime
        rss_start = rss_mb()
        start_ns = clock()
        for k in range(cycles):
            if realtime:
                due_ns = start_ns + k * period_ns
                woke_ns = sleep_until(due_ns)
            else:  # lockstep: a cycle is due when the previous one is done
                due_ns = woke_ns = clock()
            client.send_sync()
            sync_ns = clock()
            client.collect_encoders(sync_ns / 1e9 + deadline_s)
            received = client.received
            for j in (0, 1):
                if received[j]:
                    count = client.counts[j]
                    if first:
                        from_home[j] = count_step(joints[j].home_count, count)
                    else:
                        from_home[j] += count_step(raw[j], count)
                    raw[j] = count
                    misses[j] = 0
                else:
                    misses[j] += 1
                    missed_total[j] += 1
            if first and not (received[0] and received[1]):
                stop_reason = "no ENCODER frame from every drive in the first cycle"
                break
            first = False
            if misses[0] >= max_misses or misses[1] >= max_misses:
                j = 0 if misses[0] >= max_misses else 1
                stop_reason = (
                    f"{misses[j]} ENCODER frames in a row missing from drive node {joints[j].node_id} "
                    f"({joints[j].name}) at t = {k * period_s:.4f} s"
                )
                break
            if client.fault_reported and (faults := client.drive_faults()):
                stop_reason = f"{'; '.join(faults)} at t = {k * period_s:.4f} s"
                break
            started_ns = clock()
            q = (joints[0].joint_rad(from_home[0]), joints[1].joint_rad(from_home[1]))
            if not (received[0] and received[1]):
                dq = held_dq  # a joint is missing: hold the last velocity too
            elif velocity_from_drive:
                velocities = client.velocities
                dq = (joints[0].joint_velocity_rad_s(velocities[0]), joints[1].joint_velocity_rad_s(velocities[1]))
            else:
                # realtime: the SYNCs' actual spacing; lockstep: whole periods, deterministic
                periods = (sync_ns - sampled_ns) / period_ns if realtime else float(k - sampled_k)
                dq = estimator.update(q, periods)
                sampled_ns, sampled_k = sync_ns, k
            held_dq = dq
            t = k * period_s
            ref = sample(t)
            try:
                demand, memory = law(q, dq, ref, params, memory)
            except (NonFiniteInputError, SingularConfigurationError, FuzzyDomainError) as error:
                stop_reason = f"control law stopped at t = {t:.4f} s (cycle {k}): {error}"
                break
            if not math.isfinite(demand[0] + demand[1]):
                stop_reason = f"control law returned torque {demand} at t = {t:.4f} s (cycle {k})"
                break
            tau1 = min(max(demand[0], -lim1), lim1)
            tau2 = min(max(demand[1], -lim2), lim2)
            currents = (joints[0].current_a(tau1), joints[1].current_a(tau2))
            compute_ns = clock() - started_ns
            client.send_currents(currents)
            sent_ns = clock()
            position = arm.forward_kinematics(q) if operational else q
            rows[k] = (
                t, q[0], q[1], dq[0], dq[1], ref.pos[0], ref.pos[1], position[0], position[1],
                tau1, tau2, tau1 != demand[0] or tau2 != demand[1], compute_ns,
            )
            times.record(woke_ns - due_ns, compute_ns, sent_ns - sync_ns)
        done = times.count
        return LoopOutcome(Run.from_rows(rows[:done]), times, stop_reason, missed_total, dict(client.rejected), rss_start, rss_mb())

