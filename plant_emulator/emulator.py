"""The plant emulator service: the arm and one emulated drive per joint, as nodes on a CAN bus.

The controller and the emulator talk only through frames of the drive protocol
(``drivers/hil_drive.dbc``); the emulator is "just another node" on the ``can.BusABC`` it is
given, so the controller cannot tell it from real drives except by timing.

Timing
------
lockstep (virtual plant time)
    Plant time starts at the first SYNC the emulator ever sees, with no integration on it. On
    every later SYNC the arm is integrated over exactly one ``rig.period_s`` under the torques
    in force, then the encoders are latched and answered. A command accepted between two
    SYNCs takes effect at once in virtual time, i.e. at the instant of the previous SYNC: the
    command the controller computed from the encoders of SYNC k is held over [t_k, t_k + T],
    exactly as in ``hil.sim.simulate``, so a lockstep run with ideal sensors reproduces the
    offline simulation. The watchdog runs on both clocks and trips on whichever expires
    first: virtual time, checked at every SYNC after the integration (SYNCs that keep coming
    without valid commands for ``watchdog_s`` of plant time trip it), and the wall
    (monotonic) clock, checked before every frame and in housekeeping, against
    ``rig.emulator.lockstep_wall_watchdog_s`` (default 1 s): while the controller is silent
    in lockstep the arm stands still, so only a silence that long (a dead controller, not a
    busy host) is a fault there.
realtime
    The plant follows the monotonic clock whatever the controller does: plant time is the
    time since the emulator started. Before any frame is handled and in housekeeping, the
    arm is integrated from the last plant time to the frame's arrival or to now (whole
    periods with the full RK4 substeps, then the remainder), so a command takes effect when
    it reached the bus (its timestamp) and a SYNC latches the encoders then, however late
    it is handled. A watchdog deadline that passed meanwhile is honoured at its own instant:
    the arm is integrated up to it, the drive trips, and the rest runs at zero torque. A
    stalled controller thus leaves the arm moving under its last command until the watchdog
    trips.

Encoders
    On SYNC each drive latches its encoder from the joint angle of
    ``rig.emulator.encoder_latency_cycles`` SYNCs before (the arm was at rest at q0 before
    the start), adds Gaussian noise of ``rig.emulator.encoder_noise_counts`` counts drawn from
    ``random.Random(rig.emulator.seed)`` (joint by joint, and only when the deviation is
    positive, so ideal runs are exact), truncates to whole counts, and answers with ENCODER
    (id 0x180 + node) carrying the counter of the SYNC it answers and its status bits.
STATUS
    Every drive sends STATUS (0x280 + node) at the first poll after construction, every
    ``rig.status_period_s`` of the monotonic clock, and at once on every change of state or
    fault and on every refused enable.
Torque
    The arm gets each enabled drive's torque, saturated at the robot's torque limits like in
    the offline simulator (saturation is part of the plant).

Injected faults
    An optional schedule (:class:`plant_emulator.faults.EmulatorFaults`) of encoder-freeze,
    encoder-jump, drive-fault and drive-silent, each starting at a plant time ``at_s``. Each
    event fires at the first point where plant time has reached it: lockstep, the SYNC whose
    plant time it is (after the integration, before the watchdog checks and the encoder
    latch) or, for ``at_s = 0``, the first poll; realtime, at its own instant like a watchdog
    deadline. Without faults the SYNC path pays one float comparison against the next event's
    time and one flag test per drive.

Bad traffic is counted, never acted on: per drive by kind (bad length, CRC, reserved bits,
repeated or stale alive counter), and for the bus (unknown ids, including frames of nodes not
in the rig and ENCODER/STATUS frames of another node with a rig node's id; error frames;
remote frames; SYNCs of bad length; a SYNC repeating the counter of the one before, which is
ignored: in lockstep it would advance the plant a second period, on a drive answer twice).
"""

from __future__ import annotations

import math
import random
import time
from collections import deque
from typing import Any, Callable, Sequence

import can

