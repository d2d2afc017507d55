"""The drive seam: what the controller loop sees of any drive bus, and what the plant emulator
sees of any protocol's emulated drives.

Controller side
---------------
:class:`DriveBus` is the loop's only view of the drives, in joint units (ros2_control's
``SystemInterface``): a lifecycle (:meth:`~DriveBus.configure`, :meth:`~DriveBus.enable`,
:meth:`~DriveBus.disable`, :meth:`~DriveBus.clear_fault`) and a cycle
(:meth:`~DriveBus.read` → law → :meth:`~DriveBus.write`). A protocol's implementation owns
everything about the wire: ids, codecs, unwrapping counts, scaling torques, saturating at the
drive's limit, its own watchdog and heartbeat bookkeeping. The loop and the service import
this module, never a protocol's.

Emulated side
-------------
:class:`EmulatedDrives` is one protocol's set of emulated drives, one per joint: frames in and
out, the drives' state machines and watchdogs. The plant emulator (:mod:`plant_emulator`) owns
the arm, the clocks and the fault schedule and lends them through :class:`PlantPort`; the
drives never integrate anything themselves.

Protocols are found by name in :mod:`drivers.registry`.
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Sequence

import can

if TYPE_CHECKING:
    from drivers.rig import Rig


#: Error-frame class bit of a bus-off (SocketCAN ``CAN_ERR_BUSOFF``, in the error frame's id).
CAN_ERR_BUSOFF = 0x40


class DriveError(RuntimeError):
    """The drives cannot be used: absent, mismatched with the rig, refusing, or in fault."""


class RigMismatchError(DriveError):
    """A drive is not the one the rig file describes (configuration CRC, device type,
    identity, supported modes)."""


@dataclass
class JointReading:
    """One cycle's measurement, in joint units; :meth:`DriveBus.read` updates it in place.

    Attributes
    ----------
    position_rad
        Per joint, the angle [rad], unwrapped and scaled; a joint whose sample is missing
        keeps its previous angle.
    velocity_rad_s
        Per joint, the velocity the drive measured [rad/s]; None when the drives do not send
        one (the loop differentiates positions).
    fresh
        Per joint, whether its sample belongs to this cycle.
    age_s
        Per joint, how old its sample is [s] (0 for a fresh sample of a synchronous bus).
    sampled_ns
        Monotonic [ns] of the sampling instant: just after the SYNC went out (synchronous
        buses) or of the request (polled buses).
    """

    position_rad: list[float]
    velocity_rad_s: list[float] | None
    fresh: list[bool]
    age_s: list[float]
    sampled_ns: int = 0

    @classmethod
    def empty(cls, joints: int, velocity: bool) -> "JointReading":
        """A reading with nothing received yet."""
        return cls([0.0] * joints, [0.0] * joints if velocity else None, [False] * joints, [float("inf")] * joints)


@dataclass
class BusHealth:
    """Running totals of what a :class:`DriveBus` saw on the wire, updated in place as frames
    come in (the supervisor reads them every cycle).

    Attributes
    ----------
    rejected
        Rejected frames per kind (the protocol's kinds; always ``error-frame`` and
        ``unknown-id``).
    corrupted
        Frames damaged on the wire (CRC, length, values out of range).
    error_frames
        CAN error frames.
    bus_off
        An error frame said bus-off (cleared by clear-fault).
    frames_in, data_bytes_in, frames_out, data_bytes_out
        What went through, for the measured bus load.
    foreign_nodes
        Node ids seen answering that the rig does not have.
    """

    rejected: dict[str, int]
    corrupted: int = 0
    error_frames: int = 0
    bus_off: bool = False
    frames_in: int = 0
    data_bytes_in: int = 0
    frames_out: int = 0
    data_bytes_out: int = 0
    foreign_nodes: set[int] = field(default_factory=set)

    def take(self, msg: can.Message) -> bool:
        """Count one received frame; True when it is a data frame to decode. An error frame
        (bus-off noted) or a remote frame is counted as rejected and gives False."""
        self.frames_in += 1
        self.data_bytes_in += msg.dlc
        if msg.is_error_frame:
            self.rejected["error-frame"] += 1
            self.error_frames += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self.bus_off = True
            return False
        if msg.is_remote_frame:
            self.rejected["remote"] += 1
            return False
        return True


@dataclass(frozen=True)
class DriveStatus:
    """One drive as the controller last saw it.

    Attributes
    ----------
    node
        Its node id.
    joint
        Its joint's name.
    seen
        Whether it answered at all.
    state
        The protocol's state name, lower case (``disabled``, ``enabled``, ``fault`` for
        hil-drive; ``operation enabled`` and the like for CiA 402; ``closed loop control``
        for ODrive); ``unknown`` before it answered.
    enabled
        Whether it applies torque commands.
    in_fault
        Whether it is in fault (needs :meth:`DriveBus.clear_fault`).
    fault
        The fault as text (``none`` when there is none).
    fault_code
        The protocol's fault or error code (0: none).
    current_a
        Its measured motor current [A] where it reports one, else None.
    """

    node: int
    joint: str
    seen: bool
    state: str
    enabled: bool
    in_fault: bool
    fault: str
    fault_code: int = 0
    current_a: float | None = None


@dataclass(frozen=True)
class FrameRate:
    """One kind of frame on a rig's bus, for its worst-case load (``hil bus-load``).

    Attributes
    ----------
    name
        The frame's name in the protocol (``SYNC``, ``TPDO1``, ``Set_Input_Torque``).
    sender
        ``controller`` or ``drive``.
    dlc
        Data length [bytes] (0 for a remote frame).
    per_second
        How many of it the whole bus carries per second (all nodes together).
    extended
        29-bit identifier.
    remote
        A remote-transmission request (no data field).
    frame_ids
        The identifiers it goes out under on this rig (for the table; may be empty).
    """

    name: str
    sender: str
    dlc: int
    per_second: float
    extended: bool = False
    remote: bool = False
    frame_ids: tuple[int, ...] = ()


class DriveBus(abc.ABC):
    """The controller's side of one protocol: the rig's drives on one CAN bus.

    Parameters
    ----------
    bus
        Any python-can bus (vcan0, a real interface, python-can's virtual bus).
    rig
        The rig: its drives, their scaling and the protocol's settings.
    clock
        Monotonic clock [s].

    Notes
    -----
    The loop calls, per run: :meth:`configure` (drives disabled afterwards), optionally
    :meth:`read` to measure the pose, :meth:`enable`; then per cycle :meth:`read`, the law,
    :meth:`write`; then :meth:`zero` at once on a stop and :meth:`disable`. Between runs the
    service calls :meth:`idle`. Nothing here blocks longer than the deadline or timeout given.
    """

    #: The protocol's name in the registry and in rig files.
    protocol: ClassVar[str]
    #: What a joint's per-cycle sample is called in messages (``ENCODER frames``).
    sample_name: ClassVar[str] = "samples"

    def __init__(self, bus: can.BusABC, rig: "Rig", clock: Callable[[], float] = time.monotonic) -> None:
        self.bus = bus
        self.rig = rig
        self.clock = clock

    @classmethod
    @abc.abstractmethod
    def frame_rates(cls, rig: "Rig") -> list[FrameRate]:
        """Every kind of frame this protocol puts on ``rig``'s bus in a run, and how often."""

    @classmethod
    def receive_filters(cls, rig: "Rig") -> list[dict[str, Any]] | None:
        """python-can receive filters for the controller's bus (None: every frame)."""
        return None

    # -- what the loop reads every cycle -------------------------------------------------

    #: Bus health, updated in place (see :class:`BusHealth`).
    health: BusHealth
    #: Set as soon as any drive reports a fault: a cheap per-cycle test; :meth:`drive_faults`
    #: says which.
    fault_reported: bool = False

    @property
    @abc.abstractmethod
    def velocity_from_drive(self) -> bool:
        """Whether :meth:`read` gives the drives' measured velocities."""

    @property
    def torque_limit_nm(self) -> tuple[float, ...]:
        """Per joint, the largest joint torque the drive applies [N·m]."""
        return tuple(joint.torque_limit_nm for joint in self.rig.joints)

    # -- lifecycle -----------------------------------------------------------------------

    @abc.abstractmethod
    def configure(self, timeout_s: float) -> None:
        """Find every drive, check it is the one the rig describes, configure it; leaves the
        drives disabled (no torque) and answering :meth:`read`.

        Raises
        ------
        DriveError, RigMismatchError
            Naming the drive (node), the object or frame, and what was wrong.
        """

    @abc.abstractmethod
    def enable(self, timeout_s: float) -> None:
        """Enable every drive under zero torque and wait until each confirms.

        Raises
        ------
        DriveError
            A drive did not confirm within ``timeout_s`` [s] or is in fault.
        """

    def activate(self, timeout_s: float) -> None:
        """:meth:`configure`, then :meth:`enable`."""
        self.configure(timeout_s)
        self.enable(timeout_s)

    @abc.abstractmethod
    def zero(self) -> None:
        """Command zero torque on every drive at once (the first frames of every stop).

        Raises
        ------
        can.CanError
            The bus refused a frame.
        """

    @abc.abstractmethod
    def disable(self, confirm_s: float) -> None:
        """Zero torque, disable every drive, wait up to ``confirm_s`` [s] for each to confirm
        (0: send and return at once, the service between runs).

        Raises
        ------
        DriveError, can.CanError
            A drive did not confirm (the frames were sent all the same).
        """

    def deactivate(self, confirm_s: float) -> None:
        """:meth:`disable` (the lifecycle's other end)."""
        self.disable(confirm_s)

    @abc.abstractmethod
    def clear_fault(self, timeout_s: float) -> None:
        """Clear every drive's fault; they stay disabled. Resets :attr:`BusHealth.bus_off`.

        Raises
        ------
        DriveError, can.CanError
            A drive is still in fault after ``timeout_s`` [s].
        """

    # -- the cycle -----------------------------------------------------------------------

    @abc.abstractmethod
    def read(self, deadline_s: float) -> JointReading:
        """Sample every joint: trigger the sample (SYNC, or a request) and take frames until
        every joint answered or ``deadline_s`` (monotonic [s]) passed.

        Returns
        -------
        JointReading
            The same object every call, updated in place.
        """

    @abc.abstractmethod
    def write(self, torques_nm: Sequence[float]) -> tuple[float, ...]:
        """Command joint torques [N·m]: scaled, saturated at the drive's limit and encoded here.

        Returns
        -------
        tuple of float
            Per joint, the motor current the command amounts to [A] (telemetry's ``current_a``).

        Raises
        ------
        ValueError
            A torque that cannot be encoded (not finite): nothing is sent for it.
        can.CanError
            The bus refused a frame.
        """

    # -- between runs and for status -----------------------------------------------------

    @abc.abstractmethod
    def idle(self, duration_s: float) -> None:
        """Between runs, for ``duration_s`` [s]: take every frame (status stays fresh, the
        receive queue empty) and keep up what the protocol needs while idle (heartbeats)."""

    @abc.abstractmethod
    def discard_pending(self, max_frames: int = 4096) -> int:
        """Take the frames already received (at most ``max_frames``) without waiting; returns
        how many. Before a run's first sample, so its answers do not queue behind them."""

    @abc.abstractmethod
    def drive_status(self) -> list[DriveStatus]:
        """Every drive as last seen, in joint order."""

    def drive_faults(self) -> list[str]:
        """One line per drive in fault, naming its node and joint and the fault."""
        return [
            f"drive node {status.node} ({status.joint}) fault: {status.fault}"
            for status in self.drive_status()
            if status.in_fault
        ]

    #: The reading's ``sampled_ns`` is the sample request's own instant as the bus stamped it
    #: (cia402's kernel-sent SYNC), not the time the loop sent it: the loop need not guess it.
    sample_instant_stamped: bool = False

    def forget_statuses(self) -> None:
        """Drop what was seen of the drives, so that waits wait for fresh answers."""

    def close(self) -> None:
        """Release what the protocol holds besides the bus (the bus is the caller's)."""


class PlantPort(abc.ABC):
    """What the plant emulator lends a protocol's emulated drives."""

    @property
    @abc.abstractmethod
    def lockstep(self) -> bool:
        """Lockstep timing: the plant advances one period per sample request."""

    @property
    @abc.abstractmethod
    def plant_time_s(self) -> float:
        """Plant time now [s]."""

    @abc.abstractmethod
    def arrive(self, msg: can.Message, now_s: float) -> float:
        """Realtime: advance the plant to the frame's arrival on the bus and return that
        instant [s] (monotonic); lockstep: ``now_s``."""

    @abc.abstractmethod
    def sample(self, now_s: float) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        """A sample request (SYNC, an encoder request): lockstep, advance the plant one period
        first (after the first request), fire due faults and check watchdogs; then latch.

        Returns
        -------
        q_rad, dq_rad_s, noise_counts
            The latched joint angles [rad] and velocities [rad/s] (the rig's encoder latency
            applied) and, per joint, the encoder noise to add [counts].
        """

    @abc.abstractmethod
    def state_changed(self, index: int, now_s: float) -> None:
        """Drive ``index`` changed state (the emulator notes a fault entered)."""


class EmulatedDrives(abc.ABC):
    """One protocol's emulated drives on the emulator's bus, one per joint of the rig.

    Parameters
    ----------
    rig
        The rig (its drives, scaling, watchdog and the protocol's settings).
    plant
        The plant emulator's port (time, sampling).
    send
        Sends one frame on the bus (counts send errors itself, never raises).
    wall_watchdog_s
        Lockstep: the watchdog's limit on the wall clock (a host stall is not a silent
        controller); None: the rig's.

    Attributes
    ----------
    drives
        Per joint, an object with ``joint`` (:class:`drivers.rig.JointDrive`), ``enabled``,
        ``in_fault``, ``watchdog_tripped`` (in fault by its own watchdog), ``torque_nm`` (applied joint torque [N·m]), ``watchdog_deadline_s``
        (None when not armed), ``check_watchdog(now_s, plant_s=None) -> bool`` (True when it
        tripped), ``trip_internal() -> bool`` (its own protection; True when it changed),
        ``encoder_faults`` (:class:`drivers.encoder_faults.EncoderFaults`: the fault schedule's
        stuck and slipped sensor), and
        ``summary() -> dict``.
    silent
        Per joint whether its transceiver is dead (set by the emulator's fault schedule): a
        silent drive neither receives nor sends.
    """

    drives: Sequence[Any]

    def __init__(
        self, rig: "Rig", plant: PlantPort, send: Callable[[can.Message], None], wall_watchdog_s: float | None = None
    ) -> None:
        self.rig = rig
        self.plant = plant
        self.send = send
        self.wall_watchdog_s = wall_watchdog_s
        self.silent = [False] * len(rig.joints)
        #: Frames no drive takes, per kind.
        self.bus_rejected: dict[str, int] = {}
        #: Frames addressed to a silent drive, per joint.
        self.lost_frames = [0] * len(rig.joints)

    @abc.abstractmethod
    def handle(self, msg: can.Message, now_s: float) -> None:
        """Act on one received frame (error and remote frames included); bad frames are
        counted, never acted on."""

    @abc.abstractmethod
    def housekeeping(self, now_s: float) -> None:
        """Periodic frames (STATUS, heartbeats) due by ``now_s`` [s]."""

    @abc.abstractmethod
    def next_due_s(self) -> float:
        """When the next periodic frame is due [s] (monotonic)."""

    def announce(self, index: int, now_s: float) -> None:
        """Drive ``index`` changed state out of turn (watchdog, fault, back from silence):
        send what the protocol sends then (a STATUS, an EMCY); default nothing."""
