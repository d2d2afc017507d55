"""The controller's side of the ODrive protocol: :class:`OdriveBus`, the
:class:`drivers.interface.DriveBus` of CANSimple axes (firmware 0.6) in torque control.

Per cycle (no SYNC: the controller paces the loop):

* :meth:`OdriveBus.read` takes what is already queued, then, in lockstep and with
  ``estimates = "polled"``, sends an RTR of Get_Encoder_Estimates to every axis in joint order
  and takes frames until every axis answered or the deadline passed; with ``"cyclic"``
  (realtime only) it waits for each axis's next cyclic estimates. Each joint gets its newest
  estimate and its age.
* :meth:`OdriveBus.write` sends one Set_Input_Torque per axis: joint torque → motor torque
  (direction, gear ratio), saturated at the joint's torque limit.

Polled or cyclic in realtime
----------------------------
Polling samples every axis at the controller's request, so a sample is of a known instant and
of the cycle it serves (as with a SYNC), at the cost of two RTRs per cycle (2 × 55 bits).
Cyclic estimates (``encoder_msg_rate_ms``) come on the axes' own clock, unsynchronised with
the loop: a sample is up to one encoder period old and its instant is only known by its
arrival; but they save the RTRs. The rig chooses: the SCARA's 1 kHz loop polled would load
its 1 Mbit/s bus to 57.3 % worst case, above the 50 % limit, cyclic to 46.3 %; the CICESE's
400 Hz loop polls (23.1 %). Lockstep always polls: the emulator advances one period per request.

No frame has a counter: a late answer cannot be told from a fresh one by its content. So
:meth:`read` first takes everything already received (late answers update the joint as
"not fresh", sampled at the earlier request) and only then requests; an answer still in flight
at the request would be taken as the fresh one (at most one period off; :attr:`late_estimates`
counts the answers that came outside their cycle).

Faults (:attr:`fault_reported`, :meth:`drive_faults`): a heartbeat whose Axis_Error is not 0
(the error bits by ODrive's names), an armed axis whose heartbeat says it left
CLOSED_LOOP_CONTROL, and an axis whose heartbeat is missing for ``heartbeat_timeout_s`` (in
lockstep at least the rig's ``lockstep_wall_watchdog_s``: a host stall stalls both ends).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, ClassVar, Sequence

import can

from drivers.interface import BusHealth, DriveBus, DriveError, DriveStatus, FrameRate, JointReading, RigMismatchError
from drivers.odrive import codec
from drivers.odrive.codec import (
    FRAME_ERROR_KINDS,
    AxisState,
    CmdId,
    ControlMode,
    ErrorReport,
    FrameError,
    Heartbeat,
    InputMode,
    Version,
)
from drivers.odrive.settings import check_rig
from drivers.rig import Rig

#: At most this many frames are read per cycle (a babbling node cannot hold the loop).
MAX_READS_PER_CYCLE = 64
#: How often a wait re-sends what it waits on (Get_Version requests, zero torque) [s].
RESEND_S = 0.05

_HEARTBEAT = int(CmdId.HEARTBEAT)
_ESTIMATES = int(CmdId.GET_ENCODER_ESTIMATES)
_VERSION = int(CmdId.GET_VERSION)
_ERROR = int(CmdId.GET_ERROR)
#: What axes send: the controller's receive filters pass these commands of any node.
AXIS_TO_HOST = (CmdId.HEARTBEAT, CmdId.GET_ENCODER_ESTIMATES, CmdId.GET_VERSION, CmdId.GET_ERROR)
_CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL
_TWO_PI = 2.0 * math.pi


def _state_name(state: AxisState) -> str:
    return state.name.lower().replace("_", " ")


class OdriveBus(DriveBus):
    """The rig's ODrive axes on one bus (see the module docstring).

    Parameters
    ----------
    bus, rig, clock
        As :class:`drivers.interface.DriveBus`.

    Attributes
    ----------
    late_estimates
        Estimates that came outside the cycle that requested them (late or extra).

    Raises
    ------
    hil_common.config.ConfigError
        A node id outside ODrive's 0..63.
    """

    protocol: ClassVar[str] = "odrive"
    sample_name: ClassVar[str] = "encoder estimates"

    def __init__(self, bus: can.BusABC, rig: Rig, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(bus, rig, clock)
        self.settings = settings = check_rig(rig)
        joints = rig.joints
        n = len(joints)
        self.health = BusHealth(rejected=dict.fromkeys(FRAME_ERROR_KINDS, 0))
        self.fault_reported = False
        self._velocity = rig.velocity_source == "drive"
        self.reading = JointReading.empty(n, self._velocity)
        self._polled = rig.timing == "lockstep" or settings.estimates == "polled"
        lockstep_floor = rig.emulator.lockstep_wall_watchdog_s if rig.timing == "lockstep" else 0.0
        self._heartbeat_timeout_s = max(settings.heartbeat_timeout_s, lockstep_floor)
        self._routes: dict[int, tuple[int, int]] = {}
        for index, joint in enumerate(joints):
            for cmd in AXIS_TO_HOST:
                self._routes[codec.arbitration_id(joint.node_id, cmd)] = (int(cmd), index)
        self._nodes = {joint.node_id for joint in joints}
        self.heartbeats: list[Heartbeat | None] = [None] * n
        self.versions: list[Version | None] = [None] * n
        self.errors: list[ErrorReport | None] = [None] * n
        self._heartbeat_s = [-math.inf] * n
        self._heartbeat_count = [0] * n  # heartbeats received, to wait for one after a request
        self._lost = [False] * n
        self._armed = False
        self._pos_turns = [0.0] * n
        self._vel_turns_s = [0.0] * n
        self._new = [False] * n  # an estimate came since the last read took one
        self._arrived_s = [0.0] * n
        self._sample_s = [-math.inf] * n  # the sampling instant of each joint's newest estimate
        self._requested_s = -math.inf  # this cycle's request
        self.late_estimates = 0
        self._cpr = [j.counts_per_motor_rev for j in joints]
        self._limits = [j.torque_limit_nm for j in joints]
        self._to_motor = [j.direction / j.gear_ratio for j in joints]
        self._kt = [j.torque_constant_nm_per_a for j in joints]
        self._requests = [
            can.Message(
                arbitration_id=codec.arbitration_id(j.node_id, CmdId.GET_ENCODER_ESTIMATES),
                is_extended_id=False,
                is_remote_frame=True,
                dlc=8,
            )
            for j in joints
        ]
        self._torques = [
            can.Message(
                arbitration_id=codec.arbitration_id(j.node_id, CmdId.SET_INPUT_TORQUE),
                is_extended_id=False,
                dlc=codec.SET_INPUT_TORQUE_DLC,
            )
            for j in joints
        ]

    # -- the rig's frames -------------------------------------------------------------------

    @classmethod
    def frame_rates(cls, rig: Rig) -> list[FrameRate]:
        """Per axis and cycle one Set_Input_Torque (4 bytes) and one Get_Encoder_Estimates
        (8 bytes), polled by an RTR or cyclic as the rig's realtime ``estimates`` says (the
        deployment's load: lockstep's extra RTRs go over a bus without a bit rate); a Heartbeat
        per axis every ``heartbeat_period_s``; the set-up frames at 0/s (state changes only)."""
        settings = check_rig(rig)
        n, hz = len(rig.joints), 1.0 / rig.period_s
        nodes = [j.node_id for j in rig.joints]

        def ids(cmd: CmdId) -> tuple[int, ...]:
            return tuple(codec.arbitration_id(node, cmd) for node in nodes)

        polled = settings.estimates == "polled"
        estimates_per_s = n * hz if polled else n / settings.encoder_period_s
        rates = [
            FrameRate(
                "Set_Input_Torque",
                "controller",
                codec.SET_INPUT_TORQUE_DLC,
                n * hz,
                frame_ids=ids(CmdId.SET_INPUT_TORQUE),
            )
        ]
        if polled:
            rates.append(
                FrameRate(
                    "Get_Encoder_Estimates (RTR)",
                    "controller",
                    0,
                    n * hz,
                    remote=True,
                    frame_ids=ids(CmdId.GET_ENCODER_ESTIMATES),
                )
            )
        rates += [
            FrameRate("Get_Encoder_Estimates", "drive", 8, estimates_per_s, frame_ids=ids(CmdId.GET_ENCODER_ESTIMATES)),
            FrameRate("Heartbeat", "drive", 8, n / settings.heartbeat_period_s, frame_ids=ids(CmdId.HEARTBEAT)),
            FrameRate("Set_Axis_State", "controller", 8, 0.0, frame_ids=ids(CmdId.SET_AXIS_STATE)),
            FrameRate("Set_Controller_Mode", "controller", 8, 0.0, frame_ids=ids(CmdId.SET_CONTROLLER_MODE)),
            FrameRate("Clear_Errors", "controller", 1, 0.0, frame_ids=ids(CmdId.CLEAR_ERRORS)),
        ]
        return rates

    @classmethod
    def receive_filters(cls, rig: Rig) -> list[dict[str, Any]] | None:
        """What axes send (Heartbeat, estimates, Get_Version, Get_Error) of any node, so a
        foreign node is noticed; no other master's commands."""
        return [{"can_id": int(cmd), "can_mask": codec.CMD_ID_MASK, "extended": False} for cmd in AXIS_TO_HOST]

    @property
    def velocity_from_drive(self) -> bool:
        """The rig's ``velocity_source`` is ``drive``: the estimates' vel_estimate is used."""
        return self._velocity

    # -- frames in --------------------------------------------------------------------------

    def _take(self, msg: can.Message | None) -> int:
        """Check and take one frame; returns the joint whose estimate it is (else −1)."""
        if msg is None:
            return -1
        health = self.health
        if not health.take(msg):  # counted; an error or remote frame goes no further
            return -1
        route = None if msg.is_extended_id else self._routes.get(msg.arbitration_id)
        if route is None:
            node, cmd = codec.split_id(msg.arbitration_id)
            if not msg.is_extended_id and node not in self._nodes and cmd in AXIS_TO_HOST:
                health.foreign_nodes.add(node)
            health.rejected["unknown-id"] += 1
            return -1
        cmd, index = route
        try:
            if cmd == _ESTIMATES:
                self._pos_turns[index], self._vel_turns_s[index] = codec.decode_encoder_estimates(msg.data)
                self._arrived_s[index] = self.clock()
                return index
            if cmd == _HEARTBEAT:
                beat = codec.decode_heartbeat(msg.data)
                self.heartbeats[index] = beat
                self._heartbeat_s[index] = self.clock()
                self._heartbeat_count[index] += 1
                self._lost[index] = False
                if beat.axis_error or (self._armed and beat.axis_state is not _CLOSED_LOOP):
                    self.fault_reported = True
            elif cmd == _VERSION:
                self.versions[index] = codec.decode_version(msg.data)
            else:
                self.errors[index] = codec.decode_error(msg.data)
        except FrameError as error:
            health.rejected[error.kind] += 1
            health.corrupted += 1
        return -1

    def _drain(self, max_frames: int) -> int:
        """Take frames already received, at most ``max_frames``; late estimates update their
        joint as not fresh. Returns how many."""
        taken = 0
        while taken < max_frames and (msg := self.bus.recv(0.0)) is not None:
            index = self._take(msg)
            if index >= 0:
                self._late(index)
            taken += 1
        return taken

    def _late(self, index: int) -> None:
        if self._polled:  # an answer to an earlier request: its sample is of that request
            self.late_estimates += 1
            self._sample_s[index] = self._requested_s
            self._set_joint(index)
        else:
            self._new[index] = True  # cyclic: new since the last read, fresh for this one

    def _set_joint(self, index: int) -> None:
        joint = self.rig.joints[index]
        self.reading.position_rad[index] = joint.joint_rad(self._pos_turns[index] * self._cpr[index] - joint.home_count)
        velocity = self.reading.velocity_rad_s
        if velocity is not None:
            velocity[index] = joint.joint_velocity_rad_s(self._vel_turns_s[index] * _TWO_PI)

    def _check_heartbeats(self, now_s: float) -> None:
        timeout, beats = self._heartbeat_timeout_s, self._heartbeat_s
        for index in range(len(beats)):
            if now_s - beats[index] > timeout and not self._lost[index] and beats[index] > -math.inf:
                self._lost[index] = True
                self.fault_reported = True

    # -- sending ----------------------------------------------------------------------------

    def _send(self, index: int, cmd: CmdId, data: bytes) -> None:
        node = self.rig.joints[index].node_id
        self.bus.send(can.Message(arbitration_id=codec.arbitration_id(node, cmd), is_extended_id=False, data=data))
        self.health.frames_out += 1
        self.health.data_bytes_out += len(data)

    def _request(self, index: int, cmd: CmdId) -> None:
        node = self.rig.joints[index].node_id
        self.bus.send(
            can.Message(
                arbitration_id=codec.arbitration_id(node, cmd), is_extended_id=False, is_remote_frame=True, dlc=8
            )
        )
        self.health.frames_out += 1

    def _request_state(self, state: AxisState) -> list[int]:
        """Set_Axis_State to every axis; returns the heartbeat counts before it."""
        counts = list(self._heartbeat_count)
        data = codec.encode_set_axis_state(state)
        for index in range(len(self.rig.joints)):
            self._send(index, CmdId.SET_AXIS_STATE, data)
        return counts

    def _wait(self, timeout_s: float, done: Callable[[], bool], every: Callable[[], None] | None = None) -> bool:
        """Take frames until ``done()`` or ``timeout_s`` [s]; ``every`` is called every
        :data:`RESEND_S` meanwhile, or a quarter of the axes' watchdog where that is shorter
        (zero torque keeps an armed axis's watchdog fed). Returns ``done()``."""
        clock = self.clock
        deadline = clock() + timeout_s
        interval = min(RESEND_S, 0.25 * self.rig.watchdog_s)
        resend = clock() + interval
        while not done():
            now = clock()
            if now >= deadline:
                return done()
            if every is not None and now >= resend:
                every()
                resend = now + interval
            self._take_or_late(self.bus.recv(min(deadline - now, interval)))
        return True

    def _take_or_late(self, msg: can.Message | None) -> None:
        index = self._take(msg)
        if index >= 0:
            self._late(index)

    def _who(self, index: int) -> str:
        joint = self.rig.joints[index]
        return f"ODrive node {joint.node_id} ({joint.name})"

    def _where(self) -> str:
        return f"{self.rig.bus.interface}:{self.rig.bus.channel}"

    # -- lifecycle --------------------------------------------------------------------------

    def configure(self, timeout_s: float) -> None:
        """Wait for every axis's heartbeat and Get_Version; check the identity against the rig
        and that no axis is in error; set torque control with passthrough input; leave every
        axis IDLE.

        Raises
        ------
        DriveError
            An axis did not answer (naming it), or is in error (its active errors and disarm
            reason by ODrive's names; Get_Error is asked).
        RigMismatchError
            An axis reports another firmware, protocol or hardware version than the rig's.
        """
        self.fault_reported = False
        self._armed = False
        joints = range(len(self.rig.joints))

        def ask_versions() -> None:
            for index in joints:
                if self.versions[index] is None:
                    self._request(index, CmdId.GET_VERSION)

        ask_versions()
        if not self._wait(
            timeout_s,
            lambda: all(b is not None for b in self.heartbeats) and all(v is not None for v in self.versions),
            ask_versions,
        ):
            raise DriveError(self._silence_report(timeout_s))
        self._check_identity()
        faulted = [i for i in joints if (beat := self.heartbeats[i]) is not None and beat.axis_error]
        if faulted:
            self.errors = [None] * len(self.errors)
            for index in faulted:
                self._request(index, CmdId.GET_ERROR)
            self._wait(min(timeout_s, 0.5), lambda: all(self.errors[i] is not None for i in faulted))
            raise DriveError("; ".join(self._error_report(i) for i in faulted) + "; clear the errors before starting")
        mode = codec.encode_set_controller_mode(ControlMode.TORQUE_CONTROL, InputMode.PASSTHROUGH)
        for index in joints:
            self._send(index, CmdId.SET_CONTROLLER_MODE, mode)
        self.zero()
        if any(b is not None and b.axis_state is not AxisState.IDLE for b in self.heartbeats):
            self._disarm_and_wait(timeout_s)

    def _silence_report(self, timeout_s: float) -> str:
        missing = [self._who(i) for i, beat in enumerate(self.heartbeats) if beat is None]
        if missing:
            text = (
                f"no heartbeat from {', '.join(missing)} within {timeout_s:g} s on {self._where()}: "
                "is the emulator (or the axis) running?"
            )
        else:
            silent = [self._who(i) for i, v in enumerate(self.versions) if v is None]
            text = (
                f"no Get_Version answer from {', '.join(silent)} within {timeout_s:g} s on {self._where()} "
                f"(firmware before 0.6.10 does not have it; this rig expects {self._fw_text()})"
            )
        if self.health.foreign_nodes:
            text += f"; frames seen from ODrive nodes {sorted(self.health.foreign_nodes)}, which the rig does not have"
        return text

    def _fw_text(self) -> str:
        return ".".join(str(part) for part in self.settings.fw_version)

    def _check_identity(self) -> None:
        settings = self.settings
        for index, version in enumerate(self.versions):
            assert version is not None
            wrong = []
            if version.fw_version != settings.fw_version or version.fw_version_unreleased:
                got = ".".join(str(p) for p in version.fw_version) + ("-dev" if version.fw_version_unreleased else "")
                wrong.append(f"firmware {got} (rig: {self._fw_text()})")
            if version.protocol_version != settings.protocol_version:
                wrong.append(f"protocol version {version.protocol_version} (rig: {settings.protocol_version})")
            expected_hw = settings.joints[index].hw_version if index < len(settings.joints) else None
            if expected_hw is not None and version.hw_version != expected_hw:
                wrong.append(
                    f"hardware {'.'.join(map(str, version.hw_version))} (rig: {'.'.join(map(str, expected_hw))})"
                )
            if wrong:
                raise RigMismatchError(
                    f"{self._who(index)} reports {', '.join(wrong)} in Get_Version; "
                    f"rig {self.rig.path} describes another axis"
                )

    def _error_report(self, index: int) -> str:
        beat, report = self.heartbeats[index], self.errors[index]
        assert beat is not None
        if report is None:
            return f"{self._who(index)} is in error: {codec.error_names(beat.axis_error)} (no Get_Error answer)"
        return (
            f"{self._who(index)} is in error: active errors {codec.error_names(report.active_errors)}, "
            f"disarm reason {codec.error_names(report.disarm_reason)} ({_state_name(beat.axis_state)})"
        )

    def enable(self, timeout_s: float) -> None:
        """Zero torque, Set_Axis_State CLOSED_LOOP_CONTROL, and wait for a heartbeat sent after
        it that says so (zero torque re-sent meanwhile: it feeds the axes' watchdog).

        Raises
        ------
        DriveError
            An axis reports an error or did not arm within ``timeout_s`` [s].
        """
        self.zero()
        before = self._request_state(_CLOSED_LOOP)

        def armed_or_failed() -> bool:
            return all(
                self._heartbeat_count[i] > before[i]
                and (beat := self.heartbeats[i]) is not None
                and (beat.axis_state is _CLOSED_LOOP or beat.axis_error != 0)
                for i in range(len(before))
            )

        self._wait(timeout_s, armed_or_failed, self.zero)
        problems = []
        for index, beat in enumerate(self.heartbeats):
            if beat is None or self._heartbeat_count[index] == before[index]:
                problems.append(f"{self._who(index)} sent no heartbeat within {timeout_s:g} s of the request")
            elif beat.axis_error:
                problems.append(
                    f"{self._who(index)} did not arm: {codec.error_names(beat.axis_error)} "
                    f"({beat.procedure_result.name.lower()})"
                )
            elif beat.axis_state is not _CLOSED_LOOP:
                problems.append(f"{self._who(index)} did not arm: {_state_name(beat.axis_state)}")
        if problems:
            self.disable_now()
            raise DriveError("; ".join(problems))
        self._armed = True

    def zero(self) -> None:
        """Set_Input_Torque 0 to every axis."""
        data = codec.encode_set_input_torque(0.0)
        for msg in self._torques:
            msg.data = bytearray(data)
            self.bus.send(msg)
        self.health.frames_out += len(self._torques)
        self.health.data_bytes_out += len(data) * len(self._torques)

    def disable(self, confirm_s: float) -> None:
        """Zero torque, Set_Axis_State IDLE, wait for a heartbeat sent after it that is not
        CLOSED_LOOP_CONTROL.

        Raises
        ------
        DriveError
            An axis did not confirm within ``confirm_s`` [s] (the frames were sent all the same).
        """
        self.zero()
        self._armed = False
        self._disarm_and_wait(confirm_s)

    def _disarm_and_wait(self, confirm_s: float) -> None:
        before = self._request_state(AxisState.IDLE)
        if confirm_s <= 0:
            return  # the seam's "send and return at once" (the service between runs)

        def idle() -> bool:
            return all(
                self._heartbeat_count[i] > before[i]
                and (beat := self.heartbeats[i]) is not None
                and beat.axis_state is not _CLOSED_LOOP
                for i in range(len(before))
            )

        if not self._wait(confirm_s, idle):
            still = [
                self._who(i)
                for i in range(len(before))
                if self._heartbeat_count[i] == before[i]
                or (beat := self.heartbeats[i]) is None
                or beat.axis_state is _CLOSED_LOOP
            ]
            raise DriveError(f"{', '.join(still)} did not confirm IDLE in a heartbeat within {confirm_s:g} s")

    def disable_now(self) -> None:
        """Zero torque and Set_Axis_State IDLE, without waiting for the heartbeats."""
        self.zero()
        self._armed = False
        self._request_state(AxisState.IDLE)

    def clear_fault(self, timeout_s: float) -> None:
        """Clear_Errors to every axis; wait for a heartbeat sent after it without errors. The
        axes stay IDLE. Resets :attr:`BusHealth.bus_off`.

        Raises
        ------
        DriveError
            An axis still reports errors (by name), or sent no heartbeat, within ``timeout_s`` [s].
        """
        before = list(self._heartbeat_count)
        data = codec.encode_clear_errors()
        for index in range(len(before)):
            self._send(index, CmdId.CLEAR_ERRORS, data)

        def clear() -> bool:
            return all(
                self._heartbeat_count[i] > before[i]
                and (beat := self.heartbeats[i]) is not None
                and beat.axis_error == 0
                for i in range(len(before))
            )

        self.health.bus_off = False
        if not self._wait(timeout_s, clear):
            problems = []
            for index, beat in enumerate(self.heartbeats):
                if beat is None or self._heartbeat_count[index] == before[index]:
                    problems.append(f"{self._who(index)} sent no heartbeat within {timeout_s:g} s")
                elif beat.axis_error:
                    problems.append(f"{self._who(index)} still reports {codec.error_names(beat.axis_error)}")
            raise DriveError("; ".join(problems))
        self.fault_reported = any(self._lost)

    # -- the cycle --------------------------------------------------------------------------

    def read(self, deadline_s: float) -> JointReading:
        """The newest estimate of every joint: polled (an RTR to each axis in joint order, then
        their answers until ``deadline_s``, monotonic [s]) or cyclic (each axis's next one).
        Also checks the heartbeats' age (a lost axis sets :attr:`fault_reported`)."""
        reading, clock, bus = self.reading, self.clock, self.bus
        new = self._new
        self._drain(MAX_READS_PER_CYCLE)
        polled = self._polled
        if polled:
            for index in range(len(new)):
                new[index] = False
            for msg in self._requests:
                bus.send(msg)
            self.health.frames_out += len(self._requests)
        reading.sampled_ns = time.monotonic_ns()
        now_s = clock()
        if polled:
            self._requested_s = now_s
        pending = new.count(False)
        for _ in range(MAX_READS_PER_CYCLE):
            if pending == 0:
                break
            remaining = deadline_s - clock()
            frame = bus.recv(remaining if remaining > 0 else 0.0)
            if frame is None:
                break
            index = self._take(frame)
            if index < 0:
                continue
            if new[index]:  # a second one in this cycle: it is newer all the same
                self.late_estimates += 1
            else:
                new[index] = True
                pending -= 1
            if not polled:
                continue
            self._sample_s[index] = now_s
        fresh, age = reading.fresh, reading.age_s
        now_s = clock()
        for index in range(len(new)):
            if new[index]:
                if not polled:
                    self._sample_s[index] = self._arrived_s[index]
                self._set_joint(index)
                fresh[index] = True
                new[index] = False
            else:
                fresh[index] = False
            age[index] = max(0.0, (self._requested_s if polled and fresh[index] else now_s) - self._sample_s[index])
        if not polled and any(fresh):
            first = min(self._arrived_s[i] for i in range(len(fresh)) if fresh[i])
            reading.sampled_ns = int(reading.sampled_ns - (now_s - first) * 1e9)
        self._check_heartbeats(now_s)
        return reading

    def write(self, torques_nm: Sequence[float]) -> tuple[float, ...]:
        """One Set_Input_Torque per axis: motor torque = direction · τ / gear, τ saturated at the
        joint's torque limit first; returns the motor currents that amounts to [A] (motor torque
        / torque constant).

        Raises
        ------
        ValueError
            A torque that is not finite: nothing is sent for any joint.
        """
        for tau in torques_nm:
            if not math.isfinite(tau):
                raise ValueError(f"joint torques must be finite, got {list(torques_nm)}")
        currents = []
        encode, bus = codec.encode_set_input_torque, self.bus
        for index, msg in enumerate(self._torques):
            limit, tau = self._limits[index], torques_nm[index]
            motor = (limit if tau > limit else -limit if tau < -limit else tau) * self._to_motor[index]
            msg.data = bytearray(encode(motor))
            bus.send(msg)
            currents.append(motor / self._kt[index])
        self.health.frames_out += len(self._torques)
        self.health.data_bytes_out += codec.SET_INPUT_TORQUE_DLC * len(self._torques)
        return tuple(currents)

    # -- between runs and for status --------------------------------------------------------

    def idle(self, duration_s: float) -> None:
        """Take every frame for ``duration_s`` [s] (heartbeats stay fresh, losses noticed)."""
        clock = self.clock
        deadline = clock() + duration_s
        while (remaining := deadline - clock()) > 0:
            self._take_or_late(self.bus.recv(remaining))
        self._check_heartbeats(clock())

    def discard_pending(self, max_frames: int = 4096) -> int:
        """Take the frames already received, without waiting; returns how many."""
        return self._drain(max_frames)

    def forget_statuses(self) -> None:
        """Drop the heartbeats seen, so that waits wait for fresh ones."""
        n = len(self.heartbeats)
        self.heartbeats = [None] * n
        self.versions = [None] * n
        self._heartbeat_s = [-math.inf] * n
        self._lost = [False] * n

    def _fault(self, index: int) -> str | None:
        beat = self.heartbeats[index]
        if self._lost[index]:
            return (
                f"no heartbeat for {self.clock() - self._heartbeat_s[index]:.3f} s "
                f"(timeout {self._heartbeat_timeout_s:g} s)"
            )
        if beat is None:
            return None
        if beat.axis_error:
            return f"{codec.error_names(beat.axis_error)} ({_state_name(beat.axis_state)})"
        if self._armed and beat.axis_state is not _CLOSED_LOOP:
            return f"left closed loop control without an error ({_state_name(beat.axis_state)})"
        return None

    def drive_status(self) -> list[DriveStatus]:
        """Every axis as its latest heartbeat says (state names lower case, ``closed loop control``)."""
        statuses = []
        for index, joint in enumerate(self.rig.joints):
            beat, fault = self.heartbeats[index], self._fault(index)
            if beat is None:
                statuses.append(
                    DriveStatus(
                        joint.node_id, joint.name, False, "unknown", False, fault is not None, fault or "unknown"
                    )
                )
                continue
            statuses.append(
                DriveStatus(
                    joint.node_id,
                    joint.name,
                    True,
                    _state_name(beat.axis_state),
                    beat.axis_state is _CLOSED_LOOP,
                    fault is not None,
                    fault or "none",
                    beat.axis_error,
                )
            )
        return statuses

    def drive_faults(self) -> list[str]:
        """One line per axis in fault, naming its node, joint and the error bits (or the loss)."""
        return [
            f"{self._who(i)} fault: {fault}"
            for i in range(len(self.rig.joints))
            if (fault := self._fault(i)) is not None
        ]
