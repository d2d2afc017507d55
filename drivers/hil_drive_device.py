"""One emulated drive of the drive protocol (``drivers/hil_drive.dbc``): pure logic, no bus, no clock.

The drive owns its state machine, its current command and its watchdog; every time it needs
is passed in [s]. The emulator service (:mod:`plant_emulator.emulator`) feeds it the payloads
of the frames addressed to its node, asks it for the payloads it answers with, and applies
:attr:`EmulatedDrive.torque_nm` to the arm.

State machine (CANopen-like, reduced to three states)::

    DISABLED --enable--> ENABLED --disable--> DISABLED
    ENABLED  --watchdog / quick-stop--> FAULT --clear-fault--> DISABLED
    DISABLED --quick-stop--> FAULT
    any      --own protection (:meth:`EmulatedDrive.trip`)--> FAULT

* Entering ENABLED zeroes the current, forgets the last alive counter (the controller may
  restart its counter) and starts the watchdog at the enable instant.
* Enable while in FAULT is refused: the state and fault code stay, the refusal is counted and
  a STATUS must follow so that the controller sees why nothing happened.
* Disable while in FAULT leaves the drive in FAULT (its power stage is already off): leaving a
  fault takes clear-fault, so a watchdog trip is only recovered by clear-fault then enable.
* A quick-stop or a protection trip while already in FAULT keeps the first fault code (the
  root cause).

A CURRENT_CMD is *valid* when its length, CRC, reserved bits and alive counter are good. Only
valid frames count as accepted commands: they update the alive counter in any state, set the
current and feed the watchdog only while ENABLED. Bad frames are counted per kind of
:data:`drivers.protocol.FRAME_ERROR_KINDS` and never acted on.

Sensor faults (injected by :mod:`plant_emulator.faults`): a stuck encoder keeps reporting the
count of its first reading after a freeze of its ``encoder_faults``
(:class:`drivers.encoder_faults.EncoderFaults`); a slipped one reports its count shifted by
their offset. Either way the ENCODER frame itself stays
valid (fresh SYNC counter, status bits, CRC): the sensor lies, the link does not.
"""

from __future__ import annotations

import math

from drivers.encoder_faults import EncoderFaults
from drivers.protocol import (
    ENCODER_MODULUS,
    FRAME_ERROR_KINDS,
    ControlCommand,
    DriveState,
    EncoderStatus,
    FaultCode,
    FrameError,
    NodeCodec,
    alive_accepted,
)
from drivers.rig import JointDrive

#: Slack on watchdog comparisons [s]: virtual plant time is a multiple of the period, and
#: 0.023 − 0.003 is 0.019999999999999997 in binary floating point.
WATCHDOG_SLACK_S = 1e-9

_ENABLED = DriveState.ENABLED
_DISABLED = DriveState.DISABLED
_FAULT = DriveState.FAULT
# Plain ints: IntFlag arithmetic costs a microsecond per SYNC.
_BIT_ENABLED = int(EncoderStatus.ENABLED)
_BIT_FAULT = int(EncoderStatus.FAULT)
_BIT_CURRENT_LIMITED = int(EncoderStatus.CURRENT_LIMITED)
_BIT_COMMAND_STALE = int(EncoderStatus.COMMAND_STALE)