from drivers.protocol import (
    FRAME_ERROR_KINDS,
    DriveState,
    FaultCode,
    FrameError,
    VELOCITY_RAD_S_PER_BIT,
    VELOCITY_RAW_MAX,
    FunctionCode,
    decode_sync,
    frame_id,
)
from drivers.rig import TIMINGS, Rig
from hil.faults.spec import FaultSpec
from plant_emulator.drive import EmulatedDrive
from plant_emulator.faults import EVENT_SLACK_S, EmulatorFaults, FaultEvent
from plant_emulator.models.integrator import Rk4Integrator
from plant_emulator.models.two_link import Vec2
from plant_emulator.robots import Robot

# Route codes of the frame table (id → (code, drive index)).
_SYNC, _CURRENT_CMD, _DRIVE_CONTROL = 0, 1, 2

_FAULT = DriveState.FAULT

#: Realtime: a frame's timestamp is trusted as its arrival on the bus up to this age [s]; an
#: older stamp (another clock, a clock step) counts as this old.
MAX_FRAME_AGE_S = 0.1
#: The largest motor velocity a VELOCITY frame carries [rad/s].
VELOCITY_LIMIT_RAD_S = VELOCITY_RAW_MAX * VELOCITY_RAD_S_PER_BIT


class Emulator:
    """The emulated plant: arm dynamics and emulated drives serving one CAN bus.

    Constructing it sends nothing: every drive's first STATUS goes out at the first
    :meth:`poll` (or :meth:`housekeeping`), so a co-hosted controller whose bus is opened after
    the emulator still sees it.

    Parameters
    ----------
    rig
        Drives, their scaling, period, watchdog and emulator settings.
    robot
        The arm model, its torque limits and RK4 substeps per period.
    bus
        The bus to serve (python-can buses do not receive their own frames by default).
    q0, dq0
        Initial joint angles [rad] and velocities [rad/s].
    timing
        ``lockstep`` or ``realtime``; ``None`` takes ``rig.timing``.
    clock
        Monotonic clock [s]; tests inject a fake one.
    wall_clock
        The clock frame timestamps are on [s] (python-can's: wall-clock time); None takes
        ``time.time`` with the real monotonic clock and trusts no timestamp with an injected
        one (frames then arrive when handled).
    faults
        Faults to inject on a schedule of plant time, validated (a list of
        :class:`~hil.faults.spec.FaultSpec` is validated here); ``None`` or empty: none.

    Raises
    ------
    ValueError
        For an unknown timing or a rig whose joint count is not the arm's.
    FaultSpecError
        For a fault spec that cannot be injected on this rig (names the fault and the key).
    """

    def __init__(
        self,
        rig: Rig,
        robot: Robot,
        bus: can.BusABC,
        q0: Vec2,
        dq0: Vec2,
        timing: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        faults: EmulatorFaults | Sequence[FaultSpec] | None = None,
        wall_clock: Callable[[], float] | None = None,
    ) -> None:
        timing = rig.timing if timing is None else timing
        if timing not in TIMINGS:
            raise ValueError(f"timing must be one of {', '.join(TIMINGS)}; got {timing!r}")
        if len(rig.joints) != 2:
            raise ValueError(f"the arm has 2 joints but rig {rig.name} has {len(rig.joints)} drives")
        self.rig = rig
        self.robot = robot
        self.bus = bus
        self.timing = timing
        self._lockstep = timing == "lockstep"
        self._clock = clock
        self._period_s = rig.period_s
        self._status_period_s = rig.status_period_s
        self._integrator = Rk4Integrator(robot.arm, robot.integrator_substeps)
        self._tau_limit_nm = robot.torque_limit_nm
        self._q: Vec2 = (float(q0[0]), float(q0[1]))
        self._dq: Vec2 = (float(dq0[0]), float(dq0[1]))

        # Lockstep has no wall-clock period: a host stall shorter than the lockstep wall-clock
        # watchdog is not a fault (plant time stands still meanwhile); a dead controller is.
        wall_watchdog_s = max(rig.watchdog_s, rig.emulator.lockstep_wall_watchdog_s) if self._lockstep else None
        self.drives: tuple[EmulatedDrive, ...] = tuple(
            EmulatedDrive(joint, rig.config_crc(joint), rig.watchdog_s, wall_watchdog_s) for joint in rig.joints
        )
        self._states = [drive.state for drive in self.drives]  # to notice entering FAULT
        self._routes: dict[int, tuple[int, int]] = {frame_id(FunctionCode.SYNC, 0): (_SYNC, -1)}
        for index, drive in enumerate(self.drives):
            self._routes[drive.codec.current_cmd_id] = (_CURRENT_CMD, index)
            self._routes[drive.codec.drive_control_id] = (_DRIVE_CONTROL, index)

        settings = rig.emulator
        self._noise_std = settings.encoder_noise_counts
        self._rng = random.Random(settings.seed)
        # The encoder reports the state of `latency` SYNCs ago: a queue of latched (q, q̇),
        # prefilled with the start state (the arm rested there before the start).
        self._latched: deque[tuple[Vec2, Vec2]] = deque([(self._q, self._dq)] * (settings.encoder_latency_cycles + 1),
                                                        maxlen=settings.encoder_latency_cycles + 1)
        self._reports_velocity = rig.velocity_source == "drive"

        self._syncs = 0
        self._last_sync = -1  # counter of the last SYNC handled (a repeat of it is ignored)
        self._placement: tuple[Vec2, Vec2] | None = None  # place_arm's request, for the serving thread
        # the clock frame timestamps are comparable to (None: they are not trusted)
        self._wall_clock = wall_clock if wall_clock is not None else time.time if clock is time.monotonic else None
        self._cycles = 0  # lockstep: periods integrated; plant time = cycles · period
        self._started = False  # lockstep: the first SYNC was seen
        self._plant_time_s = 0.0
        self._bus_rejected: dict[str, int] = dict.fromkeys(FRAME_ERROR_KINDS, 0)
        self._send_errors = 0
        self._faults: list[dict[str, Any]] = []

        self._setup_faults(faults)

        now = clock()
        self._t0_s = now  # realtime: plant time is clock() − t0
        self._next_status_s = now  # the first STATUS frames are due at once

    def _setup_faults(self, faults: EmulatorFaults | Sequence[FaultSpec] | None) -> None:
        joints = len(self.rig.joints)
        if faults is None:
            faults = EmulatorFaults((), joints)
        elif not isinstance(faults, EmulatorFaults):
            faults = EmulatorFaults(faults, joints)
        elif faults.joints != joints:
            raise ValueError(f"the fault schedule is for {faults.joints} joints but rig {self.rig.name} has {joints}")
        self._fault_schedule = faults
        self._fault_events: tuple[FaultEvent, ...] = faults.events
        self._next_event = 0
        # Plant time [s] at which the next event is due (less the slack); inf: none left. The
        # hot paths compare plant time against it and do nothing else.
        self._next_fault_s = self._fault_events[0].time_s - EVENT_SLACK_S if self._fault_events else math.inf
        # drive-silent: per drive, whether its transceiver is dead; None while none is.
        self._silent: list[bool] | None = None
        self._silences = [0] * joints  # active silences per drive (they may overlap)
        self._lost_frames = [0] * joints  # frames addressed to a silent drive, never received
        self._lost_at_start: dict[int, int] = {}  # silent fault → _lost_frames at its start
        self._injected: list[dict[str, Any]] = []
        for fault in faults:
            joint = self.rig.joints[fault.index]
            record: dict[str, Any] = {
                "kind": fault.kind,
                "joint": fault.joint,
                "joint_name": joint.name,
                "node": joint.node_id,
                "at_s": fault.at_s,
                "duration_s": fault.duration_s,
            }
            if fault.kind == "encoder-jump":
                record["counts"] = fault.counts
            record.update(source=fault.source, fired_plant_time_s=None, fired_monotonic_s=None,
                          ended_plant_time_s=None, ended_monotonic_s=None)
            if fault.kind == "drive-silent":
                record["lost_frames"] = 0
            self._injected.append(record)

    # -- state -------------------------------------------------------------------------------

    def place_arm(self, q0: Vec2, dq0: Vec2) -> None:
        """Put the arm at ``q0`` [rad] with ``dq0`` [rad/s], as a bench operator moves it by hand
        between runs (the soak does, after a safe stop left it coasting). Safe from another
        thread: the serving thread applies it at its next housekeeping.

        Raises
        ------
        RuntimeError
            While a drive is enabled: an arm under control is not moved by hand.
        """
        if any(drive.state is DriveState.ENABLED for drive in self.drives):
            raise RuntimeError("the arm is moved by hand only while every drive is disabled or in fault")
        self._placement = ((float(q0[0]), float(q0[1])), (float(dq0[0]), float(dq0[1])))

    def _apply_placement(self) -> None:
        placement, self._placement = self._placement, None
        if placement is not None:
            self._q, self._dq = placement
            self._latched.extend([placement] * (self._latched.maxlen or 1))

    @property
    def q_rad(self) -> Vec2:
        """Joint angles of the arm now [rad]."""
        return self._q

    @property
    def dq_rad_s(self) -> Vec2:
        """Joint velocities of the arm now [rad/s]."""
        return self._dq

    @property
    def plant_time_s(self) -> float:
        """Plant time [s]: lockstep, periods integrated since the first SYNC; realtime, time
        since the emulator started, up to the last frame or housekeeping."""
        return self._plant_time_s

    @property
    def syncs(self) -> int:
        """Valid SYNC frames handled."""
        return self._syncs

    @property
    def fault_schedule(self) -> EmulatorFaults:
        """The faults it injects (empty when none); what became of them is in :meth:`summary`."""
        return self._fault_schedule

    def summary(self) -> dict[str, Any]:
        """What happened, as plain data (JSON-ready).

        Returns
        -------
        dict
            ``timing``, ``syncs``, ``plant_time_s``, ``q_rad``, ``dq_rad_s``; ``drives``: per
            drive its joint, node, state, fault, ``rejected_frames`` per kind and
            ``refused_commands``; ``bus_rejected_frames`` per kind (unknown ids, error frames,
            remote frames, SYNCs of bad length); ``refused_commands`` in total; ``faults``:
            each fault entered with its joint, node, fault name, ``plant_time_s`` and
            ``monotonic_s`` (the injected clock); ``send_errors``; ``injected_faults``: each
            scheduled fault with its ``kind``, ``joint`` (numbered from 1), ``joint_name``,
            ``node``, ``at_s``, ``duration_s`` (None: to the end), ``counts`` (encoder-jump),
            ``source``, when it fired and ended (``fired_plant_time_s``,
            ``fired_monotonic_s``, ``ended_plant_time_s``, ``ended_monotonic_s``; None when it
            did not happen: not reached, or to the end, or a drive-fault, which only clear-fault
            ends) and, for drive-silent, ``lost_frames`` addressed to the drive meanwhile.
        """
        injected = [dict(record) for record in self._injected]
        for fault, before in self._lost_at_start.items():  # silences still going on
            injected[fault]["lost_frames"] = self._lost_frames[self._fault_schedule.faults[fault].index] - before
        return {
            "rig": self.rig.name,
            "timing": self.timing,
            "syncs": self._syncs,
            "plant_time_s": self._plant_time_s,
            "q_rad": list(self._q),
            "dq_rad_s": list(self._dq),
            "drives": [
                {
                    "joint": drive.joint.name,
                    "node": drive.joint.node_id,
                    "state": drive.state.name.lower(),
                    "fault": drive.fault.name.lower(),
                    "current_a": drive.current_a,
                    "rejected_frames": dict(drive.rejected),
                    "refused_commands": drive.refused_commands,
                }
                for drive in self.drives
            ],
            "bus_rejected_frames": dict(self._bus_rejected),
            "refused_commands": sum(drive.refused_commands for drive in self.drives),
            "faults": [dict(fault) for fault in self._faults],
            "send_errors": self._send_errors,
            "injected_faults": injected,
        }

    # -- serving -----------------------------------------------------------------------------

    def serve(self, should_stop: Callable[[], bool]) -> None:
        """Poll until ``should_stop()`` is true (checked between polls).

        Each wait is at most a period, and never beyond the next STATUS or watchdog deadline.
        """
        while not should_stop():
            self.poll(self.next_timeout_s())

    def next_timeout_s(self) -> float:
        """How long the next poll may wait [s]: up to a period, the next periodic STATUS or
        the earliest watchdog deadline, whichever comes first."""
        now = self._clock()
        due = min(now + self._period_s, self._next_status_s)
        for drive in self.drives:
            deadline = drive.watchdog_deadline_s
            if deadline is not None and deadline < due:
                due = deadline
        return max(0.0, due - now)

    def poll(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` [s] for a frame, handle it and every frame already queued,
        then do the housekeeping (watchdogs, periodic STATUS, realtime plant advance).

        Returns
        -------
        int
            Frames handled.
        """
        bus, clock, handle = self.bus, self._clock, self.handle
        handled = 0
        msg = bus.recv(timeout_s)
        while msg is not None:
            handle(msg, clock())
            handled += 1
            msg = bus.recv(0.0)
        self.housekeeping(clock())
        return handled

    def housekeeping(self, now_s: float) -> None:
        """Watchdogs, the realtime plant advance and the periodic STATUS, at ``now_s`` [s]."""
        self._catch_up(now_s)
        self._apply_placement()
        if now_s >= self._next_status_s:
            for index in range(len(self.drives)):
                self._send_status(index, now_s)
            self._next_status_s += self._status_period_s
            if self._next_status_s <= now_s:  # fell behind (a stall): restart the schedule
                self._next_status_s = now_s + self._status_period_s

    def handle(self, msg: can.Message, now_s: float) -> None:
        """Act on one received frame; bad frames are only counted.

        Parameters
        ----------
        msg
            The frame as received.
        now_s
            Wall (monotonic) time of its reception [s]: the watchdogs are judged at it first,
            and in realtime the plant is advanced to it before the frame takes effect.
        """
        if msg.is_error_frame:
            self._bus_rejected["error-frame"] += 1
            return
        if msg.is_remote_frame:
            self._bus_rejected["remote"] += 1
            return
        route = None if msg.is_extended_id else self._routes.get(msg.arbitration_id)
        if route is None:
            self._bus_rejected["unknown-id"] += 1
            return
        code, index = route
        if not self._lockstep:
            # A drive acts on a frame as it reaches the bus; this process may handle it later.
            now_s = self._arrival_s(msg, now_s)
            self._catch_up(now_s)
        if code == _SYNC:
            self._on_sync(msg.data, now_s)  # lockstep: checks both watchdog clocks itself
            return
        drive = self.drives[index]
        if self._lockstep and drive.check_watchdog(now_s):  # a command after the deadline is too late
            self._send_status(index, now_s)
        silent = self._silent
        if silent is not None and silent[index]:  # a dead transceiver: the drive never sees it
            self._lost_frames[index] += 1
            return
        if code == _CURRENT_CMD:
            # Lockstep: plant time is the previous SYNC's, so the command holds from there.
            drive.on_current_cmd(msg.data, now_s, self._plant_time_s)
        elif drive.on_drive_control(msg.data, now_s, self._plant_time_s):
            self._send_status(index, now_s)

    # -- internals ---------------------------------------------------------------------------

    def _catch_up(self, now_s: float) -> None:
        """Honour the wall-clock watchdogs up to ``now_s`` and, in realtime, advance the arm."""
        drives = self.drives
        if self._lockstep:
            if self._plant_time_s >= self._next_fault_s:  # only at_s = 0 before the first SYNC
                self._fire_faults(now_s)
            for index in range(len(drives)):
                if drives[index].check_watchdog(now_s):
                    self._send_status(index, now_s)
            return
        while True:  # expired watchdog deadlines and fault events, earliest first, each at its own instant
            first, when = -1, now_s
            for index in range(len(drives)):
                deadline = drives[index].watchdog_deadline_s
                if deadline is not None and deadline <= when:
                    first, when = index, deadline
            fault_at = self._t0_s + self._next_fault_s
            if fault_at <= when:
                self._advance_to(self._next_fault_s)
                self._fire_faults(fault_at)
                continue
            if first < 0:
                break
            self._advance_to(when - self._t0_s)
            drives[first].check_watchdog(when)
            self._send_status(first, when)
        self._advance_to(now_s - self._t0_s)

    def _arrival_s(self, msg: can.Message, now_s: float) -> float:
        """Realtime: when ``msg`` reached the bus, on the monotonic clock [s].

        A drive latches its encoder as the SYNC arrives and applies a current command as it
        arrives; this process may handle them later (a thread switch, a stall, or, co-hosted,
        the controller's next read: its commands wait there for most of a period). Acting at
        the handling time would latch a sample late by that much (a velocity spike in a
        controller that differentiates positions over the SYNCs' spacing) and hold the old
        torque too long; a command handled after the SYNC that followed it would even move
        that SYNC's latch. The frame's timestamp (the kernel's on SocketCAN, the sender's on
        a virtual bus: wall-clock time) gives its age, trusted up to :data:`MAX_FRAME_AGE_S`;
        never before the plant's present. With an injected clock, ``now_s``."""
        if self._wall_clock is None or not msg.timestamp:
            return now_s
        age = self._wall_clock() - msg.timestamp
        return max(now_s - min(max(age, 0.0), MAX_FRAME_AGE_S), self._t0_s + self._plant_time_s)

    def _torques(self) -> Vec2:
        """The joint torques applied to the arm [N·m], saturated at the robot's limits."""
        lim1, lim2 = self._tau_limit_nm
        tau1, tau2 = self.drives[0].torque_nm, self.drives[1].torque_nm
        return (min(max(tau1, -lim1), lim1), min(max(tau2, -lim2), lim2))

    def _advance_to(self, plant_s: float) -> None:
        """Realtime: integrate the arm from the plant time to ``plant_s`` under constant torque."""
        dt = plant_s - self._plant_time_s
        if dt <= 0.0:
            return
        step, tau, period = self._integrator.step, self._torques(), self._period_s
        q, dq = self._q, self._dq
        while dt >= period:
            q, dq = step(q, dq, tau, period)
            dt -= period
        if dt > 1e-12:
            q, dq = step(q, dq, tau, dt)
        self._q, self._dq = q, dq
        self._plant_time_s = plant_s

    def _on_sync(self, data: bytearray, now_s: float) -> None:
        try:
            counter = decode_sync(data)
        except FrameError as error:
            self._bus_rejected[error.kind] += 1
            return
        if counter == self._last_sync:  # a duplicated SYNC: latching again would answer twice
            self._bus_rejected["repeated"] += 1
            return
        self._last_sync = counter
        self._syncs += 1
        drives = self.drives
        if self._lockstep:
            if self._started:
                self._q, self._dq = self._integrator.step(self._q, self._dq, self._torques(), self._period_s)
                self._cycles += 1
                self._plant_time_s = self._cycles * self._period_s
            else:
                self._started = True  # plant time starts here, at 0
            plant = self._plant_time_s
            if plant >= self._next_fault_s:
                self._fire_faults(now_s)
            for index in range(len(drives)):
                if drives[index].check_watchdog(now_s, plant):
                    self._send_status(index, now_s)
        latched = self._latched
        latched.append((self._q, self._dq))
        q, dq = latched[0]
        std = self._noise_std
        send = self.bus.send
        silent = self._silent
        for index in range(len(drives)):
            drive = drives[index]
            noise = self._rng.gauss(0.0, std) if std > 0.0 else 0.0  # drawn for every joint, silent or not
            if silent is not None and silent[index]:
                continue  # a dead transceiver: the SYNC never reaches the drive, nothing answers
            payload = drive.on_sync(q[index], counter, noise)
            try:
                send(can.Message(arbitration_id=drive.codec.encoder_id, is_extended_id=False, data=payload))
                if self._reports_velocity:  # the drive's own velocity measurement, at the same instant
                    # the field saturates, as a drive's measurement does (±2147 rad/s on the motor)
                    motor = max(-VELOCITY_LIMIT_RAD_S, min(VELOCITY_LIMIT_RAD_S, drive.joint.motor_velocity_rad_s(dq[index])))
                    velocity = drive.codec.encode_velocity(motor, counter)
                    send(can.Message(arbitration_id=drive.codec.velocity_id, is_extended_id=False, data=velocity))
            except can.CanError:
                self._send_errors += 1

    def _send_status(self, index: int, now_s: float) -> None:
        """Send drive ``index``'s STATUS; note a fault entered since the last one."""
        drive = self.drives[index]
        if drive.state is _FAULT and self._states[index] is not _FAULT:
            self._faults.append({
                "joint": drive.joint.name,
                "node": drive.joint.node_id,
                "fault": drive.fault.name.lower(),
                "plant_time_s": self._plant_time_s,
                "monotonic_s": now_s,
            })
        self._states[index] = drive.state
        silent = self._silent
        if silent is not None and silent[index]:
            return  # the fault is noted above; the frame never leaves the dead transceiver
        msg = can.Message(arbitration_id=drive.codec.status_id, is_extended_id=False, data=drive.status_payload())
        try:
            self.bus.send(msg)
        except can.CanError:
            self._send_errors += 1

    # -- injected faults ---------------------------------------------------------------------

    def _fire_faults(self, now_s: float) -> None:
        """Apply every scheduled event due at the current plant time, in order."""
        events, plant = self._fault_events, self._plant_time_s
        while self._next_event < len(events) and events[self._next_event].time_s - EVENT_SLACK_S <= plant:
            event = events[self._next_event]
            self._next_event += 1
            self._apply_fault_event(event, now_s)
        self._next_fault_s = (events[self._next_event].time_s - EVENT_SLACK_S
                              if self._next_event < len(events) else math.inf)

    def _apply_fault_event(self, event: FaultEvent, now_s: float) -> None:
        """Start or end one fault at the current plant time and ``now_s`` [s] (monotonic)."""
        fault = self._fault_schedule.faults[event.fault]
        record = self._injected[event.fault]
        index = fault.index
        drive = self.drives[index]
        when = "fired" if event.starts else "ended"
        record[f"{when}_plant_time_s"] = self._plant_time_s
        record[f"{when}_monotonic_s"] = now_s
        kind = fault.kind
        if kind == "encoder-freeze":
            if event.starts:
                drive.freeze_encoder()
            else:
                drive.release_encoder()
        elif kind == "encoder-jump":
            drive.shift_encoder(fault.counts if event.starts else -fault.counts)
        elif kind == "drive-fault":
            if drive.trip(FaultCode.INTERNAL):  # its own protection: zero current, STATUS at once
                self._send_status(index, now_s)
        elif event.starts:  # drive-silent
            self._silences[index] += 1
            if self._silent is None:
                self._silent = [False] * len(self.drives)
            self._silent[index] = True
            self._lost_at_start[event.fault] = self._lost_frames[index]
        else:
            record["lost_frames"] = self._lost_frames[index] - self._lost_at_start.pop(event.fault)
            self._silences[index] -= 1
            if self._silences[index] == 0 and self._silent is not None:
                self._silent[index] = False
                if not any(self._silent):
                    self._silent = None  # back to the fault-free paths
                # Back on the bus: say at once what happened meanwhile (e.g. a watchdog fault).
                self._send_status(index, now_s)
