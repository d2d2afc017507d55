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

Run by the controller service (:mod:`hil.service`), the loop also takes :class:`ServiceHooks`:
each cycle it appends one raw telemetry tuple to a deque (the publisher thread does the rest),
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
import threading
from contextlib import nullcontext
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import can
import numpy as np

from drivers.client import DriveClient, DriveError
from drivers.protocol import ControlCommand, DriveState, count_step
from drivers.rig import Rig
from hil.bench.machine import rss_mb
from hil.control.base import Controller, NonFiniteInputError, SingularConfigurationError
from hil.fuzzy.takagi_sugeno import FuzzyDomainError
from hil.loop.estimator import VelocityEstimator
from hil.loop.limits import CycleGuard, Violation
from hil.loop.realtime import frozen_gc, short_switch_interval, sleep_until
from hil.loop.timing import CycleTimes
from hil.sim.simulate import Run
from hil.telemetry.state import PHASE_APPROACH
from hil.trajectories.approach import JointApproach, OperationalApproach, approach_target, plan_approach
from hil.trajectories.base import OPERATIONAL, Reference, Trajectory
from plant_emulator.robots import Robot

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
    ended
        How the loop ended: ``completed`` (the trajectory's end, drives disabled), ``stopped``
        (a stop request), ``estop``, ``safe-stop`` (see ``stop_reason``), ``handover`` (a
        start request while holding: the drives stay enabled for the next run), ``held`` (the
        trajectory ended and the loop went on holding: only seen by ``on_trajectory_end``).
    handover
        The start request to hand to the next run (``ended == "handover"``).
    closing
        The stop or estop request that ended the run, not yet answered: its message is set,
        and whoever runs the loop answers it once the drives are disabled and the outcome
        is dealt with (the controller service: once its mode says so).
    stop_kind
        What stopped a safe-stopped run: a :class:`hil.loop.limits.Violation` kind, or
        ``encoder-missing``, ``drive-fault``, ``law-error``, ``non-finite-torque``,
        ``bus-error``, ``no-first-sample``; ``estop`` or ``stopped`` for a request.
    time_to_safe
        For every stop: monotonic [ns] of the detection (``detected_ns``), of the zero
        currents going out (``zeroed_ns``) and of the last drive confirming in STATUS
        (``confirmed_ns``, None if one did not), the delays ``zeroed_after_us`` and
        ``confirmed_after_ms``, and how late the detecting cycle woke (``lateness_us``) and the
        largest lateness of the 100 cycles before (``lateness_us_recent_max``), paced cycles
        only: a host stall shows here.
    approach
        None when the trajectory started at once; else the move to its first point: ``policy``,
        ``from_rad``, ``to_rad``, ``distance_rad`` (per joint [rad]), ``move_s`` (the move),
        ``settle_s`` (at rest after it), ``duration_s`` (``cycles`` periods: both, rounded up
        to whole cycles), ``peak_speed_rad_s``, ``peak_accel_rad_s2`` (of the reference).
    """

    run: Run
    times: CycleTimes
    stop_reason: str | None
    encoder_misses: list[int]
    rejected: dict[str, int]
    rss_mb_start: float
    rss_mb_end: float
    notes: list[str] = field(default_factory=list)
    ended: str = "completed"
    handover: "LoopRequest | None" = None
    closing: "LoopRequest | None" = None
    stop_kind: str | None = None
    time_to_safe: dict[str, Any] | None = None
    approach: dict[str, Any] | None = None


@dataclass
class LoopRequest:
    """A request the service queues for the loop's next cycle boundary.

    Attributes
    ----------
    verb
        ``stop``, ``estop``, ``switch`` (to ``controller``) or ``start`` (the next run, while
        holding).
    controller
        The law to switch to (``switch``).
    payload
        Anything the service needs back with a ``start`` handover; ``"disable"`` with a
        ``stop``: disable the drives even where the rig would hold (the service shutting down).
    ok, message
        The loop's answer, set before :attr:`done`.
    """

    verb: str
    controller: Controller | None = None
    payload: Any = None
    ok: bool = False
    message: str = ""
    done: threading.Event = field(default_factory=threading.Event)
    #: ``queued`` → ``taken`` (the main thread has it, a start not yet enabling the drives) →
    #: ``committed`` (carried out, whatever comes); ``withdrawn``: its sender gave up first.
    stage: str = "queued"
    #: An estop's: monotonic [ns] of the zero currents it caused (for its reply).
    zeroed_ns: int | None = None
    _stage_lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def answer(self, ok: bool, message: str) -> None:
        """Set the answer and wake whoever waits for it."""
        self.ok, self.message = ok, message
        self.done.set()

    def claim(self, commit: bool = True) -> bool:
        """Take the request to carry it out; False when its sender withdrew it first.
        ``commit`` False: taken, but still withdrawable until :meth:`claim` commits it (a
        start is committed just before the drives are enabled)."""
        with self._stage_lock:
            if self.stage == "withdrawn":
                return False
            if self.stage != "committed":
                self.stage = "committed" if commit else "taken"
            return True

    def withdraw(self) -> bool:
        """The sender gives up (its deadline passed): True when nothing was done and nothing
        will be; False when it is committed (under way or done)."""
        with self._stage_lock:
            if self.stage == "committed":
                return False
            self.stage = "withdrawn"
            return True


@dataclass
class ServiceHooks:
    """What the controller service gives a loop run.

    Attributes
    ----------
    run_number
        Counted by the service; in every telemetry tuple.
    samples
        The publisher's deque: one tuple of :data:`hil.telemetry.publisher.RAW_FIELDS` per cycle.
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
        Called in the loop thread with ``running``, ``holding`` when the phase changes.
    on_pace
        Called with (t0 [ns], period [ns]) whenever cycles start being paced by the monotonic
        clock (cycle k due at t0 + k·period), so that the publisher can do its work between
        cycles rather than during one.
    on_event
        ``(kind, message, level, **data)``: an event from the loop thread (a rate anomaly);
        must not block.
    before_enable
        Called in the loop thread just before ENABLE goes to the drives; raises
        :class:`drivers.client.DriveError` when the start must not enable them after all (an
        estop came first, or the start's sender gave up waiting).
    """

    run_number: int
    samples: deque[tuple[Any, ...]]
    inbox: deque[LoopRequest]
    end_of_run: str
    blend_cycles: int
    on_trajectory_end: Callable[[LoopOutcome], None]
    wait_for_room: Callable[[], None] | None = None
    backlog: int = 2048
    enabled: bool = False
    on_mode: Callable[[str], None] = lambda mode: None
    on_pace: Callable[[int, int], None] = lambda origin_ns, period_ns: None
    on_event: Callable[..., None] = lambda kind, message, level="info", **data: None
    before_enable: Callable[[], None] = lambda: None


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
    hooks
        The service's telemetry, requests and end-of-run behaviour; None for a one-shot run.
    client
        The drive client to use (the service keeps one for all its runs, so the SYNC and
        alive counters run on); default: a new one on ``bus``.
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
        hooks: ServiceHooks | None = None,
        client: DriveClient | None = None,
    ) -> None:
        self.rig = rig
        self.robot = robot
        self.controller = controller
        self.trajectory = trajectory
        self.client = client or DriveClient(bus, rig)
        self.cycles = int(round(duration_s / rig.period_s))
        self.realtime = realtime
        self.hooks = hooks
        self.notes: list[str] = []
        #: Monotonic [ns] of the zero currents of the stop and of the drives' confirmation.
        self._zeroed_ns: int | None = None
        self._confirmed_ns: int | None = None
        #: The approach of this run, once the first sample decided (:attr:`LoopOutcome.approach`).
        self._approach: dict[str, Any] | None = None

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
        if self.rig.approach.policy == "refuse":
            self.refuse_if_far()  # before anything is enabled
        if self.hooks is not None:
            self.hooks.before_enable()  # the service's last word: raises DriveError to not enable
        client.command_all(ControlCommand.ENABLE)
        client.wait_for_status(timeout, lambda status: status.state == DriveState.ENABLED)

    def refuse_if_far(self) -> None:
        """Policy ``refuse``: measure the pose with one SYNC (the drives answer it, enabled or
        not) and refuse a start farther than ``refuse_beyond_rad`` from the first point.

        Raises
        ------
        StartRefused
            Naming the distance per joint.
        DriveError
            When not every drive answered the SYNC.
        """
        client, joints, settings = self.client, self.rig.joints, self.rig.approach
        client.discard_pending()
        client.send_sync()
        client.collect_encoders(time.monotonic() + self.rig.loop.lockstep_deadline_s)
        if not all(client.received):
            missing = [j.name for j, seen in zip(joints, client.received) if not seen]
            raise DriveError(f"no ENCODER frame from {', '.join(missing)} to measure the start pose")
        q = (joints[0].joint_rad(count_step(joints[0].home_count, client.counts[0])),
             joints[1].joint_rad(count_step(joints[1].home_count, client.counts[1])))
        target = approach_target(self.robot.arm, self.trajectory)
        distance = approach_distance_rad(q, target)
        beyond = settings.refuse_beyond_rad or (math.inf, math.inf)
        if distance[0] > beyond[0] or distance[1] > beyond[1]:
            raise StartRefused(
                f"start refused: the arm is {distance[0]:.4f} / {distance[1]:.4f} rad ({joints[0].name} / "
                f"{joints[1].name}) from the trajectory's first point ({target[0]:.4f}, {target[1]:.4f}) rad, "
                f"beyond the rig's approach.refuse_beyond_rad {beyond[0]:g} / {beyond[1]:g} rad"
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
        self._approach = {
            "policy": settings.policy, "from_rad": list(q), "to_rad": list(target), "distance_rad": list(distance),
            "move_s": joint.duration_s, "settle_s": settings.settle_s, "duration_s": cycles * period_s,
            "cycles": cycles, "peak_speed_rad_s": list(joint.peak_speed_rad_s),
            "peak_accel_rad_s2": list(joint.peak_accel_rad_s2),
        }
        return cycles, move

    def _zero_now(self) -> None:
        """Zero current on every drive at once (the safe stop's first frames); never raises."""
        try:
            self.client.send_currents((0.0, 0.0))
            self._zeroed_ns = time.monotonic_ns()
        except Exception as error:  # noqa: BLE001 - stop_drives tries again and reports
            self.notes.append(f"zero current not sent at once: {error}")

    def stop_drives(self) -> None:
        """Zero current, then DISABLE; wait briefly for the drives to confirm. Never raises:
        it runs on the way out of every error."""
        client = self.client
        try:
            client.send_currents((0.0, 0.0))
            if self._zeroed_ns is None:
                self._zeroed_ns = time.monotonic_ns()
            client.command_all(ControlCommand.DISABLE)
            # A drive that confirms may still report its old state in a STATUS already queued:
            # only a state other than ENABLED counts.
            client.wait_for_status(DISABLE_CONFIRM_S, lambda status: status.state != DriveState.ENABLED)
            self._confirmed_ns = time.monotonic_ns()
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
        with frozen_gc(), (short_switch_interval() if self.realtime else nullcontext()):
            handover = False
            try:
                if not (self.hooks and self.hooks.enabled):
                    if self.hooks:
                        self.hooks.on_mode("enabling")
                    self.start_drives()
                elif self.rig.approach.policy == "refuse":
                    self.refuse_if_far()  # a start taken over while holding: the drives are enabled
                outcome = self._cycles()
                handover = outcome.ended == "handover"
            finally:
                if not handover:  # the next run takes over the enabled drives within a cycle
                    self.stop_drives()
        outcome.notes.extend(self.notes)
        if not handover and outcome.time_to_safe is not None:
            self._time_to_safe(outcome.time_to_safe)
        return outcome

    def _time_to_safe(self, record: dict[str, Any]) -> None:
        """Complete the stop's timing with when the zeros went out and the drives confirmed."""
        detected = record["detected_ns"]
        record["zeroed_ns"], record["confirmed_ns"] = self._zeroed_ns, self._confirmed_ns
        record["zeroed_after_us"] = None if self._zeroed_ns is None else (self._zeroed_ns - detected) / 1e3
        record["confirmed_after_ms"] = None if self._confirmed_ns is None else (self._confirmed_ns - detected) / 1e6

    def _cycles(self) -> LoopOutcome:
        rig, robot, client, hooks = self.rig, self.robot, self.client, self.hooks
        period_s = rig.period_s
        period_ns = int(round(period_s * 1e9))
        cycles = self.cycles
        joints = rig.joints
        lim1, lim2 = torque_limits(rig, robot)
        arm = robot.arm
        # The supervisor's checks (rig [safety]); the SCARA's plane is horizontal, the CICESE
        # arm's vertical: only there does a held joint need torque against gravity.
        guard = CycleGuard(rig, arm, any(arm.gravity((0.3, 0.7)))) if rig.safety else None
        if guard is not None:
            lim1, lim2 = min(lim1, guard.torque_limit_nm[0]), min(lim2, guard.torque_limit_nm[1])
        violation: Violation | None = None
        stop_kind: str | None = None
        detected_ns = 0
        sent_tau: tuple[float, float] | None = None  # the last torque of this run on the bus
        q_last = [0.0, 0.0]  # per joint: the angle of its last received frame, and its cycle
        k_last = [0, 0]
        on_event = hooks.on_event if hooks else None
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
        sync_slack_ns = SYNC_SLACK_PERIODS * period_ns
        slack_held = False  # the last cycle held the velocity for a slow SYNC send
        stop_reason: str | None = None
        ended = "completed"
        handover: LoopRequest | None = None
        closing: LoopRequest | None = None  # answered after the drives are disabled
        clock = time.monotonic_ns
        # service hooks (a one-shot run has none: an empty inbox, no telemetry)
        inbox: deque[LoopRequest] | tuple[()] = hooks.inbox if hooks else ()
        publish = hooks.samples.append if hooks else None
        samples = hooks.samples if hooks else deque()
        wait_for_room = hooks.wait_for_room if hooks else None
        backlog = hooks.backlog if hooks else 0
        run_number = hooks.run_number if hooks else 0
        holding = False  # past the trajectory (or a stop): holding hold_ref under control
        hold_ref = Reference((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        trajectory_cycles = cycles  # cycles of the trajectory phase, once it is over
        # The approach to the trajectory's first point: cycles 0..k0-1 (decided at the first
        # sample; k0 = 0 when the trajectory starts at once). Cycle k is trajectory cycle k - k0.
        k0 = 0
        approach_sample = sample
        position: tuple[float, float] = (0.0, 0.0)
        ref = hold_ref
        # a bumpless switch: the old law, its params and memory, and cycles left of the blend
        old_law, old_params, old_memory, blend_left, blend_cycles = law, params, memory, 0, 1
        old_ref: Reference | None = None  # the old law's reference during a blend (None: the same)
        blend_steps = max(1, hooks.blend_cycles) if hooks else 1
        realtime = pace = self.realtime
        rss_start = rss_mb()
        client.discard_pending()
        if hooks:
            hooks.on_mode("running")
        start_ns = clock()
        if hooks and pace:
            hooks.on_pace(start_ns, period_ns)
        k = 0
        due_ns = woke_ns = start_ns
        while True:
            if not holding and k - k0 == cycles:  # the trajectory's end
                if hooks is None or hooks.end_of_run == "disable":
                    break
                holding, trajectory_cycles = True, k
                hold_ref = Reference(ref.pos, (0.0, 0.0), (0.0, 0.0))  # its last point, at rest
                # bumpless into the hold: the law on the last reference (still moving) hands over
                # to the law on the point at rest, as a controller switch does
                old_law, old_params, old_memory, old_ref = law, params, memory, ref
                blend_cycles = blend_left = blend_steps
                hooks.on_trajectory_end(self._outcome(rows, times, k, None, missed_total, rss_start, "held"))
                hooks.on_mode("holding")
                if not pace:  # lockstep holds at the wall-clock period: no reason to race
                    pace, start_ns = True, clock() - k * period_ns
                    hooks.on_pace(start_ns, period_ns)
            if inbox and (request := inbox.popleft()).claim():  # a withdrawn one is dropped
                verb = request.verb
                if verb == "estop":
                    stop_reason, ended = f"estop at t = {(k - k0) * period_s:.4f} s: {request.payload or 'requested'}", "estop"
                    hooks.on_mode("stopping") if hooks else None
                    closing, request.message = request, "drives zeroed and disabled"
                    break
                if verb == "stop":
                    if holding or hooks is None or hooks.end_of_run == "disable" or request.payload == "disable":
                        ended = "stopped"
                        if not holding:  # mid-trajectory: the result says why it is short
                            stop_reason = f"stopped by command at t = {(k - k0) * period_s:.4f} s"
                        hooks.on_mode("stopping") if hooks else None
                        closing, request.message = request, "stopped, drives disabled"
                        break
                    holding, trajectory_cycles = True, max(0, k - k0)  # none if stopped in the approach
                    hold_ref = Reference(position, (0.0, 0.0), (0.0, 0.0))  # where the arm is, at rest
                    old_law, old_params, old_memory, old_ref = law, params, memory, ref
                    blend_cycles = blend_left = blend_steps
                    hooks.on_trajectory_end(self._outcome(
                        rows, times, trajectory_cycles, f"stopped by command at t = {(k - k0) * period_s:.4f} s",
                        missed_total, rss_start, "held"))
                    hooks.on_mode("holding")  # before the answer, so that it says the mode it left
                    request.answer(True, f"stopped at t = {(k - k0) * period_s:.4f} s, holding the position under control")
                    if not pace:
                        pace, start_ns = True, clock() - k * period_ns
                        hooks.on_pace(start_ns, period_ns)
                elif verb == "switch" and request.controller is not None:
                    old_law, old_params, old_memory, old_ref = law, params, memory, None
                    law, params = request.controller.law, request.controller.params
                    memory = request.controller.initial_memory()
                    blend_cycles = blend_left = blend_steps
                    request.answer(True, f"switched to {request.controller.name} at t = {(k - k0) * period_s:.4f} s "
                                         f"(blended over {blend_cycles} cycles)")
                elif verb == "start" and holding:
                    ended, handover = "handover", request  # answered by the next run
                    break
                else:
                    request.answer(False, f"{verb} cannot be applied now")
            if pace:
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
                stop_reason, stop_kind = "no ENCODER frame from every drive in the first cycle", "no-first-sample"
                break
            if misses[0] >= max_misses or misses[1] >= max_misses:
                j = 0 if misses[0] >= max_misses else 1
                stop_reason = (
                    f"{misses[j]} ENCODER frames in a row missing from drive node {joints[j].node_id} "
                    f"({joints[j].name}) at t = {(k - k0) * period_s:.4f} s"
                )
                stop_kind = "encoder-missing"
                break
            if client.fault_reported and (faults := client.drive_faults()):
                stop_reason, stop_kind = f"{'; '.join(faults)} at t = {(k - k0) * period_s:.4f} s", "drive-fault"
                break
            if guard is not None:
                violation = guard.frames(k, client.corrupted_frames, client.error_frames, client.bus_off)
                if violation is not None:
                    break
                if on_event is not None and (anomaly := guard.rate_anomaly(k, client.frames_in)):
                    on_event("rate-anomaly", f"{anomaly} at t = {(k - k0) * period_s:.4f} s", "warning",
                             t_s=(k - k0) * period_s, frames_in=client.frames_in)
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
                slow_send = realtime and sync_ns - woke_ns > sync_slack_ns and not slack_held
                if (periods < MIN_SPAN_PERIODS or slow_send) and not first:
                    # Cycles run back to back after a late one: a count difference over a
                    # fraction of the period is mostly quantisation (1 count over 0.1 ms is
                    # 0.15 rad/s on the SCARA). Keep the estimate until the span is long enough.
                    # A slow send (the thread lost the processor between waking and the time
                    # taken after the send): the drives latched somewhere in between, so the
                    # span is not known; keep the estimate for this one cycle.
                    dq = held_dq
                else:
                    dq = estimator.update(q, periods)
                    sampled_ns, sampled_k = sync_ns, k
                slack_held = slow_send
            held_dq = dq
            if guard is not None:
                if first:
                    q_last[0], q_last[1] = q
                violation = guard.measured(q, dq, client.counts, received, q_last, (k - k_last[0], k - k_last[1]),
                                           sent_tau or (0.0, 0.0))
                if violation is not None:
                    break
                for j in (0, 1):
                    if received[j]:
                        q_last[j], k_last[j] = q[j], k
            if first:
                # The measured pose (inside the supervisor's limits) decides whether the
                # trajectory starts at once or after an approach to its first point.
                k0, move = self._plan_approach(q)
                if move is not None:
                    approach_sample = move.sample
                    if on_event is not None and (a := self._approach) is not None:
                        on_event("approach", f"approach to the trajectory's first point: {a['distance_rad'][0]:.4f} / "
                                 f"{a['distance_rad'][1]:.4f} rad away, {a['duration_s']:.3f} s "
                                 f"({a['move_s']:.3f} s moving, {a['settle_s']:g} s at rest)", **a)
            first = False
            t = (k - k0) * period_s
            approaching = k < k0 and not holding
            if holding:
                ref = hold_ref
            elif approaching:
                ref = approach_sample(k * period_s)
            else:
                ref = sample(t)
            try:
                demand, memory = law(q, dq, ref, params, memory)
                if blend_left:
                    # bumpless transfer: both laws on the measured state, weight moving to the new
                    previous, old_memory = old_law(q, dq, old_ref or ref, old_params, old_memory)
                    blend_left -= 1
                    w = 1.0 - blend_left / blend_cycles
                    demand = (w * demand[0] + (1.0 - w) * previous[0], w * demand[1] + (1.0 - w) * previous[1])
            except (NonFiniteInputError, SingularConfigurationError, FuzzyDomainError) as error:
                stop_reason, stop_kind = f"control law stopped at t = {t:.4f} s (cycle {k}): {error}", "law-error"
                break
            if not math.isfinite(demand[0] + demand[1]):
                stop_reason = f"control law returned torque {demand} at t = {t:.4f} s (cycle {k})"
                stop_kind = "non-finite-torque"
                break
            tau1 = min(max(demand[0], -lim1), lim1)
            tau2 = min(max(demand[1], -lim2), lim2)
            if guard is not None and (violation := guard.command(demand, (tau1, tau2), sent_tau)) is not None:
                break  # the offending torque is never sent
            currents = (joints[0].current_a(tau1), joints[1].current_a(tau2))
            compute_ns = clock() - started_ns
            try:
                client.send_currents(currents)
            except can.CanError as error:
                stop_reason, stop_kind = f"bus error sending the current commands at t = {t:.4f} s: {error}", "bus-error"
                break
            sent_tau = (tau1, tau2)
            sent_ns = clock()
            position = arm.forward_kinematics(q) if operational else q
            saturated1, saturated2 = tau1 != demand[0], tau2 != demand[1]
            if publish is not None:
                publish((
                    run_number, k, PHASE_APPROACH if approaching else int(holding), t, sync_ns, woke_ns - due_ns,
                    compute_ns, sent_ns - sync_ns,
                    q[0], q[1], dq[0], dq[1], ref.pos[0], ref.pos[1], position[0], position[1],
                    tau1, tau2, currents[0], currents[1], saturated1, saturated2, operational,
                ))
            if not (holding or approaching):
                rows[k - k0] = (
                    t, q[0], q[1], dq[0], dq[1], ref.pos[0], ref.pos[1], position[0], position[1],
                    tau1, tau2, saturated1 or saturated2, compute_ns,
                )
                times.record(woke_ns - due_ns, compute_ns, sent_ns - sync_ns, clock() - woke_ns)
            if wait_for_room is not None and len(samples) > backlog:
                wait_for_room()  # lockstep only: the publisher is behind, and nothing may be lost
            k += 1
        if stop_reason is not None or closing is not None or violation is not None:
            detected_ns = clock()
            self._zero_now()  # before anything else: the outcome below takes a while to build
        if violation is not None:
            stop_reason, stop_kind = f"{violation.kind}: {violation.message} at t = {(k - k0) * period_s:.4f} s", violation.kind
        if stop_reason is not None and ended not in ("estop", "stopped"):
            ended = "safe-stop"
        elif ended == "completed" and holding:
            ended = "stopped"
        done = trajectory_cycles if holding else times.count
        outcome = self._outcome(rows, times, done, stop_reason, missed_total, rss_start, ended)
        outcome.handover, outcome.closing = handover, closing
        if detected_ns:
            outcome.stop_kind = stop_kind or ended
            outcome.time_to_safe = {"detected_ns": detected_ns,
                                    "joint": None if violation is None else violation.joint,
                                    # how late the detecting cycle woke, and the cycles before it
                                    # (a host stall shows here)
                                    "lateness_us": (woke_ns - due_ns) / 1e3 if pace else None,
                                    "lateness_us_recent_max": self._recent_lateness_us(times, holding, pace)}
        return outcome

    @staticmethod
    def _recent_lateness_us(times: CycleTimes, holding: bool, paced: bool) -> float | None:
        """The largest wake-up lateness of the last :data:`RECENT_CYCLES` cycles of the
        trajectory [µs]; None in a hold (not recorded) or unpaced."""
        count = times.count
        if holding or not paced or count == 0:
            return None
        return float(times.lateness_ns[max(0, count - RECENT_CYCLES):count].max()) / 1e3

    def _outcome(self, rows: np.ndarray, times: CycleTimes, done: int, stop_reason: str | None,
                 missed_total: list[int], rss_start: float, ended: str) -> LoopOutcome:
        """The outcome of the first ``done`` cycles (a copy of the rows: the loop may go on)."""
        return LoopOutcome(Run.from_rows(rows[:done].copy()), times, stop_reason, list(missed_total),
                           dict(self.client.rejected), rss_start, rss_mb(), ended=ended,
                           approach=None if self._approach is None else dict(self._approach))
