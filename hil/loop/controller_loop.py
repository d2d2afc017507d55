"""The controller's fixed-rate loop over the drive bus.

Per cycle k (due at t_k = k·T):

1. send SYNC: every drive latches its encoder and applies its last accepted command;
2. collect the ENCODER frames of all joints until the encoder deadline (realtime: inside the
   period; lockstep: a generous wall-clock wait, since lockstep has no period);
3. unwrap the 24-bit counts and scale them to joint angles; a joint whose frame is missing
   holds its last angle, and N misses in a row stop the run;
4. estimate q̇ (finite difference, optional low-pass: :mod:`hil.loop.estimator`), or take
   the drives' VELOCITY frames where the rig says they send them;
5. evaluate the control law on the measured state and the reference at t_k (a user law of
   :mod:`hil.laws` runs guarded: its failure is a safe stop, and so are three evaluations in a
   row over its time budget; it is also evaluated once on the start pose before the drives are
   enabled, and a start it fails on is refused);
6. saturate at the lower of the robot's torque limit and the drive's current limit, and send
   one CURRENT_CMD per joint.

The drives are enabled at the start and disabled at the end and on every error: whatever stops
the loop, the last frames it sends are zero currents and DISABLE. Nothing here knows whether
the other end is the emulator or a real drive.

Run by the controller service (:mod:`hil.service`), the loop also takes :class:`ServiceHooks`:
each cycle it appends one telemetry sample to a deque (the publisher thread does the rest),
and at each cycle boundary it takes the requests the service queued (stop, estop, a controller
switch, the next start). After the trajectory's end, or on ``stop``, it either disables the
drives or holds the last point under control (the rig's ``end_of_run``: the CICESE arm falls
under gravity when its drives are disabled), until the next request.

A controller switch is bumpless: for ``blend_cycles`` cycles both laws run on the measured
state and the torque moves linearly from the old law's to the new one's, so no cycle's torque
steps by more than 1/blend_cycles of the difference between the two laws. Entering the hold is
blended the same way, from the law on the last (moving) reference to the law on the point at
rest: without it the feedforward of a trajectory cut short steps at once (−66 N·m on the
SCARA's joint 2 after 1 s of its task), which the supervisor's torque-rate limit stops.

A start away from the trajectory's first point (rig ``[approach]``, policy ``move``): the
measured pose of the first sample decides. Within ``tolerance_rad`` of q_d(0) (or of the inverse
kinematics of x_d(0)) on every joint the trajectory starts at once, exactly as without the
table. Farther away, the loop first follows a synchronised, speed- and acceleration-limited
joint-space move to that point and rests there for ``settle_s``
(:mod:`hil.trajectories.approach`; an operational-space law sees the move's forward
kinematics), and only then does the trajectory's time start: the approach's n cycles are
published with phase ``approach`` and t = (k − n)·T < 0, and are not in the run's rows, its
timing or its figures (the outcome's ``approach`` says how long it took). Policy ``refuse``
measures the pose with one SYNC before the drives are enabled and refuses a start farther
than ``refuse_beyond_rad`` (:class:`StartRefused`, naming the distance per joint); ``direct``
starts the trajectory wherever the arm is (the papers' experiment).

The supervisor's limits (rig ``[safety]``, :mod:`hil.loop.limits`) are checked every cycle:
the bus counters after the ENCODER frames are in, the measurement before the law, the torque
before it is sent. A violation ends the run before anything computed from it reaches the bus.
"""

from __future__ import annotations

import math
import time
from collections import deque
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Callable

import can
import numpy as np

from drivers.interface import DriveBus, DriveError, JointReading
from drivers.registry import open_drives
from drivers.rig import Rig
from hil.control.base import LAW_ERRORS, Controller
from hil.control.user_laws import OVERRUN_CYCLES, budget_ns
from hil.host.machine import rss_mb
from hil.loop.estimator import VelocityEstimator
from hil.loop.limits import CycleGuard, Violation
from hil.loop.outcome import Approach, LoopEnd, LoopOutcome, LoopPhase, Stop, StopKind, TimeToSafe
from hil.loop.realtime import frozen_gc, short_switch_interval, sleep_until
from hil.loop.requests import EstopRequest, LoopRequest, StartRequest, StopRequest, SwitchRequest
from hil.loop.timing import CycleTimes
from hil.run.record import Run
from hil.telemetry.messages import EventKind
from hil.telemetry.state import PHASE_APPROACH, CycleSample
from hil.trajectories.approach import JointApproach, OperationalApproach, approach_target, plan_approach
from hil.trajectories.base import OPERATIONAL, Reference, Trajectory
from hil_common.robots import Robot

# LoopOutcome and LoopRequest live in hil.loop.outcome and hil.loop.requests; importable from here too.
__all__ = [
    "ControllerLoop",
    "LoopOutcome",
    "LoopRequest",
    "SafeStop",
    "ServiceHooks",
    "StartRefused",
    "approach_distance_rad",
    "torque_limits",
]

#: A stop's record gives the largest lateness of this many cycles before it.
RECENT_CYCLES = 100

#: Realtime: the velocity is differentiated over at least this many periods of SYNC spacing.
MIN_SPAN_PERIODS = 0.5
#: Realtime: a SYNC whose send took longer than this many periods has an uncertain instant.
SYNC_SLACK_PERIODS = 0.05

