"""One emulated ODrive axis in torque control: pure logic, no bus, no clock.

The axis owns its state machine, controller mode, torque setpoint, errors and watchdog; every
time it needs is passed in [s]. :mod:`drivers.odrive.emulated` routes frames to it and sends
what it answers; the plant emulator applies :attr:`EmulatedAxis.torque_nm` to the arm.

State machine (the part of ODrive's a torque-controlled, calibrated axis uses), as a table of
(current state, requested state) → new state (:data:`TRANSITIONS`); any other request is
refused (counted, ``procedure_result`` INVALID_STATE, the state stays)::

    IDLE --Set_Axis_State CLOSED_LOOP_CONTROL--> CLOSED_LOOP_CONTROL --IDLE--> IDLE
    CLOSED_LOOP_CONTROL --error (watchdog, Estop, own protection)--> IDLE

* An error sets its bit in ``active_errors`` and, if the axis was armed, in ``disarm_reason``;
  the axis goes IDLE (zero torque) with ``procedure_result`` DISARMED. The Heartbeat's
  Axis_Error is ``active_errors | disarm_reason``.
* A request for CLOSED_LOOP_CONTROL while Axis_Error ≠ 0 is refused (DISARMED): leaving an
  error takes Clear_Errors, which clears both words and leaves the axis IDLE (ODrive 0.6:
  Clear_Errors does not re-arm an axis an error disarmed).
* Entering CLOSED_LOOP_CONTROL zeroes the torque setpoint and starts the watchdog then.
* Torque is applied only in CLOSED_LOOP_CONTROL with control mode TORQUE_CONTROL and input mode
  PASSTHROUGH (what :class:`drivers.odrive.bus.OdriveBus` configures); other modes are not
  emulated and give zero torque (setpoints meanwhile are counted as ignored). The setpoint is
  motor-side [N·m], clipped at ±``current_limit_a · torque_constant_nm_per_a``, and applied at
  once: there is no SYNC.

Watchdog (``axis.config.watchdog_timeout``, the rig's ``watchdog_s``): fed by every valid
Set_Input_Torque addressed to the axis (ODrive 0.6 feeds it with setpoints: the safety chain
reaches up to the application that computes them; 0.5's open firmware fed it on *any* frame
addressed to the axis, so there a poll alone kept it armed). Checked only while armed; on
expiry the axis disarms with WATCHDOG_TIMER_EXPIRED. As hil-drive's emulated drive, it runs on
the wall clock (against ``wall_watchdog_s``) and, in lockstep, on plant time too.

Encoder: the estimates are the plant's latched joint angle as the motor encoder counts it
(floor to whole counts, noise added first, from ``home_count``; no wrap: ODrive's
``pos_estimate`` is continuous turns), in motor turns, and the motor velocity in turns/s,
both float32 on the wire. A frozen encoder repeats its first reading (velocity 0: the
estimator sees no motion); a shifted one adds counts.
"""

from __future__ import annotations

import math
from typing import Any

from drivers.encoder_faults import EncoderFaults
from drivers.odrive import codec
from drivers.odrive.codec import AxisError, AxisState, ControlMode, FrameError, InputMode, ProcedureResult, Version
from drivers.rig import JointDrive

#: Slack on watchdog comparisons [s] (virtual plant time is a multiple of the period).
WATCHDOG_SLACK_S = 1e-9

_IDLE = AxisState.IDLE
_CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL

#: Set_Axis_State requests the axis accepts: (current, requested) → new state.
TRANSITIONS: dict[tuple[AxisState, AxisState], AxisState] = {
    (_IDLE, _IDLE): _IDLE,
    (_IDLE, _CLOSED_LOOP): _CLOSED_LOOP,
    (_CLOSED_LOOP, _CLOSED_LOOP): _CLOSED_LOOP,
    (_CLOSED_LOOP, _IDLE): _IDLE,
}

_TWO_PI = 2.0 * math.pi


