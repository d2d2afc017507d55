"""hil-drive behind the drive seam: :class:`HilDriveBus`, the :class:`drivers.interface.DriveBus`
of the reference protocol (``drivers/hil_drive.dbc``).

It wraps :class:`drivers.client.DriveClient` (the frames, their checks and counters) and adds
what the loop used to do itself: unwrapping the 24-bit counts from each joint's home count and
scaling them to radians, scaling joint torques to motor currents. The arithmetic is the loop's,
operation for operation, so that a lockstep run gives the same numbers to the last digit.

Per cycle: one SYNC, then one ENCODER per joint (and a VELOCITY where the rig's
``velocity_source`` is ``drive``) carrying the SYNC's counter; then one CURRENT_CMD per joint
with its alive counter. Each drive's own watchdog faults it after ``watchdog_s`` without a valid
CURRENT_CMD; STATUS every ``status_period_s`` and on every change.
"""

from __future__ import annotations

import time
from typing import Any, Callable, ClassVar, Sequence

import can

from drivers.busload import hil_drive_frame_rates
from drivers.client import CONTROLLER_FILTERS, DriveClient
from drivers.interface import DriveBus, DriveStatus, FrameRate, JointReading
from drivers.protocol import ControlCommand, DriveState, count_step
from drivers.rig import Rig