#: How long the shut-down waits for the drives to confirm DISABLE [s].
DISABLE_CONFIRM_S = 0.5


class SafeStop(RuntimeError):
    """The loop stopped early and brought the drives to zero current, disabled; says why."""


class StartRefused(DriveError):
    """A start the rig's ``[approach]`` refuses: the arm is too far from the trajectory's first
    point. A :class:`DriveError`, so that whoever starts the loop treats it as a start that could
    not happen (the drives are left disabled)."""


def approach_distance_rad(q_rad: tuple[float, float], target_rad: tuple[float, float]) -> tuple[float, float]:
    """Per joint, |q − q1| [rad]: how far the arm is from the trajectory's first point."""
    return (abs(q_rad[0] - target_rad[0]), abs(q_rad[1] - target_rad[1]))


@dataclass
class ServiceHooks:
    """What the controller service gives a loop run.

    Attributes
    ----------
    run_number
        Counted by the service; in every telemetry sample.
    samples
        The publisher's deque: one :class:`hil.telemetry.state.CycleSample` per cycle.
    wait_for_room
        Called in lockstep when ``samples`` is longer than ``backlog``: blocks until the
        publisher caught up (lockstep telemetry is lossless). None in realtime.
    backlog
        See ``wait_for_room`` [samples].
    inbox
        Requests for the next cycle boundary.
    end_of_run
        ``hold`` or ``disable``: what follows the trajectory's end or a stop.
    blend_cycles
        Cycles over which a controller switch moves the torque from the old law to the new.
    on_trajectory_end
        Called once, in the loop thread, when the trajectory phase ends while the loop goes on
        holding; must return at once (hand the outcome to another thread).
    enabled
        The drives are already enabled (a handover from a holding run): skip start-up.
    on_mode
        Called in the loop thread with the :class:`~hil.loop.outcome.LoopPhase` when it changes.
    on_pace
        Called with (t0 [ns], period [ns]) whenever cycles start being paced by the monotonic
        clock (cycle k due at t0 + k·period), so that the publisher can do its work between
        cycles rather than during one.
    on_event
        ``(kind, message, level, **data)``: an event from the loop thread (a rate anomaly);
        must not block.
    before_enable
        Called in the loop thread just before ENABLE goes to the drives; raises
        :class:`drivers.interface.DriveError` when the start must not enable them after all (an
        estop came first, or the start's sender gave up waiting).
    """

    run_number: int
    samples: deque[CycleSample]
    inbox: deque[LoopRequest]
    end_of_run: str
    blend_cycles: int
    on_trajectory_end: Callable[[LoopOutcome], None]
    wait_for_room: Callable[[], None] | None = None
    backlog: int = 2048
    enabled: bool = False
    on_mode: Callable[[LoopPhase], None] = lambda phase: None
    on_pace: Callable[[int, int], None] = lambda origin_ns, period_ns: None
    on_event: Callable[..., None] = lambda kind, message, level="info", **data: None
    before_enable: Callable[[], None] = lambda: None


def torque_limits(rig: Rig, robot: Robot, drives: DriveBus | None = None) -> tuple[float, float]:
    """Per joint, the lower of the robot's torque limit and the drive's [N·m]."""
    drive = drives.torque_limit_nm if drives is not None else tuple(j.torque_limit_nm for j in rig.joints)
    return (min(robot.torque_limit_nm[0], drive[0]), min(robot.torque_limit_nm[1], drive[1]))


class _Ended(Exception):
    """Raised by a step of the cycle to end the run: why, and how."""

    def __init__(self, reason: str | None, kind: StopKind | None = None, ended: LoopEnd | None = None) -> None:
        super().__init__(reason)
        self.reason, self.kind, self.ended = reason, kind, ended


