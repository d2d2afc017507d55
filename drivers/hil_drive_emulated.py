"""hil-drive's emulated drives (:class:`drivers.interface.EmulatedDrives`): the frames of
``drivers/hil_drive.dbc`` in and out of one :class:`drivers.hil_drive_device.EmulatedDrive` per joint.

SYNC (0x080)
    A valid SYNC whose counter differs from the last one's is a sample request: the plant
    emulator advances (lockstep) and latches (:meth:`drivers.interface.PlantPort.sample`), and
    every drive that is not silent answers with ENCODER (0x180 + node) carrying the SYNC's
    counter, and VELOCITY (0x380 + node) where the rig's ``velocity_source`` is ``drive``. A
    SYNC repeating the counter of the one before is ignored and counted: in lockstep it would
    advance the plant a second period, and a drive would answer twice.
CURRENT_CMD (0x200 + node), DRIVE_CONTROL (0x300 + node)
    Passed to the node's drive. Lockstep: a command after the watchdog's wall-clock deadline is
    too late (the drive trips first). A command takes effect at once: in lockstep at the plant
    time of the previous SYNC, so the command computed from SYNC k's encoders holds over
    [t_k, t_k + T], exactly as in ``hil.sim.simulate``.
STATUS (0x280 + node)
    At the first housekeeping, every ``rig.status_period_s`` of the monotonic clock, and at once
    on every change of state or fault and on every refused enable.

Bad traffic is counted, never acted on: per drive by kind (the drive's own counters), and for
the bus (:attr:`bus_rejected`: unknown ids, including frames of nodes not in the rig and
ENCODER/STATUS frames of another node with a rig node's id; error frames; remote frames; SYNCs
of bad length or repeated).
"""

from __future__ import annotations

from typing import Callable

import can

from drivers.hil_drive_device import EmulatedDrive
from drivers.interface import EmulatedDrives, PlantPort
from drivers.protocol import (
    FRAME_ERROR_KINDS,
    VELOCITY_RAD_S_PER_BIT,
    VELOCITY_RAW_MAX,
    FrameError,
    FunctionCode,
    decode_sync,
    frame_id,
)
from drivers.rig import Rig

# Route codes of the frame table (id → (code, drive index)).
_SYNC, _CURRENT_CMD, _DRIVE_CONTROL = 0, 1, 2

#: The largest motor velocity a VELOCITY frame carries [rad/s].
VELOCITY_LIMIT_RAD_S = VELOCITY_RAW_MAX * VELOCITY_RAD_S_PER_BIT