class HilDriveBus(DriveBus):
    """The rig's hil-drive drives on one bus.

    Parameters
    ----------
    bus, rig, clock
        As :class:`drivers.interface.DriveBus`.
    client
        The frame-level client to use (default: a new one on ``bus``).
    """

    protocol: ClassVar[str] = "hil-drive"
    sample_name: ClassVar[str] = "ENCODER frames"

    def __init__(
        self, bus: can.BusABC, rig: Rig, clock: Callable[[], float] = time.monotonic, client: DriveClient | None = None
    ) -> None:
        super().__init__(bus, rig, clock)
        self.client = client or DriveClient(bus, rig, clock)
        self.health = self.client.health
        joints = rig.joints
        self.reading = JointReading.empty(len(joints), self.client.velocity_from_drive)
        # unwrapped counts relative to each joint's home count, and the last raw count
        self._from_home = [0] * len(joints)
        self._raw = [j.home_count for j in joints]
        self._unwrapped = False  # the first count is taken relative to home, later ones as steps
        self._last_fresh_s = [float("-inf")] * len(joints)

    @classmethod
    def frame_rates(cls, rig: Rig) -> list[FrameRate]:
        """SYNC and CURRENT_CMD per period, ENCODER (VELOCITY) per SYNC, STATUS periodic."""
        return hil_drive_frame_rates(rig)

    @classmethod
    def receive_filters(cls, rig: Rig) -> list[dict[str, Any]] | None:
        """ENCODER, VELOCITY and STATUS of any node (foreign nodes are noticed)."""
        return list(CONTROLLER_FILTERS)

    @property
    def velocity_from_drive(self) -> bool:
        """The rig's ``velocity_source`` is ``drive``: VELOCITY frames per SYNC."""
        return self.client.velocity_from_drive

    @property
    def fault_reported(self) -> bool:  # type: ignore[override]
        """A drive reported a fault (STATUS or the ENCODER status bits)."""
        return self.client.fault_reported

    # -- lifecycle -----------------------------------------------------------------------

    def configure(self, timeout_s: float) -> None:
        """Wait for every drive's STATUS and check its configuration CRC and state.

        Raises
        ------
        DriveError, RigMismatchError
            A drive did not answer, reports another configuration, or is in fault.
        """
        self.client.wait_for_status(timeout_s)
        self.client.check_configuration()

    def enable(self, timeout_s: float) -> None:
        """ENABLE every drive and wait for STATUS to say enabled."""
        self.client.command_all(ControlCommand.ENABLE)
        self.client.wait_for_status(timeout_s, lambda status: status.state == DriveState.ENABLED)

    def zero(self) -> None:
        """Zero current on every drive."""
        self.client.send_currents((0.0,) * len(self.rig.joints))

    def disable(self, confirm_s: float) -> None:
        """Zero current, DISABLE, wait for STATUS to say so. A drive that confirms may still
        report its old state in a STATUS already queued: only a state other than ENABLED counts."""
        self.zero()
        self.client.command_all(ControlCommand.DISABLE)
        if confirm_s > 0:
            self.client.wait_for_status(confirm_s, lambda status: status.state != DriveState.ENABLED)

    def clear_fault(self, timeout_s: float) -> None:
        """CLEAR_FAULT to every drive; wait for STATUS frames sent after it out of fault."""
        self.client.forget_statuses()  # only a STATUS sent after the clear-fault counts
        self.client.command_all(ControlCommand.CLEAR_FAULT)
        self.client.wait_for_status(timeout_s, lambda status: status.state != DriveState.FAULT)
        self.health.bus_off = False  # the operator saw it; a bus still off faults again at once

    # -- the cycle -----------------------------------------------------------------------

    def read(self, deadline_s: float) -> JointReading:
        """SYNC, then the ENCODER (and VELOCITY) frames answering it until ``deadline_s``
        (monotonic [s]). A joint's first count is taken relative to its home count (within
        ±2**23 counts), every later one as the shortest step from the one before."""
        client, reading, joints = self.client, self.reading, self.rig.joints
        client.send_sync()
        reading.sampled_ns = sampled_ns = time.monotonic_ns()
        client.collect_encoders(deadline_s)
        received, counts = client.received, client.counts
        from_home, raw, position, fresh = self._from_home, self._raw, reading.position_rad, reading.fresh
        now_s = sampled_ns / 1e9
        first = not self._unwrapped
        for j in range(len(joints)):
            if received[j]:
                count = counts[j]
                if first:
                    from_home[j] = count_step(joints[j].home_count, count)
                else:
                    from_home[j] += count_step(raw[j], count)
                raw[j] = count
                position[j] = joints[j].joint_rad(from_home[j])
                fresh[j] = True
                self._last_fresh_s[j] = now_s
                reading.age_s[j] = 0.0
            else:
                fresh[j] = False
                reading.age_s[j] = now_s - self._last_fresh_s[j]
        if first and all(received):
            self._unwrapped = True
        velocity = reading.velocity_rad_s
        if velocity is not None:
            motor = client.velocities
            for j in range(len(joints)):
                if received[j]:
                    velocity[j] = joints[j].joint_velocity_rad_s(motor[j])
        return reading

    def write(self, torques_nm: Sequence[float]) -> tuple[float, ...]:
        """One CURRENT_CMD per joint: current = direction · τ / (kt · gear), clipped at the
        drive's current limit (the loop saturates the torque first)."""
        currents = tuple([joint.current_a(tau) for joint, tau in zip(self.rig.joints, torques_nm)])
        self.client.send_currents(currents)
        return currents

    # -- between runs and for status -----------------------------------------------------

    def idle(self, duration_s: float) -> None:
        """Take every frame for ``duration_s`` [s] (STATUS stays fresh)."""
        self.client.drain(duration_s)

    def discard_pending(self, max_frames: int = 4096) -> int:
        """Take the frames already received, without waiting."""
        return self.client.discard_pending(max_frames)

    def forget_statuses(self) -> None:
        """Wait for fresh STATUS frames from here on."""
        self.client.forget_statuses()

    def drive_status(self) -> list[DriveStatus]:
        """Every drive's latest STATUS."""
        statuses = []
        for joint, frame in zip(self.rig.joints, self.client.statuses):
            if frame is None:
                statuses.append(DriveStatus(joint.node_id, joint.name, False, "unknown", False, False, "unknown"))
            else:
                statuses.append(
                    DriveStatus(
                        joint.node_id,
                        joint.name,
                        True,
                        frame.state.name.lower(),
                        frame.state == DriveState.ENABLED,
                        frame.state == DriveState.FAULT,
                        frame.fault.name.lower(),
                        int(frame.fault),
                        frame.current_a,
                    )
                )
        return statuses

    def drive_faults(self) -> list[str]:
        """One line per drive that reports a fault (in STATUS or the ENCODER status bits)."""
        return self.client.drive_faults()
