"""The controller's side of cia402: :class:`Cia402Bus`, CiA 402 drives in cyclic synchronous
torque behind :class:`drivers.interface.DriveBus`.

Configuration is canopen's (:mod:`drivers.cia402.configure`: SDO, NMT, PDO mapping, with a
Notifier of its own that is stopped before it returns). Everything after runs on the raw bus
on the caller's thread with this package's codec:

Per cycle
    :meth:`~Cia402Bus.read`: the controller's heartbeat if due, the frames queued since the last
    cycle (late TPDOs count as ``stale``), SYNC, then each drive's TPDOs until every joint
    answered or the deadline, at most :data:`MAX_READS_PER_CYCLE` frames.
    :meth:`~Cia402Bus.write`: one RPDO1 per drive (controlword 0x000F, target torque in ‰ of
    rated torque), which the drive applies at the *next* SYNC (CiA 301 synchronous RPDO).
    A TPDO carries no SYNC counter: one that arrives after its cycle's deadline but before
    the next SYNC is taken as stale; one delayed past the next SYNC cannot be told from that
    SYNC's answer (the deadline and the supervisor's encoder-jump check bound what it does).
Heartbeats, lockstep and realtime
    The controller produces its heartbeat (0x700 + ``controller_node_id``), which the drives
    consume (0x1016) as their watchdog: in a run every ``ceil(controller_heartbeat_s /
    period_s)`` cycles *or* when ``controller_heartbeat_s`` passed on the monotonic clock,
    whichever comes first; between runs (:meth:`~Cia402Bus.idle`) and in the SDO waits of
    enable, disable and fault reset on the monotonic clock. A lockstep run, far faster than
    real time, so still feeds the drives' plant-time consumer every few periods, and a slow
    host feeds the wall-clock one. Each drive's heartbeat (0x1017) is monitored on the
    monotonic clock: none for ``drive_heartbeat_timeout_s`` is a fault (the loop's safe stop).
Faults
    A statusword in FAULT or FAULT REACTION ACTIVE, a drive leaving OPERATION ENABLED during a
    run, an EMCY with an error code, a lost heartbeat or a boot-up (the drive reset itself)
    set :attr:`~Cia402Bus.fault_reported`; :meth:`~Cia402Bus.drive_faults` names each.
SYNC from the kernel (``[drive] sync_source = "kernel"``, realtime only)
    :meth:`~Cia402Bus.enable` sets up python-can's ``send_periodic`` task, not started, on the
    interface's own periodic sender (socketcan: the kernel's broadcast manager, an hrtimer; with
    a counter, the frames 1..overflow in turn); the first :meth:`~Cia402Bus.read` sends that
    cycle's SYNC and starts the task, which sends one every period from a period later, so the SYNC spacing no longer carries the Python thread's jitter
    (ros_canopen does the same). ``read`` then sends no SYNC: it takes the SYNC
    frames back from the bus (they pass the receive filter), each resetting the cycle's answers,
    and waits until a SYNC newer than the last sample (up to a period) and every drive's TPDOs
    after it are in, or the loop's allowance (its deadline less now) after that SYNC: the
    SYNC's phase against the loop's clock is whatever the set-up left. The sample's instant is
    the SYNC's (its kernel timestamp, moved onto the monotonic clock). ``zero``, ``disable``,
    ``clear_fault`` and ``close`` stop the periodic task (``zero`` then sends its one SYNC
    itself). A bus whose interface has no periodic sender of its own (python-can would run a
    thread) is refused when the drive bus is made.
Stops
    :meth:`~Cia402Bus.zero` sends RPDO1 with zero torque and then a SYNC, since a synchronous
    RPDO takes effect only at a SYNC: the torque in force until then (at most the period in
    progress) is the last command's. :meth:`~Cia402Bus.disable` then writes "disable
    voltage" over SDO (effective at once) and reads the statusword back.
"""

from __future__ import annotations

import math
import struct
import time
from typing import Any, Callable, ClassVar, Sequence

import can

from drivers.cia402 import sdo_client
from drivers.cia402.codec import (
    CORRUPTION_KINDS,
    FRAME_ERROR_KINDS,
    FrameError,
    PdoCodec,
    decode_heartbeat,
    encode_sync,
    rig_mappings,
    wrap_int32,
)
from drivers.cia402.configure import configure_drives, max_torque_permille
from drivers.cia402.emcy import Emcy, decode_emcy
from drivers.cia402.objects import FunctionCode, NmtState, Obj, abort_text, object_name
from drivers.cia402.settings import Cia402Settings
from drivers.cia402.states import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    ENABLE_PATH,
    FAULT_STATES,
    TRANSITIONS,
    State,
    state_of,
)
from drivers.interface import BusHealth, DriveBus, DriveError, DriveStatus, FrameRate, JointReading
from drivers.rig import Rig

#: At most this many frames are read per cycle while waiting for the TPDOs (and as many
#: before the SYNC), so a babbling node cannot hold the loop inside one cycle.
MAX_READS_PER_CYCLE = 64
#: How often the SDO waits poll the statusword [s].
POLL_S = 0.002

_U16 = struct.Struct("<H")
_I16 = struct.Struct("<h")

# Route kinds
_TPDO1, _TPDO2, _EMCY, _HEARTBEAT, _SDO, _SYNC = range(6)