class HilDriveDrives(EmulatedDrives):
    """One :class:`~drivers.hil_drive_device.EmulatedDrive` per joint of the rig, on hil-drive frames.

    Parameters
    ----------
    rig, plant, send, wall_watchdog_s
        As :class:`drivers.interface.EmulatedDrives`.
    """

    def __init__(
        self, rig: Rig, plant: PlantPort, send: Callable[[can.Message], None], wall_watchdog_s: float | None = None
    ) -> None:
        super().__init__(rig, plant, send, wall_watchdog_s)
        self.drives: tuple[EmulatedDrive, ...] = tuple(
            EmulatedDrive(joint, rig.config_crc(joint), rig.watchdog_s, wall_watchdog_s) for joint in rig.joints
        )
        self.bus_rejected = dict.fromkeys(FRAME_ERROR_KINDS, 0)
        self._routes: dict[int, tuple[int, int]] = {frame_id(FunctionCode.SYNC, 0): (_SYNC, -1)}
        for index, drive in enumerate(self.drives):
            self._routes[drive.codec.current_cmd_id] = (_CURRENT_CMD, index)
            self._routes[drive.codec.drive_control_id] = (_DRIVE_CONTROL, index)
        self._reports_velocity = rig.velocity_source == "drive"
        self._last_sync = -1  # counter of the last SYNC handled (a repeat of it is ignored)
        self._status_period_s = rig.status_period_s
        self._next_status_s = -float("inf")  # the first STATUS frames are due at once

    def handle(self, msg: can.Message, now_s: float) -> None:
        """Act on one frame; bad frames are only counted."""
        if msg.is_error_frame:
            self.bus_rejected["error-frame"] += 1
            return
        if msg.is_remote_frame:
            self.bus_rejected["remote"] += 1
            return
        route = None if msg.is_extended_id else self._routes.get(msg.arbitration_id)
        if route is None:
            self.bus_rejected["unknown-id"] += 1
            return
        code, index = route
        plant = self.plant
        lockstep = plant.lockstep
        if not lockstep:
            # A drive acts on a frame as it reaches the bus; this process may handle it later.
            now_s = plant.arrive(msg, now_s)
        if code == _SYNC:
            self._on_sync(msg.data, now_s)
            return
        drive = self.drives[index]
        if lockstep and drive.check_watchdog(now_s):  # a command after the deadline is too late
            self.announce(index, now_s)
        if self.silent[index]:  # a dead transceiver: the drive never sees it
            self.lost_frames[index] += 1
            return
        if code == _CURRENT_CMD:
            # Lockstep: plant time is the previous SYNC's, so the command holds from there.
            drive.on_current_cmd(msg.data, now_s, plant.plant_time_s)
        elif drive.on_drive_control(msg.data, now_s, plant.plant_time_s):
            self.announce(index, now_s)

    def _on_sync(self, data: bytearray, now_s: float) -> None:
        try:
            counter = decode_sync(data)
        except FrameError as error:
            self.bus_rejected[error.kind] += 1
            return
        if counter == self._last_sync:  # a duplicated SYNC: latching again would answer twice
            self.bus_rejected["repeated"] += 1
            return
        self._last_sync = counter
        q, dq, noise = self.plant.sample(now_s)
        drives, send, silent = self.drives, self.send, self.silent
        for index in range(len(drives)):
            if silent[index]:
                continue  # a dead transceiver: the SYNC never reaches the drive, nothing answers
            drive = drives[index]
            codec = drive.codec
            send(
                can.Message(
                    arbitration_id=codec.encoder_id,
                    is_extended_id=False,
                    data=drive.on_sync(q[index], counter, noise[index]),
                )
            )
            if self._reports_velocity:  # the drive's own velocity measurement, at the same instant
                # the field saturates, as a drive's measurement does (±2147 rad/s on the motor)
                motor = max(
                    -VELOCITY_LIMIT_RAD_S, min(VELOCITY_LIMIT_RAD_S, drive.joint.motor_velocity_rad_s(dq[index]))
                )
                send(
                    can.Message(
                        arbitration_id=codec.velocity_id,
                        is_extended_id=False,
                        data=codec.encode_velocity(motor, counter),
                    )
                )

    def housekeeping(self, now_s: float) -> None:
        """Every drive's periodic STATUS, when due."""
        if now_s >= self._next_status_s:
            for index in range(len(self.drives)):
                self.announce(index, now_s)
            first = self._next_status_s == -float("inf")
            self._next_status_s = (
                now_s + self._status_period_s if first else self._next_status_s + self._status_period_s
            )
            if self._next_status_s <= now_s:  # fell behind (a stall): restart the schedule
                self._next_status_s = now_s + self._status_period_s

    def next_due_s(self) -> float:
        """When the next periodic STATUS is due [s]."""
        return self._next_status_s

    def announce(self, index: int, now_s: float) -> None:
        """Drive ``index``'s STATUS (the emulator notes a fault entered since the last one)."""
        self.plant.state_changed(index, now_s)
        if self.silent[index]:
            return  # the fault is noted; the frame never leaves the dead transceiver
        drive = self.drives[index]
        self.send(can.Message(arbitration_id=drive.codec.status_id, is_extended_id=False, data=drive.status_payload()))
