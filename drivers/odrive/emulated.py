"""The emulated side of the ODrive protocol: one CANSimple axis per joint on the emulator's bus.

:class:`EmulatedOdriveAxes` routes frames to each :class:`~drivers.odrive.axis.EmulatedAxis`
(state machine, watchdog, torque), answers the remote frames (RTR) of Get_Encoder_Estimates,
Get_Version and Get_Error, and sends each axis's Heartbeat every ``heartbeat_period_s``. The
plant emulator (:class:`drivers.interface.PlantPort`) owns the arm and the clocks.

Sampling
--------
There is no SYNC. The controller requests every axis's estimates by an RTR of
Get_Encoder_Estimates, in joint order, once per cycle. The plant is sampled once per cycle,
at the RTR of the rig's *first* axis (``plant.sample``: in lockstep the plant advances one
period there, after the first request); every axis answers from that latch. Why the first:
it is the cycle's first frame, so (as with a SYNC) every joint's sample is of one instant and
the torques of the previous cycle (sent before it) held over the whole period; the others'
RTRs follow it within a frame time. The latch happens even when the first axis is silent (the
RTR is on the bus; only the dead axis does not answer). A request of another axis before any
first-axis RTR samples then.

Realtime with ``estimates = "cyclic"``: the axes send Get_Encoder_Estimates every
``encoder_period_s`` on their own (``encoder_msg_rate_ms``), sampled then, and RTRs are still
answered from the latest latch.

Timing of frames
----------------
Realtime: ``plant.arrive(msg, now_s)`` before a frame acts (the plant is integrated to its
arrival, so a setpoint takes effect when it reached the bus). Lockstep: a setpoint received
between two requests takes effect at once in virtual time, i.e. holds from the previous
request's plant time (the one it was computed from), exactly as hil-drive's emulator does; the
watchdog's wall clock is checked before every frame to an axis, plant time at every sample by
the plant emulator.

Heartbeats are periodic only (the first at the first :meth:`housekeeping`), as ODrive sends
them: a state change shows in the next one, at most ``heartbeat_period_s`` later.

Bad traffic is counted, never acted on: per axis by kind (length, value, commands this
emulation does not implement), and for the bus (ids of no axis of the rig, extended ids,
error frames, remote frames of commands that are not requests, axis-to-host frames under a
rig axis's id from some other device).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import can

from drivers.interface import EmulatedDrives, PlantPort
from drivers.odrive import codec
from drivers.odrive.axis import EmulatedAxis
from drivers.odrive.codec import AxisError, CmdId, Version
from drivers.odrive.settings import check_rig
from drivers.rig import Rig

#: The hardware version an axis reports when its rig names none (ODrive Pro, 4.4.58).
DEFAULT_HW_VERSION = (4, 4, 58)

_GET_ESTIMATES = int(CmdId.GET_ENCODER_ESTIMATES)
_SET_TORQUE = int(CmdId.SET_INPUT_TORQUE)
_SET_STATE = int(CmdId.SET_AXIS_STATE)
_SET_MODE = int(CmdId.SET_CONTROLLER_MODE)
_CLEAR = int(CmdId.CLEAR_ERRORS)
_ESTOP = int(CmdId.ESTOP)
_GET_VERSION = int(CmdId.GET_VERSION)
_GET_ERROR = int(CmdId.GET_ERROR)
#: Frames only an axis sends: seen under a rig axis's id, some other device sent them.
_AXIS_TO_HOST = frozenset(
    int(c)
    for c in (
        CmdId.HEARTBEAT,
        CmdId.GET_VERSION,
        CmdId.GET_ERROR,
        CmdId.GET_ENCODER_ESTIMATES,
        CmdId.GET_IQ,
        CmdId.GET_TORQUES,
        CmdId.GET_TEMPERATURE,
        CmdId.GET_BUS_VOLTAGE_CURRENT,
        CmdId.GET_POWERS,
        CmdId.TX_SDO,
    )
)


class EmulatedOdriveAxes(EmulatedDrives):
    """The rig's ODrive axes on the emulator's bus (see the module docstring).

    Parameters
    ----------
    rig, plant, send, wall_watchdog_s
        As :class:`drivers.interface.EmulatedDrives`.

    Attributes
    ----------
    drives
        Per joint, its :class:`~drivers.odrive.axis.EmulatedAxis`.

    Raises
    ------
    hil_common.config.ConfigError
        A node id outside ODrive's 0..63.
    """

    def __init__(
        self, rig: Rig, plant: PlantPort, send: Callable[[can.Message], None], wall_watchdog_s: float | None = None
    ) -> None:
        super().__init__(rig, plant, send, wall_watchdog_s)
        settings = self.settings = check_rig(rig)
        fw = settings.fw_version
        axes = []
        for index, joint in enumerate(rig.joints):
            own = settings.joints[index].hw_version if index < len(settings.joints) else None
            hw = own or DEFAULT_HW_VERSION
            version = Version(settings.protocol_version, hw[0], hw[1], hw[2], fw[0], fw[1], fw[2], 0)
            axes.append(EmulatedAxis(joint, version, rig.watchdog_s, wall_watchdog_s))
        self.drives: tuple[EmulatedAxis, ...] = tuple(axes)
        self._routes: dict[int, tuple[int, int]] = {}
        for index, joint in enumerate(rig.joints):
            for cmd in CmdId:
                self._routes[codec.arbitration_id(joint.node_id, cmd)] = (int(cmd), index)
        self._ids = [[codec.arbitration_id(j.node_id, cmd) for cmd in range(32)] for j in rig.joints]
        self._latch: tuple[Sequence[float], Sequence[float], Sequence[float]] | None = None
        self._cyclic = settings.estimates == "cyclic" and not plant.lockstep
        self._heartbeat_period_s = settings.heartbeat_period_s
        self._encoder_period_s = settings.encoder_period_s
        self._next_heartbeat_s = float("-inf")  # the first heartbeats at the first housekeeping
        self._next_estimates_s = float("-inf") if self._cyclic else float("inf")
        self.bus_rejected = dict.fromkeys(("unknown-id", "error-frame", "remote", "foreign"), 0)
        #: Cycles sampled (first-axis RTRs, or cyclic sends).
        self.samples = 0

    # -- frames in --------------------------------------------------------------------------

    def handle(self, msg: can.Message, now_s: float) -> None:
        """Act on one received frame (see the module docstring); bad frames are only counted."""
        if msg.is_error_frame:
            self.bus_rejected["error-frame"] += 1
            return
        route = None if msg.is_extended_id else self._routes.get(msg.arbitration_id)
        if route is None:
            self.bus_rejected["unknown-id"] += 1
            return
        cmd, index = route
        plant = self.plant
        lockstep = plant.lockstep
        if not lockstep:
            now_s = plant.arrive(msg, now_s)
        if msg.is_remote_frame:
            self._request(cmd, index, now_s)
            return
        if cmd in _AXIS_TO_HOST:
            self.bus_rejected["foreign"] += 1
            return
        if self.silent[index]:  # a dead transceiver: the axis never sees it
            self.lost_frames[index] += 1
            return
        axis = self.drives[index]
        if lockstep and axis.check_watchdog(now_s):  # a setpoint after the deadline is too late
            plant.state_changed(index, now_s)
        plant_s = plant.plant_time_s
        if cmd == _SET_TORQUE:
            axis.on_set_input_torque(msg.data, now_s, plant_s)
        elif cmd == _SET_STATE:
            if axis.on_set_axis_state(msg.data, now_s, plant_s):
                plant.state_changed(index, now_s)
        elif cmd == _SET_MODE:
            axis.on_set_controller_mode(msg.data)
        elif cmd == _CLEAR:
            if axis.on_clear_errors(msg.data):
                plant.state_changed(index, now_s)
        elif cmd == _ESTOP:  # no data, and no check possible: any frame under this id stops the axis
            if axis.error(AxisError.ESTOP_REQUESTED):
                plant.state_changed(index, now_s)
        else:
            axis.rejected["unsupported"] += 1

    def _request(self, cmd: int, index: int, now_s: float) -> None:
        """An RTR: Get_Encoder_Estimates (the first axis's samples the plant), Get_Version, Get_Error."""
        if cmd == _GET_ESTIMATES:
            if index == 0 or self._latch is None:
                self._sample(now_s)
            if self.silent[index]:
                self.lost_frames[index] += 1
                return
            self._send_estimates(index)
            return
        if cmd != _GET_VERSION and cmd != _GET_ERROR:
            self.bus_rejected["remote"] += 1
            return
        if self.silent[index]:
            self.lost_frames[index] += 1
            return
        axis = self.drives[index]
        data = codec.encode_version(axis.version) if cmd == _GET_VERSION else axis.error_payload()
        self.send(can.Message(arbitration_id=self._ids[index][cmd], is_extended_id=False, data=data))

    def _sample(self, now_s: float) -> None:
        self._latch = self.plant.sample(now_s)
        self.samples += 1

    def _send_estimates(self, index: int) -> None:
        latch = self._latch
        assert latch is not None
        q, dq, noise = latch
        pos, vel = self.drives[index].estimates(q[index], dq[index], noise[index])
        self.send(
            can.Message(
                arbitration_id=self._ids[index][_GET_ESTIMATES],
                is_extended_id=False,
                data=codec.encode_encoder_estimates(pos, vel),
            )
        )

    def announce(self, index: int, now_s: float) -> None:
        """Axis ``index`` changed state out of turn (its watchdog, on the plant emulator's
        realtime catch-up; a fault event): ODrive sends nothing then (the next Heartbeat shows
        it), but the plant emulator notes a fault entered, as the lockstep path does."""
        self.plant.state_changed(index, now_s)

    # -- periodic frames --------------------------------------------------------------------

    def housekeeping(self, now_s: float) -> None:
        """Heartbeats (and cyclic estimates) due by ``now_s`` [s]."""
        if now_s >= self._next_heartbeat_s:
            for index, axis in enumerate(self.drives):
                if not self.silent[index]:
                    self.send(
                        can.Message(
                            arbitration_id=self._ids[index][1], is_extended_id=False, data=axis.heartbeat_payload()
                        )
                    )
            following = self._next_heartbeat_s + self._heartbeat_period_s
            # a stall (or the first send) restarts the schedule from now
            self._next_heartbeat_s = following if following > now_s else now_s + self._heartbeat_period_s
        if now_s >= self._next_estimates_s:
            self._sample(now_s)
            for index in range(len(self.drives)):
                if not self.silent[index]:
                    self._send_estimates(index)
            following = self._next_estimates_s + self._encoder_period_s
            self._next_estimates_s = following if following > now_s else now_s + self._encoder_period_s

    def next_due_s(self) -> float:
        """The next heartbeat (or cyclic estimates) [s]."""
        return min(self._next_heartbeat_s, self._next_estimates_s)

    def summary(self) -> dict[str, Any]:
        """Every axis's summary, the bus's rejected frames and frames lost to silence."""
        return {
            "axes": [axis.summary() for axis in self.drives],
            "bus_rejected_frames": dict(self.bus_rejected),
            "lost_frames": list(self.lost_frames),
            "samples": self.samples,
        }
