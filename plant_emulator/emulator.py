"""The plant emulator service: the arm and one emulated drive per joint, as nodes on a CAN bus.

The controller and the emulator talk only through frames of the rig's drive protocol
(``[drive] protocol``: hil-drive, cia402, odrive); the emulator is "just another node" on the
``can.BusABC`` it is given, so the controller cannot tell it from real drives except by timing.
This module is the protocol-free part: the arm, plant time, encoder latency and noise, the
watchdog deadlines on both clocks and the fault schedule. The protocol's emulated drives
(:class:`drivers.interface.EmulatedDrives`, found in :mod:`drivers.registry`) handle the
frames and ask this module, through :class:`drivers.interface.PlantPort`, for samples.

The description below is of hil-drive's frames (:mod:`drivers.hil_drive_emulated`); a protocol
names its sample request (SYNC, an encoder request) and its periodic frames (STATUS,
heartbeats) in its own module.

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

from drivers.interface import EmulatedDrives, PlantPort
from drivers.registry import protocol
from drivers.rig import TIMINGS, Rig
from hil_common.fault_spec import FaultSpec
from hil_common.models.integrator import Rk4Integrator
from hil_common.models.two_link import Vec2
from hil_common.robots import Robot
from plant_emulator.faults import EVENT_SLACK_S, EmulatorFaults, FaultEvent

#: Realtime: a frame's timestamp is trusted as its arrival on the bus up to this age [s]; an
#: older stamp (another clock, a clock step) counts as this old.
MAX_FRAME_AGE_S = 0.1


class Emulator(PlantPort):
    """The emulated plant: arm dynamics and the rig protocol's emulated drives serving one bus.

    Constructing it sends nothing: every drive's first periodic frame goes out at the first
    :meth:`poll` (or :meth:`housekeeping`), so a co-hosted controller whose bus is opened after
    the emulator still sees it.

    Parameters
    ----------
    rig
        Drives, their scaling, period, watchdog, protocol and emulator settings.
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
        :class:`~hil_common.fault_spec.FaultSpec` is validated here); ``None`` or empty: none.

    Attributes
    ----------
    drive_set
        The protocol's emulated drives; ``drives`` is its per-joint drives.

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
        self._integrator = Rk4Integrator(robot.arm, robot.integrator_substeps)
        self._tau_limit_nm = robot.torque_limit_nm
        self._q: Vec2 = (float(q0[0]), float(q0[1]))
        self._dq: Vec2 = (float(dq0[0]), float(dq0[1]))
        self._send_errors = 0

        # Lockstep has no wall-clock period: a host stall shorter than the lockstep wall-clock
        # watchdog is not a fault (plant time stands still meanwhile); a dead controller is.
        wall_watchdog_s = max(rig.watchdog_s, rig.emulator.lockstep_wall_watchdog_s) if self._lockstep else None
        self.drive_set: EmulatedDrives = protocol(rig.drive.protocol).emulated_class()(
            rig, self, self._send, wall_watchdog_s
        )
        self.drives: Sequence[Any] = self.drive_set.drives
        self._in_fault = [drive.in_fault for drive in self.drives]  # to notice entering a fault

        settings = rig.emulator
        self._noise_std = settings.encoder_noise_counts
        self._rng = random.Random(settings.seed)
        self._noise = [0.0] * len(self.drives)
        # The encoder reports the state of `latency` samples ago: a queue of latched (q, q̇),
        # prefilled with the start state (the arm rested there before the start).
        self._latched: deque[tuple[Vec2, Vec2]] = deque(
            [(self._q, self._dq)] * (settings.encoder_latency_cycles + 1), maxlen=settings.encoder_latency_cycles + 1
        )

        self._syncs = 0
        self._placement: tuple[Vec2, Vec2] | None = None  # place_arm's request, for the serving thread
        # the clock frame timestamps are comparable to (None: they are not trusted)
        self._wall_clock = wall_clock if wall_clock is not None else time.time if clock is time.monotonic else None
        self._cycles = 0  # lockstep: periods integrated; plant time = cycles · period
        self._started = False  # lockstep: the first sample was requested
        self._plant_time_s = 0.0
        self._faults: list[dict[str, Any]] = []

        self._setup_faults(faults)

        self._t0_s = clock()  # realtime: plant time is clock() − t0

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
        self._silences = [0] * joints  # active silences per drive (they may overlap)
        self._lost_at_start: dict[int, int] = {}  # silent fault → lost frames at its start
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
            record.update(
                source=fault.source,
                fired_plant_time_s=None,
                fired_monotonic_s=None,
                ended_plant_time_s=None,
                ended_monotonic_s=None,
            )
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
        if any(drive.enabled for drive in self.drives):
            raise RuntimeError("the arm is moved by hand only while every drive is disabled or in fault")
        self._placement = ((float(q0[0]), float(q0[1])), (float(dq0[0]), float(dq0[1])))

    def _apply_placement(self) -> None:
        placement, self._placement = self._placement, None
        if placement is not None:
            self._q, self._dq = placement
            self._latched.extend([placement] * (self._latched.maxlen or 1))

    @property
    def lockstep(self) -> bool:
        """Lockstep timing: one period of plant time per sample request."""
        return self._lockstep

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
        """Plant time [s]: lockstep, periods integrated since the first sample request;
        realtime, time since the emulator started, up to the last frame or housekeeping."""
        return self._plant_time_s

    @property
    def syncs(self) -> int:
        """Sample requests handled (valid SYNCs)."""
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
            ``timing``, ``protocol``, ``syncs``, ``plant_time_s``, ``q_rad``, ``dq_rad_s``;
            ``drives``: per drive its protocol's summary (joint, node, state, fault,
            ``rejected_frames`` per kind, ``refused_commands``, ...) and, the same on every
            protocol, ``enabled``, ``in_fault`` and ``torque_nm`` (the applied joint torque
            [N·m], where the protocol's summary lacks it); ``bus_rejected_frames``
            per kind (unknown ids, error frames, remote frames, bad sample requests);
            ``refused_commands`` in total; ``faults``: each fault entered with its joint, node,
            fault name, ``watchdog`` (True: the drive's own watchdog tripped), ``plant_time_s``
            and ``monotonic_s`` (the injected clock);
            ``send_errors``; ``injected_faults``: each scheduled fault with its ``kind``,
            ``joint`` (numbered from 1), ``joint_name``, ``node``, ``at_s``, ``duration_s``
            (None: to the end), ``counts`` (encoder-jump), ``source``, when it fired and ended
            (``fired_plant_time_s``, ``fired_monotonic_s``, ``ended_plant_time_s``,
            ``ended_monotonic_s``; None when it did not happen: not reached, or to the end, or
            a drive-fault, which only clear-fault ends) and, for drive-silent, ``lost_frames``
            addressed to the drive meanwhile.
        """
        lost = self.drive_set.lost_frames
        injected = [dict(record) for record in self._injected]
        for fault, before in self._lost_at_start.items():  # silences still going on
            injected[fault]["lost_frames"] = lost[self._fault_schedule.faults[fault].index] - before
        drives = [drive.summary() for drive in self.drives]
        for drive, entry in zip(self.drives, drives):  # the same words on every protocol
            entry.update(enabled=bool(drive.enabled), in_fault=bool(drive.in_fault))
            entry.setdefault("torque_nm", float(drive.torque_nm))
        return {
            "rig": self.rig.name,
            "protocol": self.rig.drive.protocol,
            "timing": self.timing,
            "syncs": self._syncs,
            "plant_time_s": self._plant_time_s,
            "q_rad": list(self._q),
            "dq_rad_s": list(self._dq),
            "drives": drives,
            "bus_rejected_frames": dict(self.drive_set.bus_rejected),
            "refused_commands": sum(int(drive.get("refused_commands", 0)) for drive in drives),
            "faults": [dict(fault) for fault in self._faults],
            "send_errors": self._send_errors,
            "injected_faults": injected,
        }

    # -- serving -----------------------------------------------------------------------------

    def serve(self, should_stop: Callable[[], bool]) -> None:
        """Poll until ``should_stop()`` is true (checked between polls).

        Each wait is at most a period, and never beyond the next periodic frame or watchdog
        deadline.
        """
        while not should_stop():
            self.poll(self.next_timeout_s())

    def next_timeout_s(self) -> float:
        """How long the next poll may wait [s]: up to a period, the next periodic frame or
        the earliest watchdog deadline, whichever comes first."""
        now = self._clock()
        due = min(now + self._period_s, self.drive_set.next_due_s())
        for drive in self.drives:
            deadline = drive.watchdog_deadline_s
            if deadline is not None and deadline < due:
                due = deadline
        return max(0.0, due - now)

    def poll(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` [s] for a frame, handle it and every frame already queued,
        then do the housekeeping (watchdogs, periodic frames, realtime plant advance).

        Returns
        -------
        int
            Frames handled.
        """
        msg = self.bus.recv(timeout_s)
        handled = 0 if msg is None else self.take_frames(msg)
        self.housekeeping(self._clock())
        return handled

    def take_frames(self, first: can.Message | None = None) -> int:
        """Handle ``first`` (a frame already received, if any) and every frame queued, without
        waiting and without the housekeeping; returns how many."""
        bus, clock, handle = self.bus, self._clock, self.drive_set.handle
        handled = 0
        msg = bus.recv(0.0) if first is None else first
        while msg is not None:
            handle(msg, clock())
            handled += 1
            msg = bus.recv(0.0)
        return handled

    def handle(self, msg: can.Message, now_s: float) -> None:
        """Act on one received frame at ``now_s`` [s] (monotonic): the protocol's drives take it."""
        self.drive_set.handle(msg, now_s)

    def housekeeping(self, now_s: float) -> None:
        """Watchdogs, the realtime plant advance and the periodic frames, at ``now_s`` [s]."""
        self._catch_up(now_s)
        self._apply_placement()
        self.drive_set.housekeeping(now_s)

    # -- the plant port ----------------------------------------------------------------------

    def arrive(self, msg: can.Message, now_s: float) -> float:
        """Realtime: the frame's arrival on the bus (:meth:`_arrival_s`), with the watchdogs and
        the arm advanced to it."""
        now_s = self._arrival_s(msg, now_s)
        self._catch_up(now_s)
        return now_s

    def sample(self, now_s: float) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        """A sample request at ``now_s`` [s]. Lockstep: plant time starts at the first request,
        with no integration on it; on every later one the arm is integrated over exactly one
        period under the torques in force, due faults fire, and the watchdogs are judged on
        both clocks. Then the encoders latch the state of ``encoder_latency_cycles`` requests
        before, and each joint gets its noise (drawn for every joint, silent or not, from
        ``random.Random(seed)``, and only when the deviation is positive, so ideal runs are exact)."""
        self._syncs += 1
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
            drives = self.drives
            for index in range(len(drives)):
                if drives[index].check_watchdog(now_s, plant):
                    self.drive_set.announce(index, now_s)
        latched = self._latched
        latched.append((self._q, self._dq))
        q, dq = latched[0]
        std, noise = self._noise_std, self._noise
        if std > 0.0:  # an ideal encoder draws nothing, and its noise stays 0
            gauss = self._rng.gauss
            for index in range(len(noise)):
                noise[index] = gauss(0.0, std)
        return q, dq, noise

    def state_changed(self, index: int, now_s: float) -> None:
        """Note a fault drive ``index`` entered since it was last announced."""
        drive = self.drives[index]
        in_fault = drive.in_fault
        if in_fault and not self._in_fault[index]:
            summary = drive.summary()
            self._faults.append(
                {
                    "joint": drive.joint.name,
                    "node": drive.joint.node_id,
                    "fault": summary.get("fault", "fault"),
                    "watchdog": bool(getattr(drive, "watchdog_tripped", False)),
                    "plant_time_s": self._plant_time_s,
                    "monotonic_s": now_s,
                }
            )
        self._in_fault[index] = in_fault

    # -- internals ---------------------------------------------------------------------------

    def _send(self, msg: can.Message) -> None:
        """Send one frame; a refused one is counted (``send_errors``), never raised."""
        try:
            self.bus.send(msg)
        except can.CanError:
            self._send_errors += 1

    def _catch_up(self, now_s: float) -> None:
        """Honour the wall-clock watchdogs up to ``now_s`` and, in realtime, advance the arm."""
        drives, announce = self.drives, self.drive_set.announce
        if self._lockstep:
            if self._plant_time_s >= self._next_fault_s:  # only at_s = 0 before the first sample
                self._fire_faults(now_s)
            for index in range(len(drives)):
                if drives[index].check_watchdog(now_s):
                    announce(index, now_s)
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
            announce(first, when)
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

    # -- injected faults ---------------------------------------------------------------------

    def _fire_faults(self, now_s: float) -> None:
        """Apply every scheduled event due at the current plant time, in order."""
        events, plant = self._fault_events, self._plant_time_s
        while self._next_event < len(events) and events[self._next_event].time_s - EVENT_SLACK_S <= plant:
            event = events[self._next_event]
            self._next_event += 1
            self._apply_fault_event(event, now_s)
        self._next_fault_s = (
            events[self._next_event].time_s - EVENT_SLACK_S if self._next_event < len(events) else math.inf
        )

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
        drive_set = self.drive_set
        if kind == "encoder-freeze":
            if event.starts:
                drive.encoder_faults.freeze()
            else:
                drive.encoder_faults.release()
        elif kind == "encoder-jump":
            drive.encoder_faults.shift(fault.counts if event.starts else -fault.counts)
        elif kind == "drive-fault":
            if drive.trip_internal():  # its own protection: zero current, announced at once
                drive_set.announce(index, now_s)
        elif event.starts:  # drive-silent
            self._silences[index] += 1
            drive_set.silent[index] = True
            self._lost_at_start[event.fault] = drive_set.lost_frames[index]
        else:
            record["lost_frames"] = drive_set.lost_frames[index] - self._lost_at_start.pop(event.fault)
            self._silences[index] -= 1
            if self._silences[index] == 0:
                drive_set.silent[index] = False
                # Back on the bus: say at once what happened meanwhile (e.g. a watchdog fault).
                drive_set.announce(index, now_s)