class _RunState:
    """What one run of the cycle carries from one cycle to the next."""

    __slots__ = (
        "k",
        "k0",
        "first",
        "holding",
        "pace",
        "start_ns",
        "due_ns",
        "woke_ns",
        "law",
        "params",
        "memory",
        "old_law",
        "old_params",
        "old_memory",
        "old_ref",
        "blend_left",
        "blend_cycles",
        "hold_ref",
        "ref",
        "position",
        "trajectory_cycles",
        "approach_sample",
        "sent_tau",
        "q_last",
        "k_last",
        "misses",
        "missed_total",
        "held_dq",
        "sampled_ns",
        "sampled_k",
        "slack_held",
        "violation",
        "closing",
        "handover",
        "ended",
        "budget_ns",
        "overruns",
        "law_name",
    )

    def __init__(self, controller: Controller, cycles: int, sample: Callable[[float], Reference]) -> None:
        self.k = self.k0 = 0
        self.first = True
        self.holding = False  # past the trajectory (or a stop): holding hold_ref under control
        self.pace = False
        self.start_ns = self.due_ns = self.woke_ns = 0
        self.law, self.params = controller.law, controller.params
        self.memory = controller.initial_memory()
        # a bumpless switch: the old law, its params and memory, and cycles left of the blend
        self.old_law, self.old_params, self.old_memory = self.law, self.params, self.memory
        self.old_ref: Reference | None = None  # the old law's reference during a blend (None: the same)
        self.blend_left, self.blend_cycles = 0, 1
        self.hold_ref = Reference((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        self.ref = self.hold_ref
        self.position: tuple[float, float] = (0.0, 0.0)
        self.trajectory_cycles = cycles  # cycles of the trajectory phase, once it is over
        # The approach to the trajectory's first point: cycles 0..k0-1 (decided at the first
        # sample; k0 = 0 when the trajectory starts at once). Cycle k is trajectory cycle k - k0.
        self.approach_sample = sample
        self.sent_tau: tuple[float, float] | None = None  # the last torque of this run on the bus
        self.q_last = [0.0, 0.0]  # per joint: the angle of its last fresh sample, and its cycle
        self.k_last = [0, 0]
        self.misses = [0, 0]
        self.missed_total = [0, 0]
        self.held_dq = (0.0, 0.0)
        self.sampled_ns, self.sampled_k = 0, -1  # sampling time and cycle of the last complete sample
        self.slack_held = False  # the last cycle held the velocity for a slow SYNC send
        self.violation: Violation | None = None
        self.closing: LoopRequest | None = None  # answered after the drives are disabled
        self.handover: LoopRequest | None = None
        self.ended = LoopEnd.COMPLETED
        # a user law's time budget per evaluation [ns] (None: a built-in law, not timed) and
        # its evaluations over it in a row
        self.budget_ns: int | None = None
        self.overruns = 0
        self.law_name = controller.name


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
    drives
        The drive bus (:class:`drivers.interface.DriveBus`; the service keeps one for all its
        runs, so that the protocol's counters run on), or a python-can bus to open the rig's
        protocol on.
    duration_s
        Run length [s].
    realtime
        Pace cycles by the monotonic clock (True) or run them back to back (lockstep).
    hooks
        The service's telemetry, requests and end-of-run behaviour; None for a one-shot run.
    """

    def __init__(
        self,
        rig: Rig,
        robot: Robot,
        controller: Controller,
        trajectory: Trajectory,
        drives: DriveBus | can.BusABC,
        duration_s: float,
        realtime: bool,
        hooks: ServiceHooks | None = None,
    ) -> None:
        self.rig = rig
        self.robot = robot
        self.controller = controller
        self.trajectory = trajectory
        self.drives: DriveBus = drives if isinstance(drives, DriveBus) else open_drives(drives, rig)
        self.cycles = int(round(duration_s / rig.period_s))
        self.realtime = realtime
        self.hooks = hooks
        self.notes: list[str] = []
        #: Monotonic [ns] of the zero torques of the stop and of the drives' confirmation.
        self._zeroed_ns: int | None = None
        self._confirmed_ns: int | None = None
        #: The approach of this run, once the first sample decided (:attr:`LoopOutcome.approach`).
        self._approach: Approach | None = None

    # -- start and stop ------------------------------------------------------------------

    def start_drives(self) -> None:
        """Find and configure the drives, check the start pose where the rig refuses far
        starts, then enable them.

        Raises
        ------
        DriveError, RigMismatchError
            The reason the run cannot start.
        """
        drives, timeout = self.drives, self.rig.loop.startup_timeout_s
        drives.configure(timeout)
        if self.rig.approach.policy == "refuse":
            self.refuse_if_far()  # before anything is enabled
        if budget_ns(self.controller, self.rig.period_s) is not None:
            self.check_law_at_start()  # a user law, once on the start state
        if self.hooks is not None:
            self.hooks.before_enable()  # the service's last word: raises DriveError to not enable
        drives.enable(timeout)

    def refuse_if_far(self) -> None:
        """Policy ``refuse``: measure the pose with one sample (the drives answer it, enabled
        or not) and refuse a start farther than ``refuse_beyond_rad`` from the first point.

        Raises
        ------
        StartRefused
            Naming the distance per joint.
        DriveError
            When not every drive answered.
        """
        joints, settings = self.rig.joints, self.rig.approach
        q = self._start_pose()
        target = approach_target(self.robot.arm, self.trajectory)
        distance = approach_distance_rad(q, target)
        beyond = settings.refuse_beyond_rad or (math.inf, math.inf)
        if distance[0] > beyond[0] or distance[1] > beyond[1]:
            raise StartRefused(
                f"start refused: the arm is {distance[0]:.4f} / {distance[1]:.4f} rad ({joints[0].name} / "
                f"{joints[1].name}) from the trajectory's first point ({target[0]:.4f}, {target[1]:.4f}) rad, "
                f"beyond the rig's approach.refuse_beyond_rad {beyond[0]:g} / {beyond[1]:g} rad"
            )

    def _start_pose(self) -> tuple[float, float]:
        """The joint angles [rad] of one sample (the drives answer it, enabled or not; in
        lockstep the sample advances the emulator by a period, the drives disabled).

        Raises
        ------
        DriveError
            When not every drive answered.
        """
        drives = self.drives
        drives.discard_pending()
        reading = drives.read(time.monotonic() + self.rig.loop.lockstep_deadline_s)
        if not all(reading.fresh):
            missing = [j.name for j, seen in zip(self.rig.joints, reading.fresh) if not seen]
            raise DriveError(f"no {drives.sample_name} from {', '.join(missing)} to measure the start pose")
        return (reading.position_rad[0], reading.position_rad[1])

    def check_law_at_start(self) -> None:
        """A user law, evaluated once before the drives are enabled: on the measured start pose
        at rest and the reference its first cycle will have (the trajectory's first point, or
        the approach's). Nothing is sent to the drives.

        Raises
        ------
        StartRefused
            When the law raises, or returns no torque or a non-finite one: the reason names
            the controller and the law's error.
        DriveError
            When not every drive answered.
        """
        controller = self.controller
        q = self._start_pose()
        _, move = self._plan_approach(q)
        self._approach = None  # decided again at the first cycle's sample
        ref = move.sample(0.0) if move is not None else self.trajectory.sample(0.0)
        try:
            tau, _ = controller.law(q, (0.0, 0.0), ref, controller.params, controller.initial_memory())
        except LAW_ERRORS as error:
            raise StartRefused(
                f"start refused: controller {controller.name!r} on the start state "
                f"q = ({q[0]:.4f}, {q[1]:.4f}) rad: {error}"
            ) from None
        if not math.isfinite(tau[0] + tau[1]):
            raise StartRefused(
                f"start refused: controller {controller.name!r} returned torque {tau} on the start "
                f"state q = ({q[0]:.4f}, {q[1]:.4f}) rad"
            )

    def _plan_approach(self, q: tuple[float, float]) -> tuple[int, JointApproach | OperationalApproach | None]:
        """At the first sample: the approach's cycles (0: start at once) and its reference."""
        settings, period_s = self.rig.approach, self.rig.period_s
        if settings.policy == "direct":
            return 0, None
        target = approach_target(self.robot.arm, self.trajectory)
        distance = approach_distance_rad(q, target)
        if distance[0] <= settings.tolerance_rad[0] and distance[1] <= settings.tolerance_rad[1]:
            return 0, None
        move = plan_approach(self.robot.arm, self.trajectory, q, settings.max_speed_rad_s, settings.max_accel_rad_s2)
        joint = move.joint if isinstance(move, OperationalApproach) else move
        cycles = max(1, math.ceil((joint.duration_s + settings.settle_s) / period_s - 1e-9))
        self._approach = Approach(
            settings.policy,
            (q[0], q[1]),
            (target[0], target[1]),
            (distance[0], distance[1]),
            joint.duration_s,
            settings.settle_s,
            cycles * period_s,
            cycles,
            (joint.peak_speed_rad_s[0], joint.peak_speed_rad_s[1]),
            (joint.peak_accel_rad_s2[0], joint.peak_accel_rad_s2[1]),
        )
        return cycles, move

    def _zero_now(self) -> None:
        """Zero torque on every drive at once (the safe stop's first frames); never raises."""
        try:
            self.drives.zero()
            self._zeroed_ns = time.monotonic_ns()
        except Exception as error:  # noqa: BLE001 - stop_drives tries again and reports
            self.notes.append(f"zero current not sent at once: {error}")

    def stop_drives(self) -> None:
        """Zero torque, then disable; wait briefly for the drives to confirm. Never raises:
        it runs on the way out of every error."""
        try:
            if self._zeroed_ns is None:
                self.drives.zero()
                self._zeroed_ns = time.monotonic_ns()
            self.drives.disable(DISABLE_CONFIRM_S)
            self._confirmed_ns = time.monotonic_ns()
        except Exception as error:  # noqa: BLE001 - shutting down, report and go on
            self.notes.append(f"drives did not confirm the stop: {error}")

    # -- the loop ------------------------------------------------------------------------

    def run(self) -> LoopOutcome:
        """Start the drives, run every cycle, stop the drives; never leaves a torque on the bus.

        Raises
        ------
        DriveError, RigMismatchError
            When the drives cannot be started (nothing was enabled, or they were stopped).
        """
        # The collector is frozen before enabling: a full collection takes longer than the
        # drives' watchdog allows between enable and the first command.
        with frozen_gc(), short_switch_interval() if self.realtime else nullcontext():
            handover = False
            try:
                if not (self.hooks and self.hooks.enabled):
                    if self.hooks:
                        self.hooks.on_mode(LoopPhase.ENABLING)
                    self.start_drives()
                elif self.rig.approach.policy == "refuse":
                    self.refuse_if_far()  # a start taken over while holding: the drives are enabled
                outcome = self._cycles()
                handover = outcome.ended == LoopEnd.HANDOVER
            finally:
                if not handover:  # the next run takes over the enabled drives within a cycle
                    self.stop_drives()
        outcome.notes.extend(self.notes)
        if not handover and outcome.stop is not None and outcome.stop.safe is not None:
            self._time_to_safe(outcome.stop.safe)
        return outcome

    def _time_to_safe(self, record: TimeToSafe) -> None:
        """Complete the stop's timing with when the zeros went out and the drives confirmed."""
        detected = record.detected_ns
        record.zeroed_ns, record.confirmed_ns = self._zeroed_ns, self._confirmed_ns
        record.zeroed_after_us = None if self._zeroed_ns is None else (self._zeroed_ns - detected) / 1e3
        record.confirmed_after_ms = None if self._confirmed_ns is None else (self._confirmed_ns - detected) / 1e6

    def _setup(self) -> None:
        """What every cycle of this run uses, computed once before the first."""
        rig, robot = self.rig, self.robot
        period_s = rig.period_s
        self._period_s = period_s
        self._period_ns = int(round(period_s * 1e9))
        lim1, lim2 = torque_limits(rig, robot, self.drives)
        arm = robot.arm
        # The supervisor's checks (rig [safety]); the SCARA's plane is horizontal, the CICESE
        # arm's vertical: only there does a held joint need torque against gravity.
        self._guard = CycleGuard(rig, arm, any(arm.gravity((0.3, 0.7)))) if rig.safety else None
        if self._guard is not None:
            lim1, lim2 = min(lim1, self._guard.torque_limit_nm[0]), min(lim2, self._guard.torque_limit_nm[1])
        self._limits = (lim1, lim2)
        self._operational = self.trajectory.space == OPERATIONAL
        self._estimator = VelocityEstimator(period_s, rig.loop.velocity_estimator, rig.loop.velocity_cutoff_hz)
        self._deadline_s = rig.loop.encoder_deadline_s if self.realtime else rig.loop.lockstep_deadline_s
        self._sync_slack_ns = SYNC_SLACK_PERIODS * self._period_ns
        self._blend_steps = max(1, self.hooks.blend_cycles) if self.hooks else 1
        self._times = CycleTimes(self.cycles, self._period_ns)
        # Every per-cycle record is allocated and written once here, before the first cycle,
        # so the loop's memory is flat: as hil.sim.simulate, t, q, dq, ref, pos, tau, saturated, compute.
        self._rows = np.full((self.cycles, Run.COLUMNS), np.nan)

    def _cycles(self) -> LoopOutcome:
        """Every cycle of the run: take requests, measure, guard, law, blend, command, record."""
        self._setup()
        s = self._state = _RunState(self.controller, self.cycles, self.trajectory.sample)
        s.budget_ns = budget_ns(self.controller, self._period_s)
        hooks, clock = self.hooks, time.monotonic_ns
        inbox: deque[LoopRequest] | tuple[()] = hooks.inbox if hooks else ()
        s.pace = self.realtime
        self._rss_start = rss_mb()
        self.drives.discard_pending()
        if hooks:
            hooks.on_mode(LoopPhase.RUNNING)
        s.start_ns = s.due_ns = s.woke_ns = clock()
        if hooks and s.pace:
            hooks.on_pace(s.start_ns, self._period_ns)
        stop_reason: str | None = None
        stop_kind: StopKind | None = None
        try:
            while True:
                if not s.holding and s.k - s.k0 == self.cycles and not self._trajectory_end():
                    break
                if inbox and not self._take_request(inbox.popleft()):
                    break
                q, dq, reading = self._measure()
                ref = self._reference(q)
                tau, demand = self._law(q, dq, ref)
                currents, sent_ns = self._command(tau, demand)
                self._record(q, dq, ref, tau, demand, currents, reading, sent_ns)
                s.k += 1
        except _Ended as end:
            stop_reason, stop_kind = end.reason, end.kind
            if end.ended is not None:
                s.ended = end.ended
        return self._finish(stop_reason, stop_kind)

    # -- the steps of a cycle ------------------------------------------------------------

    def _t(self) -> float:
        """Trajectory time of the current cycle [s]."""
        s = self._state
        return (s.k - s.k0) * self._period_s

    def _enter_hold(self, hold_ref: Reference, trajectory_cycles: int, reason: str | None) -> None:
        """Hold ``hold_ref`` under control from this cycle on, blended in from the law on the
        last reference (bumpless, as a controller switch)."""
        s, hooks = self._state, self.hooks
        assert hooks is not None
        s.holding, s.trajectory_cycles, s.hold_ref = True, trajectory_cycles, hold_ref
        s.old_law, s.old_params, s.old_memory, s.old_ref = s.law, s.params, s.memory, s.ref
        s.blend_cycles = s.blend_left = self._blend_steps
        stop = None if reason is None else Stop(StopKind.STOPPED, s.k - s.k0, reason)
        hooks.on_trajectory_end(self._outcome(trajectory_cycles, stop, LoopEnd.HELD))
        hooks.on_mode(LoopPhase.HOLDING)

    def _hold_paced(self) -> None:
        """Lockstep holds at the wall-clock period: no reason to race."""
        s, hooks = self._state, self.hooks
        if not s.pace and hooks is not None:
            s.pace, s.start_ns = True, time.monotonic_ns() - s.k * self._period_ns
            hooks.on_pace(s.start_ns, self._period_ns)

    def _trajectory_end(self) -> bool:
        """The trajectory's last cycle is done: go on holding its last point (True), or end."""
        s, hooks = self._state, self.hooks
        if hooks is None or hooks.end_of_run == "disable":
            return False
        self._enter_hold(Reference(s.ref.pos, (0.0, 0.0), (0.0, 0.0)), s.k, None)  # its last point, at rest
        self._hold_paced()
        return True

    def _take_request(self, request: LoopRequest) -> bool:
        """Carry out one request at this cycle boundary; False when it ends the run."""
        if not request.claim():  # a withdrawn one is dropped
            return True
        s, hooks = self._state, self.hooks
        t = self._t()
        if isinstance(request, EstopRequest):
            if hooks:
                hooks.on_mode(LoopPhase.STOPPING)
            s.closing, request.message = request, "drives zeroed and disabled"
            raise _Ended(f"estop at t = {t:.4f} s: {request.reason or 'requested'}", StopKind.ESTOP, LoopEnd.ESTOP)
        if isinstance(request, StopRequest):
            if s.holding or hooks is None or hooks.end_of_run == "disable" or request.disables:
                if hooks:
                    hooks.on_mode(LoopPhase.STOPPING)
                s.closing, request.message = request, "stopped, drives disabled"
                # mid-trajectory: the result says why it is short
                reason = None if s.holding else f"stopped by command at t = {t:.4f} s"
                raise _Ended(reason, StopKind.STOPPED, LoopEnd.STOPPED)
            # none of the trajectory if stopped in the approach; the hold is where the arm is, at rest
            self._enter_hold(
                Reference(s.position, (0.0, 0.0), (0.0, 0.0)),
                max(0, s.k - s.k0),
                f"stopped by command at t = {t:.4f} s",
            )
            # answered after on_mode, so that the answer says the mode it left
            request.answer(True, f"stopped at t = {t:.4f} s, holding the position under control")
            self._hold_paced()
        elif isinstance(request, SwitchRequest):
            s.old_law, s.old_params, s.old_memory, s.old_ref = s.law, s.params, s.memory, None
            s.law, s.params = request.controller.law, request.controller.params
            s.memory = request.controller.initial_memory()
            s.budget_ns, s.overruns = budget_ns(request.controller, self._period_s), 0
            s.law_name = request.controller.name
            s.blend_cycles = s.blend_left = self._blend_steps
            request.answer(
                True, f"switched to {request.controller.name} at t = {t:.4f} s (blended over {s.blend_cycles} cycles)"
            )
        elif isinstance(request, StartRequest) and s.holding:
            s.ended, s.handover = LoopEnd.HANDOVER, request  # answered by the next run
            return False
        else:
            request.answer(False, f"{request.verb} cannot be applied now")
        return True

    def _measure(self) -> tuple[tuple[float, float], tuple[float, float], JointReading]:
        """Wait for the cycle's instant, sample the drives, check the bus and the measurement,
        estimate the velocity."""
        s, drives = self._state, self.drives
        if s.pace:
            s.due_ns = s.start_ns + s.k * self._period_ns
            s.woke_ns = sleep_until(s.due_ns)
        else:  # lockstep: a cycle is due when the previous one is done
            s.due_ns = s.woke_ns = time.monotonic_ns()
        reading = drives.read(time.monotonic_ns() / 1e9 + self._deadline_s)
        fresh = reading.fresh
        complete = fresh[0] and fresh[1]
        self._count_misses(fresh, complete)
        if drives.fault_reported and (faults := drives.drive_faults()):
            raise _Ended(f"{'; '.join(faults)} at t = {self._t():.4f} s", StopKind.DRIVE_FAULT)
        guard = self._guard
        if guard is not None:
            self._guard_bus(guard)
        self._started_ns = time.monotonic_ns()  # the cycle's computation starts
        position = reading.position_rad
        q = (position[0], position[1])
        dq = self._velocity(q, reading, complete)
        if guard is not None:
            self._guard_measured(guard, q, dq, fresh)
        if s.first:
            self._decide_approach(q)
        s.first = False
        return q, dq, reading

    def _count_misses(self, fresh: list[bool], complete: bool) -> None:
        """Per joint, samples missing in a row; too many stop the run, as does an incomplete
        first sample."""
        s, joints = self._state, self.rig.joints
        misses = s.misses
        for j in (0, 1):
            if fresh[j]:
                misses[j] = 0
            else:
                misses[j] += 1
                s.missed_total[j] += 1
        name = self.drives.sample_name
        if s.first and not complete:
            raise _Ended(
                f"no {name[:-1] if name.endswith('s') else name} from every drive in the first cycle",
                StopKind.NO_FIRST_SAMPLE,
            )
        limit = self.rig.loop.max_consecutive_misses
        if misses[0] >= limit or misses[1] >= limit:
            j = 0 if misses[0] >= limit else 1
            raise _Ended(
                f"{misses[j]} {name} in a row missing from drive node {joints[j].node_id} "
                f"({joints[j].name}) at t = {self._t():.4f} s",
                StopKind.ENCODER_MISSING,
            )

    def _guard_bus(self, guard: CycleGuard) -> None:
        """The supervisor's bus checks, and a rate anomaly reported as an event."""
        s, health = self._state, self.drives.health
        violation = guard.frames(s.k, health.corrupted, health.error_frames, health.bus_off)
        if violation is not None:
            s.violation = violation
            raise _Ended(None)
        on_event = self.hooks.on_event if self.hooks else None
        if on_event is not None and (anomaly := guard.rate_anomaly(s.k, health.frames_in)):
            t = self._t()
            on_event(
                EventKind.RATE_ANOMALY, f"{anomaly} at t = {t:.4f} s", "warning", t_s=t, frames_in=health.frames_in
            )

    def _velocity(self, q: tuple[float, float], reading: JointReading, complete: bool) -> tuple[float, float]:
        """The drives' velocity, or the differentiated positions; held while a joint is missing."""
        s = self._state
        if not complete:
            dq = s.held_dq  # a joint is missing: hold the last velocity too
        elif reading.velocity_rad_s is not None and self.drives.velocity_from_drive:
            dq = (reading.velocity_rad_s[0], reading.velocity_rad_s[1])
        else:
            sync_ns, realtime = reading.sampled_ns, self.realtime
            # realtime: the samples' actual spacing; lockstep: whole periods, deterministic
            periods = (sync_ns - s.sampled_ns) / self._period_ns if realtime else float(s.k - s.sampled_k)
            slow_send = (
                realtime
                and not self.drives.sample_instant_stamped
                and sync_ns - s.woke_ns > self._sync_slack_ns
                and not s.slack_held
            )
            if (periods < MIN_SPAN_PERIODS or slow_send) and not s.first:
                # Cycles run back to back after a late one: a count difference over a
                # fraction of the period is mostly quantisation (1 count over 0.1 ms is
                # 0.15 rad/s on the SCARA). Keep the estimate until the span is long enough.
                # A slow send (the thread lost the processor between waking and the time
                # taken after the send): the drives latched somewhere in between, so the
                # span is not known; keep the estimate for this one cycle.
                dq = s.held_dq
            else:
                dq = self._estimator.update(q, periods)
                s.sampled_ns, s.sampled_k = sync_ns, s.k
            s.slack_held = slow_send
        s.held_dq = dq
        return dq

    def _guard_measured(
        self, guard: CycleGuard, q: tuple[float, float], dq: tuple[float, float], fresh: list[bool]
    ) -> None:
        """The supervisor's measurement checks (workspace, jumps, velocity, a frozen encoder)."""
        s = self._state
        q_last, k_last = s.q_last, s.k_last
        if s.first:
            q_last[0], q_last[1] = q
        violation = guard.measured(q, dq, fresh, q_last, (s.k - k_last[0], s.k - k_last[1]), s.sent_tau or (0.0, 0.0))
        if violation is not None:
            s.violation = violation
            raise _Ended(None)
        for j in (0, 1):
            if fresh[j]:
                q_last[j], k_last[j] = q[j], s.k

    def _decide_approach(self, q: tuple[float, float]) -> None:
        """At the first sample: the measured pose (inside the supervisor's limits) decides
        whether the trajectory starts at once or after an approach to its first point."""
        s = self._state
        s.k0, move = self._plan_approach(q)
        if move is None:
            return
        s.approach_sample = move.sample
        on_event = self.hooks.on_event if self.hooks else None
        if on_event is not None and (a := self._approach) is not None:
            on_event(
                EventKind.APPROACH,
                f"approach to the trajectory's first point: {a.distance_rad[0]:.4f} / "
                f"{a.distance_rad[1]:.4f} rad away, {a.duration_s:.3f} s "
                f"({a.move_s:.3f} s moving, {a.settle_s:g} s at rest)",
                **a.as_dict(),
            )

    def _reference(self, q: tuple[float, float]) -> Reference:
        """This cycle's reference: the hold point, the approach, or the trajectory at t."""
        s = self._state
        if s.holding:
            s.ref = s.hold_ref
        elif s.k < s.k0:
            s.ref = s.approach_sample(s.k * self._period_s)
        else:
            s.ref = self.trajectory.sample((s.k - s.k0) * self._period_s)
        return s.ref

    def _law(
        self, q: tuple[float, float], dq: tuple[float, float], ref: Reference
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """The law on the measured state (blended with the old one after a switch), saturated;
        returns the torque to send and the law's demand [N·m]."""
        s = self._state
        try:
            if s.budget_ns is None:
                demand, s.memory = s.law(q, dq, ref, s.params, s.memory)
            else:
                demand = self._timed_law(q, dq, ref, s.budget_ns)
            if s.blend_left:
                # bumpless transfer: both laws on the measured state, weight moving to the new
                previous, s.old_memory = s.old_law(q, dq, s.old_ref or ref, s.old_params, s.old_memory)
                s.blend_left -= 1
                w = 1.0 - s.blend_left / s.blend_cycles
                demand = (w * demand[0] + (1.0 - w) * previous[0], w * demand[1] + (1.0 - w) * previous[1])
        except LAW_ERRORS as error:
            raise _Ended(
                f"control law stopped at t = {self._t():.4f} s (cycle {s.k}): {error}", StopKind.LAW_ERROR
            ) from None
        if not math.isfinite(demand[0] + demand[1]):
            raise _Ended(
                f"control law returned torque {demand} at t = {self._t():.4f} s (cycle {s.k})",
                StopKind.NON_FINITE_TORQUE,
            )
        lim1, lim2 = self._limits
        tau = (min(max(demand[0], -lim1), lim1), min(max(demand[1], -lim2), lim2))
        guard = self._guard
        if guard is not None and (violation := guard.command(demand, tau, s.sent_tau)) is not None:
            s.violation = violation
            raise _Ended(None)  # the offending torque is never sent
        return tau, demand

    def _timed_law(
        self, q: tuple[float, float], dq: tuple[float, float], ref: Reference, budget: int
    ) -> tuple[float, float]:
        """A user law, timed against its budget [ns]: :data:`OVERRUN_CYCLES` evaluations in a
        row over it end the run (``law-overrun``) before its torque is sent."""
        s, clock = self._state, time.perf_counter_ns
        began = clock()
        demand, s.memory = s.law(q, dq, ref, s.params, s.memory)
        took = clock() - began
        if took <= budget:
            s.overruns = 0
            return demand
        s.overruns += 1
        if s.overruns >= OVERRUN_CYCLES:
            raise _Ended(
                f"control law {s.law_name!r} over its time budget at t = {self._t():.4f} s (cycle {s.k}): "
                f"{took / 1e3:.0f} µs > {budget / 1e3:.0f} µs, {s.overruns} evaluations in a row",
                StopKind.LAW_OVERRUN,
            )
        return demand

    def _command(self, tau: tuple[float, float], demand: tuple[float, float]) -> tuple[tuple[float, ...], int]:
        """Send the torques; returns the motor currents they amount to and when they went out."""
        s = self._state
        self._computed_ns = time.monotonic_ns()
        try:
            currents = self.drives.write(tau)
        except can.CanError as error:
            raise _Ended(
                f"bus error sending the torque commands at t = {self._t():.4f} s: {error}", StopKind.BUS_ERROR
            ) from None
        s.sent_tau = tau
        return currents, time.monotonic_ns()

    def _record(
        self,
        q: tuple[float, float],
        dq: tuple[float, float],
        ref: Reference,
        tau: tuple[float, float],
        demand: tuple[float, float],
        currents: tuple[float, ...],
        reading: JointReading,
        sent_ns: int,
    ) -> None:
        """The cycle's row (trajectory cycles only), its timing and its telemetry sample."""
        s, hooks = self._state, self.hooks
        k, k0 = s.k, s.k0
        compute_ns = self._computed_ns - self._started_ns
        t = (k - k0) * self._period_s
        position = s.position = self.robot.arm.forward_kinematics(q) if self._operational else q
        saturated1, saturated2 = tau[0] != demand[0], tau[1] != demand[1]
        approaching = k < k0 and not s.holding
        sync_ns = reading.sampled_ns
        if hooks is not None:
            # In CycleSample's field order: a call by keyword costs about 1 µs more per cycle
            # here (docs/zenoh.md, "Cost in the loop"); tests/telemetry/test_cycle_sample.py pins
            # each field to what the run recorded.
            hooks.samples.append(
                CycleSample(
                    hooks.run_number,
                    k,
                    PHASE_APPROACH if approaching else int(s.holding),
                    t,
                    sync_ns,
                    s.woke_ns - s.due_ns,
                    compute_ns,
                    sent_ns - sync_ns,
                    q,
                    dq,
                    ref.pos,
                    position,
                    tau,
                    (currents[0], currents[1]),
                    (saturated1, saturated2),
                    self._operational,
                )
            )
        if not (s.holding or approaching):
            self._rows[k - k0] = (
                t,
                q[0],
                q[1],
                dq[0],
                dq[1],
                ref.pos[0],
                ref.pos[1],
                position[0],
                position[1],
                tau[0],
                tau[1],
                saturated1 or saturated2,
                compute_ns,
            )
            self._times.record(s.woke_ns - s.due_ns, compute_ns, sent_ns - sync_ns, time.monotonic_ns() - s.woke_ns)
        if hooks is not None and hooks.wait_for_room is not None and len(hooks.samples) > hooks.backlog:
            hooks.wait_for_room()  # lockstep only: the publisher is behind, and nothing may be lost

    # -- the run's end -------------------------------------------------------------------

    def _finish(self, stop_reason: str | None, stop_kind: StopKind | None) -> LoopOutcome:
        """Zero the drives at once on a stop, then the outcome with how and why it ended."""
        s, clock = self._state, time.monotonic_ns
        stop = None
        violation = s.violation
        if stop_reason is not None or s.closing is not None or violation is not None:
            detected_ns = clock()
            self._zero_now()  # before anything else: the outcome below takes a while to build
            if violation is not None:
                stop_reason = f"{violation.kind}: {violation.message} at t = {self._t():.4f} s"
                stop_kind = violation.kind
            assert stop_kind is not None  # every _Ended of a stop names its kind
            safe = TimeToSafe(
                detected_ns,
                None if violation is None else violation.joint,
                # how late the detecting cycle woke, and the cycles before it (a host stall shows here)
                (s.woke_ns - s.due_ns) / 1e3 if s.pace else None,
                self._recent_lateness_us(self._times, s.holding, s.pace),
            )
            stop = Stop(stop_kind, s.k - s.k0, stop_reason, safe)
        ended = s.ended
        if stop_reason is not None and ended not in (LoopEnd.ESTOP, LoopEnd.STOPPED):
            ended = LoopEnd.SAFE_STOP
        elif ended == LoopEnd.COMPLETED and s.holding:
            ended = LoopEnd.STOPPED
        done = s.trajectory_cycles if s.holding else self._times.count
        outcome = self._outcome(done, stop, ended)
        outcome.handover, outcome.closing = s.handover, s.closing
        return outcome

    @staticmethod
    def _recent_lateness_us(times: CycleTimes, holding: bool, paced: bool) -> float | None:
        """The largest wake-up lateness of the last :data:`RECENT_CYCLES` cycles of the
        trajectory [µs]; None in a hold (not recorded) or unpaced."""
        count = times.count
        if holding or not paced or count == 0:
            return None
        return float(times.lateness_ns[max(0, count - RECENT_CYCLES) : count].max()) / 1e3

    def _outcome(self, done: int, stop: Stop | None, ended: LoopEnd) -> LoopOutcome:
        """The outcome of the first ``done`` cycles (a copy of the rows: the loop may go on)."""
        return LoopOutcome(
            Run.from_rows(self._rows[:done].copy()),
            self._times,
            stop,
            list(self._state.missed_total),
            dict(self.drives.health.rejected),
            self._rss_start,
            rss_mb(),
            ended=ended,
            approach=self._approach,
        )