class EmulatedAxis:
    """One axis: state machine, torque setpoint, errors, watchdog, estimates.

    Parameters
    ----------
    joint
        The joint's drive and scaling.
    version
        What its Get_Version answers.
    watchdog_s
        ``axis.config.watchdog_timeout`` [s].
    wall_watchdog_s
        The same limit on the wall clock where it differs (lockstep); default ``watchdog_s``.

    Attributes
    ----------
    state, control_mode, input_mode, procedure_result
        ODrive's ``current_state``, controller modes and ``procedure_result``.
    active_errors, disarm_reason
        :class:`~drivers.odrive.codec.AxisError` bits.
    input_torque_nm
        The motor-side torque setpoint [N·m], clipped at the axis's limit.
    rejected
        Bad frames addressed to this axis per kind.
    refused_requests
        Set_Axis_State requests refused.
    ignored_setpoints
        Set_Input_Torque received while not applying torque (idle, or another mode).
    encoder_faults
        The stuck or slipped sensor the fault schedule injects: a frozen axis reports the
        position of its first frozen reading, at rest; a shift adds to every count.
    """

    def __init__(
        self, joint: JointDrive, version: Version, watchdog_s: float, wall_watchdog_s: float | None = None
    ) -> None:
        if not watchdog_s > 0.0:
            raise ValueError(f"watchdog_s must be positive, got {watchdog_s}")
        self.joint = joint
        self.version = version
        self.watchdog_s = watchdog_s
        self.wall_watchdog_s = watchdog_s if wall_watchdog_s is None else wall_watchdog_s
        self.state = _IDLE
        self.control_mode = ControlMode.POSITION_CONTROL  # ODrive's default
        self.input_mode = InputMode.PASSTHROUGH
        self.procedure_result = ProcedureResult.SUCCESS
        self.active_errors = 0
        self.disarm_reason = 0
        self.input_torque_nm = 0.0
        self.rejected: dict[str, int] = dict.fromkeys(("dlc", "value", "unsupported"), 0)
        self.refused_requests = 0
        self.ignored_setpoints = 0
        self._limit_nm = joint.current_limit_a * joint.torque_constant_nm_per_a
        self._to_joint = joint.direction * joint.gear_ratio  # joint torque per motor torque
        self._torque_nm = 0.0
        self._torque_mode = False
        self._fed_s = 0.0
        self._fed_plant_s = 0.0
        self._cpr = joint.counts_per_motor_rev
        self.encoder_faults: EncoderFaults[tuple[float, float]] = EncoderFaults(f"ODrive node {joint.node_id}")

    # -- what the plant and the fault schedule read ------------------------------------------

    @property
    def enabled(self) -> bool:
        """Armed: CLOSED_LOOP_CONTROL."""
        return self.state is _CLOSED_LOOP

    @property
    def in_fault(self) -> bool:
        """Axis_Error ≠ 0 (needs Clear_Errors)."""
        return (self.active_errors | self.disarm_reason) != 0

    @property
    def watchdog_tripped(self) -> bool:
        """Whether its axis watchdog disarmed it (WATCHDOG_TIMER_EXPIRED in Axis_Error)."""
        return bool(self.axis_error & AxisError.WATCHDOG_TIMER_EXPIRED)

    @property
    def axis_error(self) -> int:
        """The Heartbeat's Axis_Error: ``active_errors | disarm_reason``."""
        return self.active_errors | self.disarm_reason

    @property
    def torque_nm(self) -> float:
        """The joint torque the axis applies [N·m]: direction · gear · motor torque; 0 unless
        armed in torque control."""
        return self._torque_nm

    @property
    def watchdog_deadline_s(self) -> float | None:
        """When the watchdog trips without a setpoint, on the wall clock [s]; None unless armed."""
        return self._fed_s + self.wall_watchdog_s if self.state is _CLOSED_LOOP else None

    # -- transitions ----------------------------------------------------------------------

    def _apply(self) -> None:
        armed = self.state is _CLOSED_LOOP and self._torque_mode
        self._torque_nm = self._to_joint * self.input_torque_nm if armed else 0.0

    def error(self, bit: AxisError) -> bool:
        """An error: its bit set, the axis disarmed (IDLE, zero torque) if it was armed.

        Returns
        -------
        bool
            Whether anything changed (False when the bit was already set on an idle axis).
        """
        bits = int(bit)
        armed = self.state is _CLOSED_LOOP
        if not armed and self.active_errors & bits:
            return False
        self.active_errors |= bits
        if armed:
            self.disarm_reason |= bits
            self.procedure_result = ProcedureResult.DISARMED
        self.state = _IDLE
        self.input_torque_nm = 0.0
        self._apply()
        return True

    def request_state(self, requested: AxisState, now_s: float, plant_s: float = 0.0) -> bool:
        """Set_Axis_State: go to ``requested`` if :data:`TRANSITIONS` allows it.

        Parameters
        ----------
        requested
            The requested state.
        now_s, plant_s
            Wall (monotonic) and plant time of the request [s]; arming starts the watchdog here.

        Returns
        -------
        bool
            Whether the state changed.
        """
        new = TRANSITIONS.get((self.state, requested))
        if new is _CLOSED_LOOP and self.axis_error:
            new = None  # an error disarmed it: Clear_Errors first
            self.procedure_result = ProcedureResult.DISARMED
        elif new is None:
            self.procedure_result = ProcedureResult.INVALID_STATE
        if new is None:
            self.refused_requests += 1
            return False
        if new is self.state:
            return False
        self.state = new
        self.input_torque_nm = 0.0
        if new is _CLOSED_LOOP:
            self.procedure_result = ProcedureResult.SUCCESS
            self._fed_s, self._fed_plant_s = now_s, plant_s
        self._apply()
        return True

    def clear_errors(self) -> bool:
        """Clear_Errors: both error words and the procedure result; the state stays. Returns
        whether anything was set."""
        had = self.axis_error != 0
        self.active_errors = self.disarm_reason = 0
        self.procedure_result = ProcedureResult.SUCCESS
        return had

    def check_watchdog(self, now_s: float, plant_s: float | None = None) -> bool:
        """Trip the watchdog if no setpoint came for ``watchdog_s`` (wall clock against
        ``wall_watchdog_s``; plant time, when given, against ``watchdog_s``).

        Returns
        -------
        bool
            Whether it tripped now (WATCHDOG_TIMER_EXPIRED, the axis IDLE).
        """
        if self.state is not _CLOSED_LOOP:
            return False
        if now_s - self._fed_s >= self.wall_watchdog_s - WATCHDOG_SLACK_S or (
            plant_s is not None and plant_s - self._fed_plant_s >= self.watchdog_s - WATCHDOG_SLACK_S
        ):
            return self.error(AxisError.WATCHDOG_TIMER_EXPIRED)
        return False

    def trip_internal(self) -> bool:
        """The axis's own protection (its gate driver): DRV_FAULT. Returns whether it changed."""
        return self.error(AxisError.DRV_FAULT)

    # -- frames in ------------------------------------------------------------------------

    def on_set_axis_state(self, data: bytes | bytearray, now_s: float, plant_s: float = 0.0) -> bool:
        """A Set_Axis_State payload; returns whether the state changed (bad frames counted)."""
        try:
            requested = codec.decode_set_axis_state(data)
        except FrameError as error:
            self.rejected[error.kind] += 1
            return False
        return self.request_state(requested, now_s, plant_s)

    def on_set_controller_mode(self, data: bytes | bytearray) -> None:
        """A Set_Controller_Mode payload (bad frames counted)."""
        try:
            self.control_mode, self.input_mode = codec.decode_set_controller_mode(data)
        except FrameError as error:
            self.rejected[error.kind] += 1
            return
        self._torque_mode = self.control_mode is ControlMode.TORQUE_CONTROL and self.input_mode is InputMode.PASSTHROUGH
        self._apply()

    def on_set_input_torque(self, data: bytes | bytearray, now_s: float, plant_s: float = 0.0) -> bool:
        """A Set_Input_Torque payload: a valid one feeds the watchdog and, when armed in torque
        control, sets the torque at once (clipped at the axis's limit).

        Parameters
        ----------
        data
            The payload.
        now_s, plant_s
            Wall and plant time of its arrival [s] (lockstep: the previous request's plant
            time, so the setpoint holds from there).

        Returns
        -------
        bool
            Whether the frame was valid.
        """
        try:
            torque = codec.decode_set_input_torque(data)
        except FrameError as error:
            self.rejected[error.kind] += 1
            return False
        self._fed_s, self._fed_plant_s = now_s, plant_s
        if self.state is not _CLOSED_LOOP or not self._torque_mode:
            self.ignored_setpoints += 1
            return True
        limit = self._limit_nm
        self.input_torque_nm = limit if torque > limit else -limit if torque < -limit else torque
        self._torque_nm = self._to_joint * self.input_torque_nm
        return True

    def on_clear_errors(self, data: bytes | bytearray) -> bool:
        """A Clear_Errors payload; returns whether errors were cleared (bad frames counted)."""
        try:
            codec.decode_clear_errors(data)
        except FrameError as error:
            self.rejected[error.kind] += 1
            return False
        return self.clear_errors()

    # -- answers --------------------------------------------------------------------------

    def estimates(self, q_rad: float, dq_rad_s: float, noise_counts: float = 0.0) -> tuple[float, float]:
        """(position [motor turns], velocity [motor turns/s]) the axis reports at joint angle
        ``q_rad`` and velocity ``dq_rad_s``, with ``noise_counts`` of sensor noise."""
        joint = self.joint
        count = (
            math.floor(joint.counts_from_home(q_rad) + noise_counts)
            + joint.home_count
            + self.encoder_faults.offset_counts
        )
        reading = (count / self._cpr, joint.motor_velocity_rad_s(dq_rad_s) / _TWO_PI)
        if self.encoder_faults.freezes:  # stuck at the position of the first frozen reading, at rest
            return self.encoder_faults.hold((reading[0], 0.0))
        return reading

    def heartbeat_payload(self) -> bytes:
        """The Heartbeat now."""
        return codec.encode_heartbeat(self.axis_error, self.state, self.procedure_result, True)

    def error_payload(self) -> bytes:
        """The Get_Error answer now."""
        return codec.encode_error(self.active_errors, self.disarm_reason)

    def summary(self) -> dict[str, Any]:
        """The axis as plain data (JSON-ready)."""
        return {
            "joint": self.joint.name,
            "node": self.joint.node_id,
            "state": self.state.name.lower(),
            "fault": codec.error_names(self.axis_error).lower(),
            "active_errors": codec.error_names(self.active_errors),
            "disarm_reason": codec.error_names(self.disarm_reason),
            "procedure_result": self.procedure_result.name.lower(),
            "control_mode": self.control_mode.name.lower(),
            "input_mode": self.input_mode.name.lower(),
            "torque_nm": self._torque_nm,
            "current_a": self.input_torque_nm / self.joint.torque_constant_nm_per_a,
            "rejected_frames": dict(self.rejected),
            "refused_commands": self.refused_requests,
            "ignored_setpoints": self.ignored_setpoints,
        }
