"""The controller's side of the hil-drive protocol: SYNC out, ENCODER, VELOCITY (where the rig's drives
send it) and STATUS in, commands out.

:class:`DriveClient` owns nothing but a ``can.BusABC`` and the rig's node table, so the same
object talks to the plant emulator on vcan0, to python-can's virtual bus, or to the real drives.
Every frame it receives is checked (id, DLC, CRC, SYNC counter, repeats) and a bad one is
counted per kind in :attr:`DriveClient.rejected` and never acted on.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

import can

from drivers.interface import CAN_ERR_BUSOFF, BusHealth, DriveError, RigMismatchError
from drivers.protocol import (
    FRAME_ERROR_KINDS,
    SYNC_MODULUS,
    ControlCommand,
    DriveState,
    EncoderStatus,
    FrameError,
    FunctionCode,
    NodeCodec,
    StatusFrame,
    encode_sync,
    split_id,
)
from drivers.rig import Rig

__all__ = ["CAN_ERR_BUSOFF", "CONTROLLER_FILTERS", "CORRUPTION_KINDS", "DriveClient", "DriveError", "RigMismatchError"]

_FAULT_BIT = int(EncoderStatus.FAULT)

#: Rejected kinds that mean a frame was damaged on the wire (not late, repeated or foreign).
CORRUPTION_KINDS = frozenset(("crc", "dlc", "value"))

#: Kernel (or, on other interfaces, python-can) receive filters of the controller: ENCODER,
#: VELOCITY and STATUS frames of any node, so a wrong node is seen and counted, and nothing else.
CONTROLLER_FILTERS: tuple[dict[str, int], ...] = tuple(
    {"can_id": code, "can_mask": 0x780, "extended": False}
    for code in (FunctionCode.ENCODER, FunctionCode.VELOCITY, FunctionCode.STATUS)
)

#: At most this many frames are read while waiting for one cycle's ENCODER frames, so a
#: babbling node cannot hold the loop inside one cycle (the rest waits for the next cycle).
MAX_READS_PER_CYCLE = 64


class DriveClient:
    """Talk to the rig's drives over ``bus``.

    Parameters
    ----------
    bus
        Any python-can bus; its receive filters are the caller's choice (:data:`CONTROLLER_FILTERS`:
        ENCODER, VELOCITY and STATUS).
    rig
        The rig: node ids, and the configuration CRC each drive must report.
    clock
        Monotonic clock [s] (injected so tests can drive it).
    """

    def __init__(self, bus: can.BusABC, rig: Rig, clock: Callable[[], float] = time.monotonic) -> None:
        self.bus = bus
        self.rig = rig
        self.clock = clock
        self.codecs = [NodeCodec(joint.node_id) for joint in rig.joints]
        self.expected_crc = [rig.config_crc(joint) for joint in rig.joints]
        self._encoder_index = {codec.encoder_id: i for i, codec in enumerate(self.codecs)}
        self._status_index = {codec.status_id: i for i, codec in enumerate(self.codecs)}
        self._velocity_index = {codec.velocity_id: i for i, codec in enumerate(self.codecs)}
        #: Whether each drive also sends VELOCITY per SYNC (rig ``velocity_source = "drive"``).
        self.velocity_from_drive = rig.velocity_source == "drive"
        joints = len(self.codecs)
        #: Raw counts and status bits of the latest accepted ENCODER frame per joint.
        self.counts = [0] * joints
        self.encoder_status = [0] * joints
        #: Motor velocities of the latest accepted VELOCITY frame per joint [rad/s].
        self.velocities = [0.0] * joints
        #: Latest STATUS per joint (None before the first).
        self.statuses: list[StatusFrame | None] = [None] * joints
        #: What came in and went out (:class:`drivers.interface.BusHealth`); ``rejected`` per
        #: kind of :data:`drivers.protocol.FRAME_ERROR_KINDS`.
        self.health = BusHealth(rejected={kind: 0 for kind in FRAME_ERROR_KINDS})
        #: Rejected frames per kind, and the nodes seen answering that the rig does not have
        #: (the health's own dict and set).
        self.rejected = self.health.rejected
        self.foreign_nodes: set[int] = self.health.foreign_nodes
        #: Set as soon as any drive reports a fault (STATUS or ENCODER status bit): a cheap
        #: per-cycle check; :meth:`drive_faults` says which.
        self.fault_reported = False
        self._sync_counter = -1
        self._alive = [0] * joints
        self._received = [False] * joints
        self._encoder_in = [False] * joints
        self._velocity_in = [not self.velocity_from_drive] * joints
        self._sync = can.Message(arbitration_id=FunctionCode.SYNC, is_extended_id=False, dlc=1)
        self._commands = [
            can.Message(arbitration_id=codec.current_cmd_id, is_extended_id=False, dlc=4) for codec in self.codecs
        ]

    # Running totals for the supervisor and the measured bus load, kept in :attr:`health`:
    # damaged frames (:data:`CORRUPTION_KINDS`), CAN error frames, whether one said bus-off,
    # and what this client put on and took off the bus.

    @property
    def corrupted_frames(self) -> int:
        """Frames damaged on the wire so far."""
        return self.health.corrupted

    @property
    def error_frames(self) -> int:
        """CAN error frames so far."""
        return self.health.error_frames

    @property
    def bus_off(self) -> bool:
        """Whether an error frame said bus-off (cleared by whoever clears the fault)."""
        return self.health.bus_off

    @bus_off.setter
    def bus_off(self, value: bool) -> None:
        self.health.bus_off = value

    @property
    def frames_in(self) -> int:
        """Frames received."""
        return self.health.frames_in

    @property
    def data_bytes_in(self) -> int:
        """Data bytes received."""
        return self.health.data_bytes_in

    @property
    def frames_out(self) -> int:
        """Frames sent."""
        return self.health.frames_out

    @property
    def data_bytes_out(self) -> int:
        """Data bytes sent."""
        return self.health.data_bytes_out

    # -- start-up and shut-down --------------------------------------------------------

    def wait_for_status(self, timeout_s: float, ready: Callable[[StatusFrame], bool] = lambda s: True) -> None:
        """Read frames until every drive's latest STATUS satisfies ``ready``.

        Raises
        ------
        DriveError
            After ``timeout_s`` [s], naming the drives that did not answer (and nodes that did
            but are not in the rig).
        """
        deadline = self.clock() + timeout_s
        while not all(s is not None and ready(s) for s in self.statuses):
            remaining = deadline - self.clock()
            if remaining <= 0:
                raise DriveError(self._silence_report(timeout_s))
            self._handle(self.bus.recv(min(remaining, 0.05)), -1)

    def _silence_report(self, timeout_s: float) -> str:
        missing = [
            f"node {codec.node} ({joint.name})"
            for codec, joint, status in zip(self.codecs, self.rig.joints, self.statuses)
            if status is None
        ]
        where = f"{self.rig.bus.interface}:{self.rig.bus.channel}"
        if missing:
            text = f"no STATUS from drive {', '.join(missing)} within {timeout_s:g} s on {where}: is the emulator (or the drive) running?"
        else:
            states = ", ".join(f"node {c.node} {s.state.name.lower()}" for c, s in zip(self.codecs, self.statuses) if s)
            text = f"drives did not reach the requested state within {timeout_s:g} s ({states})"
        if self.foreign_nodes:
            text += f"; frames seen from nodes {sorted(self.foreign_nodes)}, which the rig does not have"
        return text

    def forget_statuses(self) -> None:
        """Drop the STATUS frames received so far, so that :meth:`wait_for_status` waits for
        fresh ones (a drive that fell off the bus must not look as it did before)."""
        self.statuses = [None] * len(self.codecs)

    def check_configuration(self) -> None:
        """Refuse a rig whose drives report another configuration, or that are in fault.

        Raises
        ------
        RigMismatchError
            A drive's configuration CRC differs from the rig file's.
        DriveError
            A drive is in fault (it needs clear-fault first).
        """
        for codec, joint, status, expected in zip(self.codecs, self.rig.joints, self.statuses, self.expected_crc):
            assert status is not None
            if status.config_crc != expected:
                raise RigMismatchError(
                    f"drive node {codec.node} ({joint.name}) reports configuration CRC 0x{status.config_crc:04X} but "
                    f"rig {self.rig.path} gives 0x{expected:04X}: node id, counts per revolution, gear ratio, torque "
                    "constant, current limit, direction, home count, period or watchdog differ"
                )
            if status.state == DriveState.FAULT:
                raise DriveError(
                    f"drive node {codec.node} ({joint.name}) is in fault ({status.fault.name.lower()}); "
                    "clear the fault before starting"
                )

    def command_all(self, command: ControlCommand) -> None:
        """Send a DRIVE_CONTROL command to every drive."""
        for codec in self.codecs:
            data = codec.encode_drive_control(command)
            self.bus.send(can.Message(arbitration_id=codec.drive_control_id, is_extended_id=False, data=data))
        self.health.frames_out += len(self.codecs)
        self.health.data_bytes_out += 2 * len(self.codecs)

    def drain(self, duration_s: float) -> None:
        """Read and take every frame for ``duration_s`` [s] (between runs: keeps STATUS fresh
        and the receive queue empty)."""
        deadline = self.clock() + duration_s
        while (remaining := deadline - self.clock()) > 0:
            self._handle(self.bus.recv(remaining), -1)

    def discard_pending(self, max_frames: int = 4096) -> int:
        """Take every frame already received, at most ``max_frames`` (a babbling node may
        never stop), without waiting; returns how many. Before a run's first SYNC: its
        answers must not queue behind what piled up since."""
        taken = 0
        while taken < max_frames and (msg := self.bus.recv(0.0)) is not None:
            self._handle(msg, -1)
            taken += 1
        return taken

    # -- the cycle ---------------------------------------------------------------------

    def send_sync(self) -> int:
        """Send SYNC with the next counter; returns the counter (modulo 256)."""
        self._sync_counter = (self._sync_counter + 1) % SYNC_MODULUS
        self._sync.data = bytearray(encode_sync(self._sync_counter))
        self.bus.send(self._sync)
        health = self.health
        health.frames_out += 1
        health.data_bytes_out += 1
        return self._sync_counter

    def collect_encoders(self, deadline_s: float) -> int:
        """Read frames until every joint's ENCODER (and VELOCITY, if the drives send it) for
        the last SYNC is in, or ``deadline_s`` (monotonic [s]) passes, or
        :data:`MAX_READS_PER_CYCLE` frames were read.

        Returns
        -------
        How many joints answered in full; :attr:`received` says which. Joints that did not
        answer keep their previous :attr:`counts` and :attr:`velocities`.
        """
        received, encoder_in, velocity_in = self._received, self._encoder_in, self._velocity_in
        expect_velocity = self.velocity_from_drive
        for i in range(len(received)):
            received[i] = encoder_in[i] = False
            velocity_in[i] = not expect_velocity
        answered = 0
        joints = len(received)
        bus, clock, counter = self.bus, self.clock, self._sync_counter
        for _ in range(MAX_READS_PER_CYCLE):
            remaining = deadline_s - clock()
            msg = bus.recv(remaining if remaining > 0 else 0.0)
            if msg is None:
                break
            if self._handle(msg, counter):
                answered += 1
                if answered == joints:
                    break
        return answered

    def _complete(self, index: int) -> bool:
        """Whether joint ``index``'s answer just became complete."""
        done = self._encoder_in[index] and self._velocity_in[index]
        self._received[index] = done
        return done

    @property
    def received(self) -> Sequence[bool]:
        """Per joint: whether its ENCODER for the last SYNC arrived."""
        return self._received

    def send_currents(self, currents_a: Sequence[float]) -> None:
        """Send one CURRENT_CMD per joint, each with the next alive counter.

        Raises
        ------
        ValueError
            When a current cannot be encoded (not finite, beyond ±32.767 A): nothing is sent
            for that joint or the ones after it.
        """
        for i, (codec, msg) in enumerate(zip(self.codecs, self._commands)):
            alive = (self._alive[i] + 1) & 0x0F
            msg.data = bytearray(codec.encode_current_cmd(currents_a[i], alive))
            self.bus.send(msg)
            self._alive[i] = alive
        health = self.health
        health.frames_out += len(self.codecs)
        health.data_bytes_out += 4 * len(self.codecs)

    def drive_faults(self) -> list[str]:
        """One line per drive that reports a fault (in STATUS or the ENCODER status bits)."""
        lines = []
        for codec, joint, status, bits in zip(self.codecs, self.rig.joints, self.statuses, self.encoder_status):
            if status is not None and status.state == DriveState.FAULT:
                lines.append(f"drive node {codec.node} ({joint.name}) fault: {status.fault.name.lower()}")
            elif bits & EncoderStatus.FAULT:
                lines.append(f"drive node {codec.node} ({joint.name}) reports a fault in its ENCODER status")
        return lines

    # -- frames in -----------------------------------------------------------------------

    def _handle(self, msg: can.Message | None, counter: int) -> bool:
        """Check and take one received frame; True when it completes a joint's answer to the
        SYNC (its ENCODER, and its VELOCITY if the drives send it)."""
        if msg is None:
            return False
        if not self.health.take(msg):  # counted; an error or remote frame goes no further
            return False
        if msg.is_extended_id:  # 29-bit 0x00000181 is not node 1's ENCODER: check before the id tables
            self.rejected["unknown-id"] += 1
            return False
        can_id = msg.arbitration_id
        index = self._encoder_index.get(can_id)
        try:
            if index is not None:
                frame = self.codecs[index].decode_encoder(msg.data)
                if frame.sync_counter != counter:
                    self.rejected["stale"] += 1
                    return False
                if self._encoder_in[index]:
                    self.rejected["repeated"] += 1
                    return False
                self.counts[index] = frame.count
                self.encoder_status[index] = frame.status
                if frame.status & _FAULT_BIT:
                    self.fault_reported = True
                self._encoder_in[index] = True
                return self._complete(index)
            index = self._velocity_index.get(can_id)
            if index is not None and self.velocity_from_drive:
                velocity = self.codecs[index].decode_velocity(msg.data)
                if velocity.sync_counter != counter:
                    self.rejected["stale"] += 1
                    return False
                if self._velocity_in[index]:
                    self.rejected["repeated"] += 1
                    return False
                self.velocities[index] = velocity.velocity_rad_s
                self._velocity_in[index] = True
                return self._complete(index)
            index = self._status_index.get(can_id)
            if index is not None:
                status = self.codecs[index].decode_status(msg.data)
                self.statuses[index] = status
                if status.state is DriveState.FAULT:
                    self.fault_reported = True
                return False
            code, node = split_id(can_id)
            if code in (FunctionCode.ENCODER, FunctionCode.STATUS):
                self.foreign_nodes.add(node)
            raise FrameError("unknown-id", f"id 0x{can_id:03X} is not a drive of this rig")
        except FrameError as error:
            self.rejected[error.kind] += 1
            if error.kind in CORRUPTION_KINDS:
                self.health.corrupted += 1
            return False