class EmulatedDrive:
    """One drive: state machine, clipped current command, watchdog, encoder and STATUS payloads.

    Parameters
    ----------
    joint
        The joint's drive configuration and scaling.
    config_crc
        CRC-16 of the configuration reported in STATUS (``Rig.config_crc(joint)``).
    watchdog_s
        An ENABLED drive without a valid CURRENT_CMD this long faults [s].
    wall_watchdog_s
        The same limit on the wall clock where it differs from plant time (lockstep: a
        host stall is not the controller's silence); default ``watchdog_s``.

    Attributes
    ----------
    joint
        As given.
    codec
        The node's frame codec (ids and CRC prefixes).
    state
        Current :class:`~drivers.protocol.DriveState`.
    fault
        Current :class:`~drivers.protocol.FaultCode` (``NONE`` unless in FAULT).
    current_a
        Applied (and measured) motor current [A]; 0 unless ENABLED.
    current_limited
        Whether the last accepted command was clipped at ±``joint.current_limit_a``.
    rejected
        Rejected frames of this node per kind of ``FRAME_ERROR_KINDS``.
    refused_commands
        DRIVE_CONTROL commands the state machine refused (enable while in FAULT).
    encoder_faults
        The stuck or slipped sensor the fault schedule injects: from the next SYNC on, a
        frozen encoder repeats the count of that reading; a shift adds to every count.
    """

    def __init__(
        self, joint: JointDrive, config_crc: int, watchdog_s: float, wall_watchdog_s: float | None = None
    ) -> None:
        if not watchdog_s > 0.0:
            raise ValueError(f"watchdog_s must be positive, got {watchdog_s}")
        self.wall_watchdog_s = watchdog_s if wall_watchdog_s is None else wall_watchdog_s
        self.joint = joint
        self.codec = NodeCodec(joint.node_id)
        self.config_crc = config_crc
        self.watchdog_s = watchdog_s
        self.state = DriveState.DISABLED
        self.fault = FaultCode.NONE
        self.current_a = 0.0
        self.current_limited = False
        self.rejected: dict[str, int] = dict.fromkeys(FRAME_ERROR_KINDS, 0)
        self.refused_commands = 0
        self._limit_a = joint.current_limit_a
        self._torque_nm = 0.0
        self._last_alive: int | None = None
        self._fed_s = 0.0  # when the watchdog was last fed, on the caller's (wall) clock [s]
        self._fed_plant_s = 0.0  # the same instant in plant time [s]
        self._fresh = False  # a valid command was accepted since the previous SYNC
        # Sensor faults: their one flag keeps the fault-free SYNC path to a single test.
        self.encoder_faults: EncoderFaults[int] = EncoderFaults(f"drive node {joint.node_id}")

    # -- derived values ----------------------------------------------------------------------

    @property
    def torque_nm(self) -> float:
        """Joint torque the drive applies [N·m]: that of :attr:`current_a` when ENABLED, else 0."""
        return self._torque_nm

    @property
    def rejected_total(self) -> int:
        """Frames of this node rejected since power-up (STATUS saturates it at 255)."""
        return sum(self.rejected.values())

    @property
    def watchdog_deadline_s(self) -> float | None:
        """When the watchdog trips if no valid command comes, on the caller's clock [s];
        ``None`` unless ENABLED."""
        return self._fed_s + self.wall_watchdog_s if self.state is _ENABLED else None

    def reject(self, kind: str) -> None:
        """Count a rejected frame of this node of ``kind`` (one of ``FRAME_ERROR_KINDS``)."""
        self.rejected[kind] += 1

    def _set_current(self, current_a: float) -> None:
        self.current_a = current_a
        self._torque_nm = self.joint.torque_nm(current_a)

    def _enter(self, state: DriveState, fault: FaultCode) -> None:
        self.state = state
        self.fault = fault
        self.current_limited = False
        self._set_current(0.0)

    # -- frames ------------------------------------------------------------------------------

    def on_drive_control(self, data: bytes | bytearray, now_s: float, plant_s: float = 0.0) -> bool:
        """Apply a DRIVE_CONTROL payload.

        Parameters
        ----------
        data
            The frame's payload.
        now_s
            Wall (monotonic) time of acceptance [s]; an enable starts the watchdog here.
        plant_s
            Plant time of acceptance [s] (lockstep's virtual time; ignored otherwise).

        Returns
        -------
        bool
            Whether a STATUS must be sent now: the state or fault changed, or an enable was refused.
        """
        try:
            command = self.codec.decode_drive_control(data)
        except FrameError as error:
            self.rejected[error.kind] += 1
            return False
        state = self.state
        if command is ControlCommand.ENABLE:
            if state is _FAULT:
                self.refused_commands += 1
                return True
            if state is _ENABLED:
                return False  # idempotent: in particular an enable does not feed the watchdog
            self._enter(_ENABLED, FaultCode.NONE)
            self._last_alive = None
            self._fed_s = now_s
            self._fed_plant_s = plant_s
            return True
        if command is ControlCommand.DISABLE:
            if state is not _ENABLED:
                return False
            self._enter(_DISABLED, FaultCode.NONE)
            return True
        if command is ControlCommand.CLEAR_FAULT:
            if state is not _FAULT:
                return False
            self._enter(_DISABLED, FaultCode.NONE)
            return True
        # QUICK_STOP
        if state is _FAULT:
            return False
        self._enter(_FAULT, FaultCode.QUICK_STOP)
        return True

    def on_current_cmd(self, data: bytes | bytearray, now_s: float, plant_s: float = 0.0) -> bool:
        """Judge a CURRENT_CMD payload and, when valid and ENABLED, apply it at once.

        Parameters
        ----------
        data
            The frame's payload.
        now_s
            Wall (monotonic) time of acceptance [s]; a valid command feeds the watchdog here.
        plant_s
            Plant time at which the command takes effect [s] (lockstep's virtual time).

        Returns
        -------
        bool
            Whether the frame was valid (accepted for the alive counter); only then, and only
            when ENABLED, did it set the current and feed the watchdog.
        """
        try:
            current_a, alive = self.codec.decode_current_cmd(data)
        except FrameError as error:
            self.rejected[error.kind] += 1
            return False
        verdict = alive_accepted(self._last_alive, alive)
        if verdict is not None:
            self.rejected[verdict] += 1
            return False
        self._last_alive = alive
        self._fresh = True
        if self.state is _ENABLED:
            limit = self._limit_a
            # The drive's current loop cannot exceed its limit: clip, and say so in ENCODER.
            clipped = limit if current_a > limit else -limit if current_a < -limit else current_a
            self.current_limited = clipped != current_a
            self._set_current(clipped)
            self._fed_s = now_s
            self._fed_plant_s = plant_s
        return True

    def check_watchdog(self, now_s: float, plant_s: float | None = None) -> bool:
        """Trip the watchdog if no valid command came for ``watchdog_s``.

        Parameters
        ----------
        now_s
            Wall (monotonic) time [s].
        plant_s
            Plant time [s] in lockstep, where the watchdog also runs on virtual time (whichever
            expires first); ``None`` to check the wall clock only.

        Returns
        -------
        bool
            Whether it tripped now (the drive went to FAULT with ``FaultCode.WATCHDOG``, zero
            current); a STATUS must follow.
        """
        if self.state is not _ENABLED:
            return False
        limit = self.watchdog_s - WATCHDOG_SLACK_S
        wall_limit = self.wall_watchdog_s - WATCHDOG_SLACK_S
        if now_s - self._fed_s >= wall_limit or (plant_s is not None and plant_s - self._fed_plant_s >= limit):
            self._enter(_FAULT, FaultCode.WATCHDOG)
            return True
        return False

    def trip(self, fault: FaultCode) -> bool:
        """The drive's own protection trips (over-current, over-temperature, power stage).

        Parameters
        ----------
        fault
            The code it reports, e.g. ``FaultCode.INTERNAL``.

        Returns
        -------
        bool
            Whether the drive entered FAULT now (zero current); a STATUS must follow. A drive
            already in FAULT keeps its first code (the root cause) and returns False.
        """
        if self.state is _FAULT:
            return False
        self._enter(_FAULT, fault)
        return True

    def trip_internal(self) -> bool:
        """The drive's own protection trips (:meth:`trip` with ``FaultCode.INTERNAL``)."""
        return self.trip(FaultCode.INTERNAL)

    @property
    def enabled(self) -> bool:
        """Whether it applies its current command."""
        return self.state is _ENABLED

    @property
    def in_fault(self) -> bool:
        """Whether it is in FAULT."""
        return self.state is _FAULT

    @property
    def watchdog_tripped(self) -> bool:
        """Whether it is in FAULT by its own watchdog (``FaultCode.WATCHDOG``)."""
        return self.state is _FAULT and self.fault is FaultCode.WATCHDOG

    def summary(self) -> dict[str, object]:
        """Its joint, node, state, fault, current [A], rejected frames and refused commands."""
        return {
            "joint": self.joint.name,
            "node": self.joint.node_id,
            "state": self.state.name.lower(),
            "fault": self.fault.name.lower(),
            "current_a": self.current_a,
            "rejected_frames": dict(self.rejected),
            "refused_commands": self.refused_commands,
        }

    # -- sensor faults -----------------------------------------------------------------------

    def _faulted_count(self, count: int) -> int:
        """The count a faulty sensor reports instead of ``count``."""
        return self.encoder_faults.hold((count + self.encoder_faults.offset_counts) % ENCODER_MODULUS)

    # -- answers -----------------------------------------------------------------------------

    def encoder_status(self) -> int:
        """The ENCODER status bits now (:class:`~drivers.protocol.EncoderStatus`)."""
        state = self.state
        bits = _BIT_ENABLED if state is _ENABLED else _BIT_FAULT if state is _FAULT else 0
        if self.current_limited:
            bits |= _BIT_CURRENT_LIMITED
        if not self._fresh:
            bits |= _BIT_COMMAND_STALE
        return bits

    def encoder_count(self, q_rad: float, noise_counts: float = 0.0) -> int:
        """The raw count the encoder reads at joint angle ``q_rad``.

        The encoder sits on the motor, so its count is ``direction · q · counts_per_rad`` from
        home; the counter truncates to whole counts (floor), starts at ``home_count`` and wraps
        modulo 2**24.

        Parameters
        ----------
        q_rad
            Joint angle [rad].
        noise_counts
            Sensor noise added before quantisation [counts].
        """
        return (math.floor(self.joint.counts_from_home(q_rad) + noise_counts) + self.joint.home_count) % ENCODER_MODULUS

    def on_sync(self, q_rad: float, sync_counter: int, noise_counts: float = 0.0) -> bytes:
        """Latch the encoder on a SYNC: the ENCODER payload answering it.

        The status bits are those at the SYNC (``command_stale`` means no valid command since
        the previous SYNC); the fresh-command flag then starts over.

        Parameters
        ----------
        q_rad
            Joint angle the encoder reports [rad] (the emulator applies any latency).
        sync_counter
            Counter of the SYNC answered, 0..255.
        noise_counts
            Sensor noise [counts].
        """
        count = self.encoder_count(q_rad, noise_counts)
        if self.encoder_faults.active:
            count = self._faulted_count(count)
        payload = self.codec.encode_encoder(count, sync_counter, self.encoder_status())
        self._fresh = False
        return payload

    def status_payload(self) -> bytes:
        """The STATUS payload now: state, fault, measured current, config CRC, rejected total."""
        return self.codec.encode_status(self.state, self.fault, self.current_a, self.config_crc, self.rejected_total)