__all__ = ["Cia402Bus", "MAX_READS_PER_CYCLE", "kernel_sync"]


def kernel_sync(rig: Rig) -> bool:
    """Whether ``rig``'s SYNC comes from the interface's periodic sender (``[drive] sync_source
    = "kernel"``, in a realtime run; lockstep always sends SYNC from the loop)."""
    settings = rig.drive.settings
    return isinstance(settings, Cia402Settings) and settings.sync_source == "kernel" and rig.timing == "realtime"


class Cia402Bus(DriveBus):
    """The rig's CiA 402 drives on one bus (see the module docstring).

    Parameters
    ----------
    bus, rig, clock
        As :class:`drivers.interface.DriveBus`.

    Raises
    ------
    DriveError
        A rig this protocol cannot drive (no cia402 settings, a torque limit beyond INT16 ‰,
        the controller's node id a drive's, its heartbeat not faster than the watchdog).
    """

    protocol: ClassVar[str] = "cia402"
    sample_name: ClassVar[str] = "TPDOs"

    def __init__(self, bus: can.BusABC, rig: Rig, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(bus, rig, clock)
        settings, self._limit_permille = self._check_rig(bus, rig)
        self.settings = settings
        self.health = BusHealth(rejected=dict.fromkeys(FRAME_ERROR_KINDS, 0))
        self.fault_reported = False
        self._velocity = rig.velocity_source == "drive"
        self.reading = JointReading.empty(len(rig.joints), self._velocity)
        self._set_up_codecs(rig, settings)
        self._set_up_drive_state(rig)
        self._set_up_sync_and_heartbeat(rig, settings)
        self._commands = [can.Message(arbitration_id=c.cob_id, is_extended_id=False, dlc=c.dlc) for c in self._rpdo]
        # write()'s per-drive constants, resolved once: (index, joint, direction, ‰ limit, ‰ per N·m, encode, frame)
        self._write_plan = tuple(
            (i, j, j.direction, limit, per_nm, codec.encode, msg)
            for i, (j, limit, per_nm, codec, msg) in enumerate(
                zip(rig.joints, self._limit_permille, self._permille_per_nm, self._rpdo, self._commands)
            )
        )

    @staticmethod
    def _check_rig(bus: can.BusABC, rig: Rig) -> tuple[Cia402Settings, list[int]]:
        """The rig's cia402 settings and each drive's torque limit [‰ of rated torque].

        Raises
        ------
        DriveError
            Naming the rig file and key, where this bus cannot keep the rig: the controller on
            a drive's node id, its heartbeat no faster than the drives' watchdog, a torque limit
            beyond INT16 ‰, kernel SYNC on an interface without a periodic sender of its own.
        """
        settings = rig.drive.settings
        if not isinstance(settings, Cia402Settings):
            raise DriveError(f"rig {rig.name} has no cia402 settings (protocol {rig.drive.protocol!r})")
        if settings.controller_node_id in {j.node_id for j in rig.joints}:
            raise DriveError(
                f"rig {rig.path}: drive.controller_node_id {settings.controller_node_id} is a drive's node id"
            )
        if settings.controller_heartbeat_s >= rig.watchdog_s:
            raise DriveError(
                f"rig {rig.path}: drive.controller_heartbeat_s ({settings.controller_heartbeat_s} s) must be "
                f"shorter than watchdog_s ({rig.watchdog_s} s), the drives' consumer heartbeat time"
            )
        try:
            limits = [max_torque_permille(j, s) for j, s in zip(rig.joints, settings.joints)]
        except ValueError as error:
            raise DriveError(f"rig {rig.path}: {error}") from None
        if kernel_sync(rig) and type(bus)._send_periodic_internal is can.BusABC._send_periodic_internal:
            raise DriveError(
                f'rig {rig.path}: drive.sync_source = "kernel" needs an interface that sends periodic frames '
                f"itself (socketcan's broadcast manager); {type(bus).__name__} would send them from a Python thread"
            )
        return settings, limits

    def _set_up_codecs(self, rig: Rig, settings: Cia402Settings) -> None:
        """The PDO codecs of every drive's cyclic mapping, the torque scaling, and the route of
        each COB-ID the bus takes to (kind, joint index)."""
        mappings = rig_mappings(rig)
        self._rpdo = [PdoCodec(m.rpdos[0]) for m in mappings]
        self._tpdo1 = [PdoCodec(m.tpdos[0]) for m in mappings]
        self._tpdo2 = [PdoCodec(m.tpdos[1]) if self._velocity else None for m in mappings]
        self._torque_actual = settings.torque_actual
        # joint N·m → ‰ of rated torque: direction · τ / (gear · rated) · 1000
        self._permille_per_nm = [
            1000.0 / (j.gear_ratio * s.rated_torque_nm) for j, s in zip(rig.joints, settings.joints)
        ]
        self._routes: dict[int, tuple[int, int]] = {}
        for i, j in enumerate(rig.joints):
            n = j.node_id
            self._routes[FunctionCode.TPDO1 + n] = (_TPDO1, i)
            if self._velocity:
                self._routes[FunctionCode.TPDO2 + n] = (_TPDO2, i)
            self._routes[FunctionCode.EMCY + n] = (_EMCY, i)
            self._routes[FunctionCode.HEARTBEAT + n] = (_HEARTBEAT, i)
            self._routes[FunctionCode.SDO_TX + n] = (_SDO, i)
        if kernel_sync(rig):
            self._routes[settings.sync_cob_id] = (_SYNC, -1)  # the kernel's SYNC, received back

    def _set_up_drive_state(self, rig: Rig) -> None:
        """What the bus knows of each drive, nothing yet: its last statusword and CiA 402 state,
        raw PDO values, EMCY, heartbeat and NMT state, the cycle's answers, the unwrapping."""
        count = len(rig.joints)
        self._statusword: list[int | None] = [None] * count
        self._state: list[State | None] = [None] * count
        self._position_raw = [0] * count
        self._velocity_raw = [0] * count
        self._torque_raw = [0] * count
        self._emcy: list[Emcy | None] = [None] * count
        self._heartbeat_s: list[float | None] = [None] * count
        self._nmt: list[int | None] = [None] * count
        self._lost = [False] * count
        self._rebooted = [False] * count
        self._left = [False] * count  # left OPERATION ENABLED during a run
        self._sdo_response: list[bytes | None] = [None] * count
        self._collecting = False
        self._tpdo1_in = [False] * count
        self._tpdo2_in = [not self._velocity] * count
        self._from_home = [0] * count
        self._previous_raw = [j.home_count for j in rig.joints]
        self._unwrapped = False
        self._last_fresh_s = [float("-inf")] * count
        self._running = False  # enabled: a drive leaving OPERATION ENABLED is a fault
        self._configured = False

    def _set_up_sync_and_heartbeat(self, rig: Rig, settings: Cia402Settings) -> None:
        """The SYNC frame (sent by the loop, or by the interface's periodic sender) and the
        controller's heartbeat, due every ``ceil(controller_heartbeat_s / period_s)`` cycles."""
        self._sync_counter = 0
        self._sync_overflow = settings.sync_counter_overflow
        self._sync = can.Message(arbitration_id=settings.sync_cob_id, is_extended_id=False, data=b"")
        # SYNC from the interface's periodic sender (socketcan: the kernel's broadcast manager)
        self._kernel_sync = kernel_sync(rig)
        #: The reading's ``sampled_ns`` is the SYNC's own kernel stamp, not the instant the loop
        #: sent one: a loop that guesses the latch instant from its own wake-up need not.
        self.sample_instant_stamped = self._kernel_sync
        self._sync_task: Any = None  # python-can's CyclicSendTask, set up at enable
        self._sync_running = False
        self._sync_new = False  # a SYNC came since the last sample was taken
        self._sync_ns = 0  # when it was sent, monotonic [ns]
        self._sync_clock_s = 0.0  # the same on the bus's clock [s]
        self._heartbeat = can.Message(
            arbitration_id=FunctionCode.HEARTBEAT + settings.controller_node_id,
            is_extended_id=False,
            data=bytes((NmtState.OPERATIONAL,)),
        )
        self._heartbeat_cycles = max(1, math.ceil(settings.controller_heartbeat_s / rig.period_s - 1e-9))
        self._cycles_since_heartbeat = 0
        self._next_heartbeat_s = float("-inf")

    # -- the protocol's frames ------------------------------------------------------------

    @classmethod
    def frame_rates(cls, rig: Rig) -> list[FrameRate]:
        """SYNC, RPDO1 per drive and the TPDOs per SYNC; the heartbeats; EMCY on events only."""
        settings = rig.drive.settings
        assert isinstance(settings, Cia402Settings)
        rate, drives = 1.0 / rig.period_s, len(rig.joints)
        mapping = rig_mappings(rig)[0]
        rates = [FrameRate("SYNC", "controller", 1 if settings.sync_counter_overflow else 0, rate)]
        rates += [FrameRate(layout.name, "controller", layout.dlc, rate * drives) for layout in mapping.rpdos]
        rates += [FrameRate(layout.name, "drive", layout.dlc, rate * drives) for layout in mapping.tpdos]
        rates.append(
            FrameRate(
                "HEARTBEAT (controller)",
                "controller",
                1,
                max(
                    1.0 / settings.controller_heartbeat_s,
                    rate / max(1, math.ceil(settings.controller_heartbeat_s * rate - 1e-9)),
                ),
            )
        )
        rates.append(FrameRate("HEARTBEAT (drives)", "drive", 1, drives / settings.drive_heartbeat_s))
        rates.append(FrameRate("EMCY", "drive", 8, 0.0))
        return rates

    @classmethod
    def receive_filters(cls, rig: Rig) -> list[dict[str, Any]] | None:
        """EMCY, TPDO1/2, SDO responses and heartbeats of the rig's drives."""
        ids = []
        for joint in rig.joints:
            n = joint.node_id
            ids += [
                FunctionCode.EMCY + n,
                FunctionCode.TPDO1 + n,
                FunctionCode.TPDO2 + n,
                FunctionCode.SDO_TX + n,
                FunctionCode.HEARTBEAT + n,
            ]
        if kernel_sync(rig):  # the kernel's SYNCs, received back: each starts a cycle's answers
            ids.append(rig.drive.settings.sync_cob_id)
        return [{"can_id": int(i), "can_mask": 0x7FF, "extended": False} for i in ids]

    @property
    def velocity_from_drive(self) -> bool:
        """TPDO2 carries velocity actual (the rig's ``velocity_source = "drive"``)."""
        return self._velocity

    # -- lifecycle -------------------------------------------------------------------------

    def configure(self, timeout_s: float) -> None:
        """canopen's configuration (:mod:`drivers.cia402.configure`); drives OPERATIONAL and
        SWITCH ON DISABLED afterwards, their heartbeats monitored from here on."""
        self._running = False
        configure_drives(self.bus, self.rig, timeout_s)
        now = self.clock()
        count = len(self.rig.joints)
        self._heartbeat_s = [now] * count
        self._lost = [False] * count
        self._rebooted = [False] * count
        self._left = [False] * count
        self._emcy = [None] * count
        self._unwrapped = False
        self._configured = True
        self.fault_reported = False
        for i in range(count):
            self._read_state(i, timeout_s)

    def enable(self, timeout_s: float) -> None:
        """Target torque 0, then shutdown → switch on → enable operation over SDO, each
        confirmed in the statusword."""
        deadline = self.clock() + timeout_s
        if self._kernel_sync and self._sync_task is None:
            self._make_kernel_sync()
            self._send_heartbeat(self.clock())
        for i in range(len(self.rig.joints)):
            self._sdo_write(i, Obj.TARGET_TORQUE, 0, _I16.pack(0), deadline)
            state = self._read_state(i, deadline - self.clock())
            if state in FAULT_STATES:
                raise DriveError(f"{self._name(i)} is in fault ({self._fault_text(i)}); clear the fault first")
            if state is State.OPERATION_ENABLED:
                continue
            if state is None or state not in ENABLE_PATH:
                state = self._step(i, State.SWITCH_ON_DISABLED, CW_DISABLE_VOLTAGE, deadline)
            for target in ENABLE_PATH[ENABLE_PATH.index(state) + 1 :]:
                state = self._step(i, target, TRANSITIONS[state, target], deadline)
        self._running = True
        self._cycles_since_heartbeat = self._heartbeat_cycles  # one at the first read

    def _step(self, i: int, target: State, word: int, deadline_s: float) -> State:
        """Write controlword ``word`` and wait for ``target`` in the statusword."""
        self._sdo_write(i, Obj.CONTROLWORD, word, _U16.pack(word), deadline_s)
        while True:
            state = self._read_state(i, deadline_s - self.clock())
            if state is target:
                return state
            if state in FAULT_STATES:
                raise DriveError(f"{self._name(i)} went to fault ({self._fault_text(i)}) on controlword 0x{word:04X}")
            if self.clock() >= deadline_s:
                raise DriveError(
                    f"{self._name(i)} did not reach {target.value} on controlword 0x{word:04X} "
                    f"(statusword says {state.value if state else 'nothing'})"
                )
            self._wait(POLL_S)

    def zero(self) -> None:
        """RPDO1 with zero torque to every drive, then a SYNC so it takes effect now (the
        kernel's periodic SYNC, if any, stopped first)."""
        self._stop_kernel_sync()
        for i, msg in enumerate(self._commands):
            msg.data = bytearray(self._rpdo[i].encode(self._controlword(i), 0))
            self.bus.send(msg)
        self._send_sync()
        self.health.frames_out += len(self._commands)
        self.health.data_bytes_out += sum(m.dlc for m in self._commands)

    def disable(self, confirm_s: float) -> None:
        """Zero torque, "disable voltage" over SDO to every drive, and the statusword read back
        (a drive in FAULT stays there)."""
        self._running = False
        self.zero()
        deadline = self.clock() + confirm_s
        errors = []
        for i in range(len(self.rig.joints)):
            try:
                self._sdo_write(i, Obj.CONTROLWORD, CW_DISABLE_VOLTAGE, _U16.pack(CW_DISABLE_VOLTAGE), deadline)
                if confirm_s > 0 and self._read_state(i, max(0.0, deadline - self.clock())) is State.OPERATION_ENABLED:
                    errors.append(f"{self._name(i)} still in operation enabled")
            except DriveError as error:
                errors.append(str(error))
        if errors and confirm_s > 0:
            raise DriveError("; ".join(errors))

    def clear_fault(self, timeout_s: float) -> None:
        """Fault reset (a rising edge of controlword bit 7) over SDO to every drive; they end in
        SWITCH ON DISABLED. Forgets EMCYs, lost heartbeats and bus-off."""
        deadline = self.clock() + timeout_s
        self._running = False
        self._stop_kernel_sync()
        for i in range(len(self.rig.joints)):
            self._sdo_write(i, Obj.CONTROLWORD, CW_DISABLE_VOLTAGE, _U16.pack(CW_DISABLE_VOLTAGE), deadline)
            self._sdo_write(i, Obj.CONTROLWORD, CW_FAULT_RESET, _U16.pack(CW_FAULT_RESET), deadline)
            while (state := self._read_state(i, max(0.0, deadline - self.clock()))) in FAULT_STATES:
                if self.clock() >= deadline:
                    raise DriveError(
                        f"{self._name(i)} still in {state.value} after a fault reset ({self._fault_text(i)})"
                    )
                self._wait(POLL_S)
            self._sdo_write(i, Obj.CONTROLWORD, CW_DISABLE_VOLTAGE, _U16.pack(CW_DISABLE_VOLTAGE), deadline)
            self._emcy[i] = None
            self._lost[i] = self._rebooted[i] = self._left[i] = False
        self.fault_reported = False
        self.health.bus_off = False

    # -- the cycle ----------------------------------------------------------------------

    def read(self, deadline_s: float) -> JointReading:
        """Heartbeat if due, the frames queued, SYNC, then the TPDOs answering it until
        ``deadline_s``. A joint's first position is taken relative to its home count (within
        ±2**31 increments), every later one as the step from the one before (32-bit wrap)."""
        self._cycles_since_heartbeat += 1
        now = self.clock()
        if self._cycles_since_heartbeat >= self._heartbeat_cycles or now >= self._next_heartbeat_s:
            self._send_heartbeat(now)
        bus, handle = self.bus, self._handle
        for _ in range(MAX_READS_PER_CYCLE):  # whatever came since: heartbeats, EMCYs, late TPDOs
            msg = bus.recv(0.0)
            if msg is None:
                break
            handle(msg)
        if self._kernel_sync:
            sampled_ns = self._collect_after_kernel_sync(deadline_s)
        else:
            sampled_ns = self._collect_after_sync(deadline_s)
        self.reading.sampled_ns = sampled_ns
        self._check_heartbeats(self.clock())
        self._take_positions(sampled_ns / 1e9)
        return self.reading

    def _collect_after_sync(self, deadline_s: float) -> int:
        """Send this cycle's SYNC and take the TPDOs answering it until every joint answered,
        ``deadline_s`` or :data:`MAX_READS_PER_CYCLE` frames. Returns the SYNC's instant [ns,
        monotonic]."""
        bus, clock, handle = self.bus, self.clock, self._handle
        tpdo1_in, tpdo2_in = self._tpdo1_in, self._tpdo2_in
        count = len(tpdo1_in)
        for i in range(count):
            tpdo1_in[i] = False
            tpdo2_in[i] = not self._velocity
        self._send_sync()
        sampled_ns = time.monotonic_ns()
        self._collecting = True
        answered = 0
        try:
            for _ in range(MAX_READS_PER_CYCLE):
                remaining = deadline_s - clock()
                msg = bus.recv(remaining if remaining > 0 else 0.0)
                if msg is None:
                    break
                if handle(msg) >= 0:
                    answered += 1
                    if answered == count:
                        break
        finally:
            self._collecting = False
        return sampled_ns

    def _take_positions(self, now_s: float) -> None:
        """The cycle's joint angles and velocities from the raw TPDO values of the joints that
        answered (fresh); the others keep their last value and age from ``now_s`` [s]."""
        reading, tpdo1_in, tpdo2_in = self.reading, self._tpdo1_in, self._tpdo2_in
        joints, from_home, raw = self.rig.joints, self._from_home, self._position_raw
        position, fresh, age = reading.position_rad, reading.fresh, reading.age_s
        count = len(tpdo1_in)
        first = not self._unwrapped
        for j in range(count):
            if tpdo1_in[j] and tpdo2_in[j]:
                if first:
                    from_home[j] = wrap_int32(raw[j] - joints[j].home_count)
                else:
                    from_home[j] += wrap_int32(raw[j] - self._previous_raw[j])
                position[j] = joints[j].joint_rad(from_home[j])
                fresh[j] = True
                self._last_fresh_s[j] = now_s
                age[j] = 0.0
            else:
                fresh[j] = False
                age[j] = now_s - self._last_fresh_s[j]
        self._previous_raw = list(raw)
        if first and all(fresh):
            self._unwrapped = True
        velocity = reading.velocity_rad_s
        if velocity is not None:
            for j in range(count):
                if fresh[j]:
                    velocity[j] = joints[j].direction * self._velocity_raw[j] / joints[j].counts_per_rad

    def _collect_after_kernel_sync(self, deadline_s: float) -> int:
        """The TPDOs of the newest SYNC the kernel sent (started here at the first cycle).

        The loop's allowance (``deadline_s`` − now) counts from the SYNC, whose phase against
        the loop's own clock is whatever the set-up left: the frames queued are taken, then,
        without a new SYNC, one is waited for up to a period, and its TPDOs until the SYNC's
        instant plus the allowance. Returns the SYNC's instant [ns, monotonic]; without a new
        SYNC every joint is missing."""
        if not self._sync_running:
            self._start_kernel_sync()
        bus, clock, handle = self.bus, self.clock, self._handle
        tpdo1_in, tpdo2_in = self._tpdo1_in, self._tpdo2_in
        entry = clock()
        allowance = deadline_s - entry if deadline_s > entry else 0.0
        sync_by = entry + self.rig.period_s  # the next SYNC is due within a period
        for _ in range(2 * MAX_READS_PER_CYCLE):
            if self._sync_new:
                if all(tpdo1_in) and all(tpdo2_in):
                    break
                until = self._sync_clock_s + allowance
            else:
                until = sync_by
            remaining = until - clock()
            msg = bus.recv(remaining if remaining > 0 else 0.0)
            if msg is None:
                break
            handle(msg)
        if not self._sync_new:  # no SYNC since the last sample: nothing fresh
            for i in range(len(tpdo1_in)):
                tpdo1_in[i] = tpdo2_in[i] = False
        self._sync_new = self._collecting = False  # TPDOs from here to the next SYNC are stale
        return self._sync_ns

    def _make_kernel_sync(self) -> None:
        """Set the periodic SYNC task up, not started (on socketcan: the broadcast-manager
        socket, whose first set-up took 0.5 s under TCG, too long inside a cycle). With a
        counter, the frames carry 1..overflow in turn."""
        overflow = self._sync_overflow
        frames: can.Message | list[can.Message] = (
            self._sync
            if not overflow
            else [
                can.Message(arbitration_id=self._sync.arbitration_id, is_extended_id=False, data=encode_sync(c))
                for c in range(1, overflow + 1)
            ]
        )
        self._sync_task = self.bus.send_periodic(frames, self.rig.period_s, autostart=False)

    def _start_kernel_sync(self) -> None:
        """Send this cycle's SYNC, then start the periodic one: the broadcast manager's timer
        sends its first frame a period after the start (python-can sets no ``TX_ANNOUNCE``).
        With a counter, this SYNC's is the overflow, so that the kernel's 1, 2, ... follow it."""
        if self._sync_overflow:
            self._sync_counter = self._sync_overflow - 1
        self._send_sync()
        self._new_cycle(time.monotonic_ns(), self.clock())
        if self._sync_task is None:
            self._make_kernel_sync()
        self._sync_task.start()
        self._sync_running = True

    def _stop_kernel_sync(self) -> None:
        """Stop the periodic SYNC (no SYNC leaves the interface after this returns); the task
        stays set up for the next run."""
        if self._sync_running:
            self._sync_running = False
            self._sync_task.stop()

    def _take_sync(self, msg: can.Message) -> None:
        """A SYNC of the kernel's, received back: a new cycle's answers start."""
        health = self.health
        health.frames_in -= 1  # ours, sent by the kernel
        health.data_bytes_in -= msg.dlc
        health.frames_out += 1
        health.data_bytes_out += msg.dlc
        if self._sync_overflow and len(msg.data) == 1:
            self._sync_counter = msg.data[0]  # zero()'s SYNC continues the kernel's sequence
        # its kernel timestamp is on the realtime clock: its age, taken from monotonic now
        age_ns = max(0, time.time_ns() - int(msg.timestamp * 1e9))
        self._new_cycle(time.monotonic_ns() - age_ns, self.clock() - age_ns * 1e-9)

    def _new_cycle(self, sync_ns: int, sync_clock_s: float) -> None:
        """A SYNC went out at ``sync_ns`` [monotonic] (``sync_clock_s`` on the bus's clock):
        the answers after it are the cycle's."""
        tpdo1_in, tpdo2_in, velocity = self._tpdo1_in, self._tpdo2_in, self._velocity
        for i in range(len(tpdo1_in)):
            tpdo1_in[i] = False
            tpdo2_in[i] = not velocity
        self._sync_ns = sync_ns
        self._sync_clock_s = sync_clock_s
        self._sync_new = self._collecting = True

    def write(self, torques_nm: Sequence[float]) -> tuple[float, ...]:
        """One RPDO1 per drive: target torque = direction · τ / (gear · rated) in ‰, saturated
        at the max torque 0x6072; returns each command's motor current [A] (τ / (kt · gear))."""
        isfinite = math.isfinite
        for tau in torques_nm:
            if not isfinite(tau):
                raise ValueError(f"torque {tau} N·m cannot be encoded")
        currents = []
        send, states, enabled = self.bus.send, self._state, State.OPERATION_ENABLED
        for (i, joint, direction, limit, per_nm, encode, msg), tau in zip(self._write_plan, torques_nm):
            permille = round(direction * tau * per_nm)
            permille = limit if permille > limit else -limit if permille < -limit else permille
            # _controlword(i), inline
            word = CW_ENABLE_OPERATION if states[i] is enabled else CW_DISABLE_VOLTAGE
            msg.data = bytearray(encode(word, permille))
            send(msg)
            currents.append(joint.current_a(direction * permille / per_nm))
        count = len(self._write_plan)
        self.health.frames_out += count
        self.health.data_bytes_out += 4 * count
        return tuple(currents)

    def _controlword(self, i: int) -> int:
        """Enable operation for a drive in OPERATION ENABLED, else disable voltage (a stale
        0x000F must never switch a disabled drive on)."""
        return CW_ENABLE_OPERATION if self._state[i] is State.OPERATION_ENABLED else CW_DISABLE_VOLTAGE

    def _send_sync(self) -> None:
        if self._sync_overflow:
            self._sync_counter = self._sync_counter % self._sync_overflow + 1
            self._sync.data = bytearray(encode_sync(self._sync_counter))
            self._sync.dlc = 1
        self.bus.send(self._sync)
        self.health.frames_out += 1
        self.health.data_bytes_out += self._sync.dlc

    def _send_heartbeat(self, now_s: float) -> None:
        self.bus.send(self._heartbeat)
        self.health.frames_out += 1
        self.health.data_bytes_out += 1
        self._cycles_since_heartbeat = 0
        self._next_heartbeat_s = now_s + self.settings.controller_heartbeat_s

    # -- frames in ----------------------------------------------------------------------

    def _handle(self, msg: can.Message) -> int:
        """Check and take one frame; the joint whose cycle answer it completed, else −1."""
        health = self.health
        if not health.take(msg):  # counted; an error or remote frame goes no further
            return -1
        route = None if msg.is_extended_id else self._routes.get(msg.arbitration_id)
        if route is None:
            health.rejected["unknown-id"] += 1
            cob = msg.arbitration_id
            if not msg.is_extended_id and 0x81 <= cob <= 0x77F and cob & 0x7F:
                health.foreign_nodes.add(cob & 0x7F)
            return -1
        kind, i = route
        data = msg.data
        try:
            if kind == _TPDO1:
                return self._take_tpdo1(i, data)
            if kind == _TPDO2:
                return self._take_tpdo2(i, data)
            if kind == _HEARTBEAT:
                self._take_heartbeat(i, data)
            elif kind == _EMCY:
                self._take_emcy(i, data)
            elif kind == _SDO:
                if len(data) != 8:
                    raise FrameError("dlc", f"SDO response of {len(data)} bytes")
                self._sdo_response[i] = bytes(data)
            else:
                self._take_sync(msg)
            return -1
        except FrameError as error:
            health.rejected[error.kind] += 1
            if error.kind in CORRUPTION_KINDS:
                health.corrupted += 1
            return -1

    def _take_tpdo1(self, i: int, data: bytearray) -> int:
        """Drive ``i``'s TPDO1: its statusword always; in a cycle's answer window (once) its
        position and torque too. Returns ``i`` when the drive's answer is complete, else −1."""
        values = self._tpdo1[i].decode(data)
        state = state_of(values[0])
        if state is None:
            raise FrameError("value", f"TPDO1 statusword 0x{values[0]:04X} is no CiA 402 state")
        self._take_state(i, values[0], state)
        if not self._first_in_window(self._tpdo1_in, i):
            return -1
        self._position_raw[i] = values[1]
        if self._torque_actual:
            self._torque_raw[i] = values[2]
        self._tpdo1_in[i] = True
        return i if self._tpdo2_in[i] else -1

    def _take_tpdo2(self, i: int, data: bytearray) -> int:
        """Drive ``i``'s TPDO2 (velocity actual), in a cycle's answer window and once. Returns
        ``i`` when the drive's answer is complete, else −1."""
        codec = self._tpdo2[i]
        assert codec is not None
        (velocity,) = codec.decode(data)
        if not self._first_in_window(self._tpdo2_in, i):
            return -1
        self._velocity_raw[i] = velocity
        self._tpdo2_in[i] = True
        return i if self._tpdo1_in[i] else -1

    def _first_in_window(self, answered: list[bool], i: int) -> bool:
        """Whether a TPDO of drive ``i`` is this cycle's answer (``answered``: which drives sent
        that TPDO since the SYNC): outside the answer window it is stale, a second one in it
        repeated; either is counted and not taken."""
        if not self._collecting:
            self.health.rejected["stale"] += 1
            return False
        if answered[i]:
            self.health.rejected["repeated"] += 1
            return False
        return True

    def _take_heartbeat(self, i: int, data: bytearray) -> None:
        """Drive ``i``'s heartbeat: when it was heard and its NMT state; a boot-up after
        configuration means the drive reset itself (a fault)."""
        state_byte = decode_heartbeat(data)
        self._heartbeat_s[i] = self.clock()
        self._nmt[i] = state_byte
        if state_byte == NmtState.BOOT_UP and self._configured:
            self._rebooted[i] = True
            self.fault_reported = True

    def _take_emcy(self, i: int, data: bytearray) -> None:
        """Drive ``i``'s EMCY: an error code is a fault until an error-reset EMCY clears it."""
        emcy = decode_emcy(data)
        if emcy.is_reset:
            self._emcy[i] = None
        else:
            self._emcy[i] = emcy
            self.fault_reported = True

    def _take_state(self, i: int, word: int, state: State) -> None:
        self._statusword[i] = word
        self._state[i] = state
        if state in FAULT_STATES:
            self.fault_reported = True
        elif self._running and state is not State.OPERATION_ENABLED:
            self._left[i] = True
            self.fault_reported = True

    @property
    def heartbeat_timeout_s(self) -> float:
        """How long a drive's heartbeat may be missing on the monotonic clock [s]: the rig's
        ``drive_heartbeat_timeout_s``; in lockstep at least ``lockstep_wall_watchdog_s``, since
        a host stall there stalls both ends and is no drive's silence (as the drives' own
        watchdog judges a lockstep controller)."""
        timeout = self.settings.drive_heartbeat_timeout_s
        if self.rig.timing == "lockstep":
            return max(timeout, self.rig.emulator.lockstep_wall_watchdog_s)
        return timeout

    def _check_heartbeats(self, now_s: float) -> None:
        timeout = self.heartbeat_timeout_s
        for i, seen in enumerate(self._heartbeat_s):
            if seen is not None and not self._lost[i] and now_s - seen > timeout:
                self._lost[i] = True
                self.fault_reported = True

    # -- SDO on the raw bus ---------------------------------------------------------------

    def _transfer(self, i: int, request: bytes, index: int, subindex: int, deadline_s: float) -> bytes:
        """One expedited SDO transfer with drive ``i``, frames taken and heartbeats produced
        meanwhile."""
        node = self.rig.joints[i].node_id
        self._sdo_response[i] = None
        self.bus.send(can.Message(arbitration_id=FunctionCode.SDO_RX + node, is_extended_id=False, data=request))
        self.health.frames_out += 1
        self.health.data_bytes_out += 8
        timeout = min(self.settings.sdo_timeout_s, max(0.0, deadline_s - self.clock()))
        end = self.clock() + max(timeout, POLL_S)
        while self._sdo_response[i] is None:
            now = self.clock()
            if now >= self._next_heartbeat_s:
                self._send_heartbeat(now)
            if now >= end:
                raise DriveError(
                    f"{self._name(i)}: no SDO answer for {object_name(index, subindex)} within {timeout:g} s"
                )
            msg = self.bus.recv(min(end - now, POLL_S))
            if msg is not None:
                self._handle(msg)
        response, self._sdo_response[i] = self._sdo_response[i], None
        assert response is not None
        try:
            return sdo_client.parse_response(response, index, subindex)
        except sdo_client.SdoAborted as error:
            raise DriveError(
                f"{self._name(i)}: SDO access to {object_name(index, subindex)} refused, abort {abort_text(error.code)}"
            ) from None
        except FrameError as error:
            raise DriveError(f"{self._name(i)}: bad SDO answer for {object_name(index, subindex)}: {error}") from None

    def _sdo_write(self, i: int, index: int, value: int, data: bytes, deadline_s: float) -> None:
        self._transfer(i, sdo_client.download_request(index, 0, data), index, 0, deadline_s)

    def _read_state(self, i: int, timeout_s: float) -> State | None:
        """The statusword over SDO, taken as the drive's state."""
        data = self._transfer(
            i, sdo_client.upload_request(Obj.STATUSWORD, 0), Obj.STATUSWORD, 0, self.clock() + max(timeout_s, POLL_S)
        )
        if len(data) != 2:
            raise DriveError(f"{self._name(i)}: statusword of {len(data)} bytes")
        word = _U16.unpack(data)[0]
        state = state_of(word)
        if state is not None:
            self._take_state(i, word, state)
        return state

    def _wait(self, seconds: float) -> None:
        """Take frames (and produce heartbeats) for ``seconds``."""
        self.idle(seconds)

    # -- between runs and for status ------------------------------------------------------

    def idle(self, duration_s: float) -> None:
        """Take every frame for ``duration_s`` [s]; the controller's heartbeat on the clock;
        the drives' heartbeats monitored."""
        end = self.clock() + duration_s
        while True:
            now = self.clock()
            if now >= self._next_heartbeat_s and self._configured:
                self._send_heartbeat(now)
            if now >= end:
                break
            msg = self.bus.recv(min(end - now, self.settings.controller_heartbeat_s))
            if msg is not None:
                self._handle(msg)
        self._check_heartbeats(self.clock())

    def close(self) -> None:
        """Stop the kernel's periodic SYNC, if it runs, and drop its task."""
        self._stop_kernel_sync()
        self._sync_task = None

    def discard_pending(self, max_frames: int = 4096) -> int:
        """Take the frames already received, without waiting."""
        taken = 0
        while taken < max_frames and (msg := self.bus.recv(0.0)) is not None:
            self._handle(msg)
            taken += 1
        return taken

    def forget_statuses(self) -> None:
        """Forget the drives' last statuswords (waits wait for fresh ones)."""
        self._statusword = [None] * len(self.rig.joints)
        self._state = [None] * len(self.rig.joints)

    def _name(self, i: int) -> str:
        joint = self.rig.joints[i]
        return f"drive node {joint.node_id} ({joint.name})"

    def _fault_text(self, i: int) -> str:
        reasons = []
        if self._emcy[i] is not None:
            reasons.append(self._emcy[i].describe())  # type: ignore[union-attr]
        if self._lost[i]:
            reasons.append(f"heartbeat lost (none for {self.heartbeat_timeout_s:g} s)")
        if self._rebooted[i]:
            reasons.append("the drive booted again (boot-up frame) during operation")
        if self._left[i]:
            state = self._state[i]
            reasons.append(f"left operation enabled ({state.value if state else 'unknown'})")
        if self._state[i] in FAULT_STATES and not reasons:
            reasons.append(self._state[i].value)  # type: ignore[union-attr]
        return "; ".join(reasons) if reasons else "none"

    def _in_fault(self, i: int) -> bool:
        return (
            self._state[i] in FAULT_STATES
            or self._emcy[i] is not None
            or self._lost[i]
            or self._rebooted[i]
            or self._left[i]
        )

    def drive_status(self) -> list[DriveStatus]:
        """Every drive as last seen (statusword, EMCY, heartbeat)."""
        statuses = []
        for i, joint in enumerate(self.rig.joints):
            state = self._state[i]
            seen = state is not None or self._heartbeat_s[i] is not None
            emcy = self._emcy[i]
            current = None
            if self._torque_actual and state is not None:
                rated = self.settings.joints[i].rated_torque_nm
                current = self._torque_raw[i] * 1e-3 * rated / joint.torque_constant_nm_per_a
            statuses.append(
                DriveStatus(
                    joint.node_id,
                    joint.name,
                    seen,
                    state.value if state is not None else "unknown",
                    state is State.OPERATION_ENABLED,
                    self._in_fault(i),
                    self._fault_text(i),
                    emcy.code if emcy is not None else 0,
                    current,
                )
            )
        return statuses

    def drive_faults(self) -> list[str]:
        """One line per drive in fault, naming node, joint and why (EMCY named from CiA 301/402)."""
        return [
            f"{self._name(i)} fault: {self._fault_text(i)}" for i in range(len(self.rig.joints)) if self._in_fault(i)
        ]
