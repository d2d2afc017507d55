"""One emulated CiA 402 drive: NMT, SDO server, PDOs as configured over SDO, the power state
machine, heartbeat producer and consumer, EMCY, the encoder — pure logic, no bus, no clock.

Every method that may answer returns the frames to send as ``(cob_id, payload)``; every time
it needs is passed in [s] (``now_s`` monotonic, ``plant_s`` plant time).

NMT
    INITIALISING until :meth:`Cia402Slave.power_on` (boot-up frame) → PRE-OPERATIONAL;
    start → OPERATIONAL, stop → STOPPED, enter pre-operational; reset node (every object back
    to its default, the power state machine to SWITCH ON DISABLED, boot-up) and reset
    communication (objects 0x1000-0x1FFF). SDOs are served in PRE-OPERATIONAL and
    OPERATIONAL, PDOs only in OPERATIONAL; a STOPPED drive sends its heartbeat only.
PDOs
    Two RPDOs and two TPDOs, each with the communication (COB-ID, transmission type) and
    mapping the master writes over SDO, by CiA 301's rules: a mapping is changed only while
    the PDO is not valid (COB-ID bit 31) and its count is 0; writing the count checks every
    entry (object exists, mappable, readable for a TPDO / writable for an RPDO, its full
    length, at most 64 bits). TPDOs of transmission type 0..240 answer every n-th SYNC.
    **Synchronous RPDOs (type 0..240) are buffered and take effect at the next SYNC**
    (:meth:`Cia402Slave.on_sync` applies them after the plant integrated the period under the
    torque in force, before latching), event-driven ones (254, 255) at once.
Power state machine
    :mod:`drivers.cia402.states`'s tables. Torque only in OPERATION ENABLED and mode 10
    (CST): target torque 0x6071 [‰ of rated torque 0x6076] saturated at max torque 0x6072.
    Quick stop zeroes the torque at once (no deceleration is modelled); with quick-stop
    options 5-8 the drive stays in QUICK STOP ACTIVE, otherwise goes on to SWITCH ON DISABLED.
Heartbeat consumer (the drive-side watchdog)
    0x1016 sub 1 = node << 16 | time [ms]; monitoring starts at the first heartbeat of that
    node. In OPERATION ENABLED a silence that long is a heartbeat event: the reaction of the
    abort connection option 0x6007 (1 fault, 2 disable voltage, 3 quick stop; 0 none), with
    EMCY 0x8130. Lockstep passes plant time too, and the silence is judged on plant time
    (heartbeats come every few SYNCs) and on the wall clock against the lockstep wall
    watchdog; realtime on the wall clock only. Leaving OPERATIONAL while OPERATION ENABLED
    has the same reaction.
Faults
    Entering FAULT zeroes the torque, sets 0x603F / 0x1001 and queues an EMCY (sent unless
    STOPPED); a fault reset sends EMCY 0x0000. An internal trip (:meth:`Cia402Slave.trip_internal`)
    survives reset node: the protection is latched until a fault reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path
from typing import Any, Callable

from canopen.objectdictionary.datatypes import SIGNED_TYPES

from drivers.cia402.codec import FRAME_ERROR_KINDS, FrameError, MappedObject, PdoCodec, PdoLayout, wrap_int32
from drivers.cia402.dictionary import ObjectStore
from drivers.cia402.emcy import EmcyCode, encode_emcy, error_name, register_for
from drivers.cia402.objects import (
    MODE_CST,
    PDO_NOT_VALID,
    TRANSMISSION_SYNC_MAX,
    FunctionCode,
    NmtCommand,
    NmtState,
    Obj,
    SdoAbort,
)
from drivers.cia402.sdo_server import SdoAbortError, SdoServer
from drivers.cia402.settings import JointCia402
from drivers.cia402.states import FAULT_STATES, QUICK_STOP_STAYS, State, next_state, statusword
from drivers.encoder_faults import EncoderFaults
from drivers.rig import JointDrive

#: Slack on watchdog comparisons [s] (plant time is a multiple of the period).
WATCHDOG_SLACK_S = 1e-9
_INT32_MAX = 2**31 - 1

Frame = tuple[int, bytes]

_RPDO_COMM = (Obj.RPDO1_COMM, Obj.RPDO2_COMM)
_RPDO_MAP = (Obj.RPDO1_MAP, Obj.RPDO2_MAP)
_TPDO_COMM = (Obj.TPDO1_COMM, Obj.TPDO2_COMM)
_TPDO_MAP = (Obj.TPDO1_MAP, Obj.TPDO2_MAP)
_PDO_OBJECTS = frozenset(int(o) for o in _RPDO_COMM + _RPDO_MAP + _TPDO_COMM + _TPDO_MAP)
_MAP_OF_COMM = {int(c): int(m) for c, m in zip(_RPDO_COMM + _TPDO_COMM, _RPDO_MAP + _TPDO_MAP)}
_COMM_OF_MAP = {m: c for c, m in _MAP_OF_COMM.items()}

# The per-cycle objects' keys as plain ints (an IntEnum member costs an attribute lookup and
# a slower hash on every access).
_K_POSITION = (int(Obj.POSITION_ACTUAL), 0)
_K_VELOCITY = (int(Obj.VELOCITY_ACTUAL), 0)
_K_STATUSWORD = (int(Obj.STATUSWORD), 0)
_K_TORQUE_ACTUAL = (int(Obj.TORQUE_ACTUAL), 0)
_K_MODES_DISPLAY = (int(Obj.MODES_DISPLAY), 0)
_K_MODES = (int(Obj.MODES_OF_OPERATION), 0)
_K_TARGET_TORQUE = (int(Obj.TARGET_TORQUE), 0)
_K_MAX_TORQUE = (int(Obj.MAX_TORQUE), 0)
_K_RATED_TORQUE = (int(Obj.RATED_TORQUE), 0)
_CONTROLWORD = int(Obj.CONTROLWORD)
_TARGET_TORQUE = int(Obj.TARGET_TORQUE)
_MAX_TORQUE = int(Obj.MAX_TORQUE)
_MODES_OF_OPERATION = int(Obj.MODES_OF_OPERATION)
_OPERATION_ENABLED = State.OPERATION_ENABLED
_FAULT = State.FAULT
_QUICK_STOP_ACTIVE = State.QUICK_STOP_ACTIVE
_OPERATIONAL = NmtState.OPERATIONAL
_INF = math.inf
#: statusword's answers so far, by (state, internal limit, mode): a pure function of a tiny domain.
_STATUSWORD: dict[tuple[State, bool, int], int] = {}
_SILENT_NMT = (None, NmtState.STOPPED)
#: next_state's answers so far (a pure function of a small domain: the cyclic controlword repeats).
_NEXT_STATE: dict[tuple[State, int, int], State] = {}
_NEXT_STATE_MAX = 4096


def _gather(keys: tuple[tuple[int, int], ...]) -> Callable[[dict[tuple[int, int], Any]], tuple[Any, ...]]:
    """The values of ``keys`` from a dictionary's values, as a tuple."""
    if len(keys) <= 1:  # itemgetter of one key gives the value, of none is an error
        return lambda values: tuple(values[key] for key in keys)
    return itemgetter(*keys)


@dataclass
class _Pdo:
    """One PDO as configured now."""

    codec: PdoCodec
    keys: tuple[tuple[int, int], ...]
    transmission: int
    synchronous: bool
    syncs: int = 0  # SYNCs since it was last sent (TPDO)
    #: (min, max) of each mapped object (the EDS's limits, None: none), resolved once.
    limits: tuple[tuple[Any, Any], ...] = ()
    #: (position, min, max) of the mapped objects that have a limit (an RPDO's checks).
    checks: tuple[tuple[int, Any, Any], ...] = ()
    #: The mapped objects' values as a tuple, from the dictionary's values (a TPDO's latch).
    gather: Callable[[dict[tuple[int, int], Any]], tuple[Any, ...]] = field(default=tuple)


class Cia402Slave:
    """One drive.

    Parameters
    ----------
    joint
        The joint's drive and scaling.
    identity
        Its identity and rated torque (what it reports in 0x1018 and 0x6076).
    eds_path
        Its EDS.
    wall_watchdog_s
        Lockstep: the heartbeat consumer's limit on the wall clock; None: the consumer time.

    Attributes
    ----------
    state
        The power state.
    nmt
        The NMT state (None while initialising).
    rejected
        Frames of this node refused, by kind.
    watchdog_due_s
        The wall-clock instant [s] from which :meth:`check_watchdog` judges the consumer's
        silence late (inf while not monitoring); it trips only in OPERATION ENABLED.
    encoder_faults
        The stuck or slipped sensor the fault schedule injects: from the next SYNC on, a
        frozen encoder repeats the count of that reading; a shift adds to 0x6064.
    """

    def __init__(
        self, joint: JointDrive, identity: JointCia402, eds_path: Path, wall_watchdog_s: float | None = None
    ) -> None:
        self.joint = joint
        self.node = joint.node_id
        overrides: dict[tuple[int, int], Any] = {
            (Obj.IDENTITY, sub): value for sub, value in enumerate(identity.identity, 1)
        }
        overrides[Obj.RATED_TORQUE, 0] = identity.rated_torque_mnm
        self.store = ObjectStore(eds_path, self.node, overrides)
        self.store.hook = self._written
        self.sdo = SdoServer(self.store.read, self.store.write)
        self.wall_watchdog_s = wall_watchdog_s
        self.rejected: dict[str, int] = dict.fromkeys(FRAME_ERROR_KINDS, 0)
        self.nmt: NmtState | None = None
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.fault = "none"
        self.error_code = 0
        self._latched_internal = False
        self._controlword = 0
        self._pending: list[Frame] = []
        self._torque_nm = 0.0
        self._limited = False
        self._next_heartbeat_s: float | None = None
        self._consumer: tuple[int, float] | None = None  # (node, time [s]) of 0x1016 sub 1
        self._fed: tuple[float, float] | None = None  # (wall, plant) of its last heartbeat
        # The consumer as numbers check_watchdog compares at once (inf: not monitoring).
        self.watchdog_due_s = _INF
        self._fed_plant_s = _INF
        self._plant_limit_s = _INF
        self._steady: tuple[State, int] | None = None  # (state, word) a repeated word leaves as it is
        self._buffered: list[tuple[_Pdo, tuple[int, ...]]] = []
        self._rpdos: dict[int, _Pdo] = {}
        self._tpdos: list[_Pdo] = []
        self._sync_tpdos: list[_Pdo] = []
        self.encoder_faults: EncoderFaults[int] = EncoderFaults(f"drive node {self.node}")
        self.refused_commands = 0
        self._heartbeat_written = False
        self._reset_application()

    # -- what the emulator reads ---------------------------------------------------------

    @property
    def enabled(self) -> bool:
        """OPERATION ENABLED."""
        return self.state is State.OPERATION_ENABLED

    @property
    def in_fault(self) -> bool:
        """FAULT (or its reaction)."""
        return self.state in FAULT_STATES

    @property
    def watchdog_tripped(self) -> bool:
        """Whether it is in FAULT by its heartbeat consumer (EMCY 0x8130: the controller's
        heartbeat lost)."""
        return self.state in FAULT_STATES and self.error_code == EmcyCode.HEARTBEAT

    @property
    def torque_nm(self) -> float:
        """The joint torque applied [N·m]."""
        return self._torque_nm

    @property
    def rpdo_cob_ids(self) -> frozenset[int]:
        """The COB-IDs of its valid RPDOs."""
        return frozenset(self._rpdos)

    def takes_rpdo(self, cob_id: int) -> bool:
        """Whether ``cob_id`` is one of its valid RPDOs (:attr:`rpdo_cob_ids` without the set)."""
        return cob_id in self._rpdos

    def summary(self) -> dict[str, Any]:
        """Its state as plain data."""
        return {
            "joint": self.joint.name,
            "node": self.node,
            "nmt": "initialising" if self.nmt is None else self.nmt.name.lower().replace("_", "-"),
            "state": self.state.value,
            "fault": self.fault,
            "error_code": self.error_code,
            "torque_nm": self._torque_nm,
            "rejected_frames": dict(self.rejected),
            "sdo_aborts": {f"0x{code:08X}": n for code, n in self.sdo.aborts.items()},
            "refused_commands": self.refused_commands,
        }

    # -- NMT -----------------------------------------------------------------------------

    def power_on(self, now_s: float) -> list[Frame]:
        """Initialisation done: the boot-up frame, PRE-OPERATIONAL."""
        return self._boot(now_s)

    def _boot(self, now_s: float) -> list[Frame]:
        self.nmt = NmtState.PRE_OPERATIONAL
        self._restart_heartbeat(now_s)
        self._pending.clear()
        return [(FunctionCode.HEARTBEAT + self.node, bytes((NmtState.BOOT_UP,)))]

    def on_nmt(self, command: int, now_s: float) -> list[Frame]:
        """An NMT command for this node (or all)."""
        if self.nmt is None:
            return []
        if command == NmtCommand.RESET_NODE:
            self.store.reset(0x0000, 0xFFFF)
            self._reset_application()
            self._rebuild_pdos()
            return self._boot(now_s)
        if command == NmtCommand.RESET_COMMUNICATION:
            self._leave_operational()
            self.store.reset(0x1000, 0x1FFF)
            self._rebuild_pdos()
            self._configure_heartbeats()
            return self._boot(now_s)
        if command == NmtCommand.START:
            self.nmt = NmtState.OPERATIONAL
        elif command == NmtCommand.STOP:
            self._leave_operational()
            self.nmt = NmtState.STOPPED
        elif command == NmtCommand.ENTER_PRE_OPERATIONAL:
            self._leave_operational()
            self.nmt = NmtState.PRE_OPERATIONAL
        else:
            self.rejected["value"] += 1
        return self.take_pending()

    def _leave_operational(self) -> None:
        if self.nmt is NmtState.OPERATIONAL and self.state is State.OPERATION_ENABLED:
            self._abort_connection("NMT state change")
        self._buffered.clear()

    def _reset_application(self) -> None:
        self._buffered.clear()
        self._controlword = 0
        if self._latched_internal:
            self._enter(State.FAULT)
        else:
            self.state = State.SWITCH_ON_DISABLED
            self.fault, self.error_code = "none", 0
            self._torque_nm, self._limited = 0.0, False
        self._configure_heartbeats()
        self._rebuild_pdos()

    # -- heartbeats ----------------------------------------------------------------------

    def _restart_heartbeat(self, now_s: float) -> None:
        period_ms = self.store[Obj.PRODUCER_HEARTBEAT, 0]
        self._next_heartbeat_s = now_s + period_ms * 1e-3 if period_ms else None

    def _configure_heartbeats(self) -> None:
        entry = self.store[Obj.CONSUMER_HEARTBEAT, 1]
        node, ms = (entry >> 16) & 0xFF, entry & 0xFFFF
        self._consumer = (node, ms * 1e-3) if node and ms else None
        self._starve()

    def _starve(self) -> None:
        """Monitoring starts again at the next heartbeat."""
        self._fed = None
        self.watchdog_due_s = self._fed_plant_s = _INF

    def heartbeat_due_s(self) -> float | None:
        """When its next heartbeat is due [s] (None: it produces none)."""
        return None if self.nmt is None else self._next_heartbeat_s

    def heartbeat(self, now_s: float) -> list[Frame]:
        """Its heartbeat when due at ``now_s``."""
        due = self._next_heartbeat_s
        if self.nmt is None or due is None or now_s < due:
            return []
        period = self.store[Obj.PRODUCER_HEARTBEAT, 0] * 1e-3
        self._next_heartbeat_s = due + period if due + period > now_s else now_s + period
        return [(FunctionCode.HEARTBEAT + self.node, bytes((self.nmt,)))]

    def on_heartbeat(self, node: int, now_s: float, plant_s: float) -> None:
        """A heartbeat of ``node`` (the consumer takes its own producer's only)."""
        consumer = self._consumer
        if consumer is not None and node == consumer[0]:
            self._fed = (now_s, plant_s)
            wall = self.wall_watchdog_s
            limit = consumer[1] if wall is None else max(consumer[1], wall)
            self.watchdog_due_s = now_s + limit - WATCHDOG_SLACK_S
            self._fed_plant_s = plant_s
            self._plant_limit_s = consumer[1] - WATCHDOG_SLACK_S

    @property
    def watchdog_deadline_s(self) -> float | None:
        """When the consumer's silence becomes a heartbeat event on the wall clock [s]; None
        unless armed (OPERATION ENABLED and monitoring)."""
        if self._consumer is None or self._fed is None or self.state is not State.OPERATION_ENABLED:
            return None
        limit = self._consumer[1] if self.wall_watchdog_s is None else max(self._consumer[1], self.wall_watchdog_s)
        return self._fed[0] + limit

    @property
    def watchdog_plant_due_s(self) -> float:
        """The plant time [s] from about which the consumer's silence is late (the heartbeat's
        plant time plus the consumer time less the slack; inf while not monitoring)."""
        return self._fed_plant_s + self._plant_limit_s

    def check_watchdog(self, now_s: float, plant_s: float | None = None) -> bool:
        """Judge the consumer's silence; True when it tripped now (the 0x6007 reaction and an
        EMCY queued: :meth:`take_pending`).

        The silence is late from :attr:`watchdog_due_s` on the wall clock (the heartbeat's
        instant plus the limit, less :data:`WATCHDOG_SLACK_S`; inf while not monitoring) or,
        given ``plant_s``, once the plant time since the heartbeat reaches the consumer time
        less the slack; it trips only in OPERATION ENABLED."""
        if now_s < self.watchdog_due_s and (plant_s is None or plant_s - self._fed_plant_s < self._plant_limit_s):
            return False  # not late (or not monitoring)
        if self._fed is None or self._consumer is None or self.state is not _OPERATION_ENABLED:
            return False  # not armed (watchdog_deadline_s is None)
        self._starve()
        self._abort_connection("controller heartbeat lost")
        return True

    def _abort_connection(self, why: str) -> None:
        option = self.store[Obj.ABORT_CONNECTION, 0]
        if option == 1:
            self._enter(State.FAULT, EmcyCode.HEARTBEAT, why)
        elif option == 2:
            self._set_state(State.SWITCH_ON_DISABLED)
        elif option == 3:
            self._quick_stop()

    # -- faults --------------------------------------------------------------------------

    def _enter(self, state: State, code: int = EmcyCode.DEVICE_HARDWARE, why: str = "") -> None:
        self.state = state
        self._torque_nm, self._limited = 0.0, False
        if state is State.FAULT:
            self.error_code = int(code)
            self.fault = why or error_name(code)
            self.store[Obj.ERROR_CODE, 0] = int(code)
            self.store[Obj.ERROR_REGISTER, 0] = register_for(code)
            self._pending.append((FunctionCode.EMCY + self.node, encode_emcy(code, register_for(code))))

    def trip_internal(self) -> bool:
        """Its own protection trips (device hardware, EMCY 0x5000); True when it entered FAULT
        now. Latched: it survives reset node until a fault reset."""
        self._latched_internal = True
        if self.in_fault:
            return False
        self._enter(State.FAULT, EmcyCode.DEVICE_HARDWARE, "internal protection (device hardware)")
        return True

    def take_pending(self) -> list[Frame]:
        """EMCYs queued since the last call (none while STOPPED: they are dropped)."""
        if not self._pending:
            return []
        frames, self._pending = self._pending, []
        return [] if self.nmt in _SILENT_NMT else frames

    # -- power state machine -------------------------------------------------------------

    def _set_state(self, state: State) -> None:
        if state is self.state:
            return
        if self.state is State.FAULT and state is State.SWITCH_ON_DISABLED:  # fault reset (15)
            self._latched_internal = False
            self.fault, self.error_code = "none", 0
            self.store[Obj.ERROR_CODE, 0] = 0
            self.store[Obj.ERROR_REGISTER, 0] = 0
            self._pending.append((FunctionCode.EMCY + self.node, encode_emcy(0, 0)))
        self.state = state
        if state is State.QUICK_STOP_ACTIVE:
            self._quick_stop()
        self._apply_torque()

    def _quick_stop(self) -> None:
        self.state = State.QUICK_STOP_ACTIVE
        self._torque_nm, self._limited = 0.0, False
        if self.store[Obj.QUICK_STOP_OPTION, 0] not in QUICK_STOP_STAYS:
            self.state = State.SWITCH_ON_DISABLED  # stopped at once: transition 12 on its own

    def _on_controlword(self, word: int) -> None:
        previous, self._controlword = self._controlword, word
        state = self.state
        if word == previous and self._steady is not None and self._steady[0] is state and self._steady[1] == word:
            return  # the cyclic word repeated, and it left this state as it was last time
        key = (state, previous, word)
        target = _NEXT_STATE.get(key)
        if target is None:  # next_state is pure: each (state, previous, word) is computed once
            target = next_state(*key)
            if len(_NEXT_STATE) < _NEXT_STATE_MAX:  # arbitrary words (bad input) do not grow it
                _NEXT_STATE[key] = target
        # next_state is pure, so a repeated word that leaves a state as it is does so every
        # time: nothing to do next time (but in FAULT it counts as refused, and QUICK STOP
        # ACTIVE runs the quick stop again, whose option may have changed).
        self._steady = (
            (state, word)
            if (word == previous and target is state and state is not _FAULT and state is not _QUICK_STOP_ACTIVE)
            else None
        )
        if target is self.state and self.state is State.FAULT and word & 0x0F:
            self.refused_commands += 1  # enable while in fault
        if target is State.QUICK_STOP_ACTIVE:
            self._quick_stop()
            return
        self._set_state(target)

    def _apply_torque(self) -> None:
        values = self.store.values
        if self.state is not _OPERATION_ENABLED or values[_K_MODES] != MODE_CST:
            self._torque_nm, self._limited = 0.0, False
            return
        target = values[_K_TARGET_TORQUE]
        limit = values[_K_MAX_TORQUE]
        applied = max(-limit, min(limit, target))
        self._limited = applied != target
        values[_K_TORQUE_ACTUAL] = applied
        motor_nm = applied * 1e-3 * values[_K_RATED_TORQUE] * 1e-3
        joint = self.joint
        self._torque_nm = joint.direction * joint.gear_ratio * motor_nm

    # -- object writes (SDO and RPDO) ----------------------------------------------------

    def _written(self, index: int, subindex: int, value: Any, old: Any = None) -> None:
        if index == _CONTROLWORD:
            self._on_controlword(value)
        elif index == _TARGET_TORQUE or index == _MAX_TORQUE:
            self._apply_torque()
        elif index == _MODES_OF_OPERATION:
            supported = self.store[Obj.SUPPORTED_MODES, 0]
            if value != 0 and not (value <= 16 and supported >> (value - 1) & 1):
                raise SdoAbortError(SdoAbort.INVALID_VALUE)
            self.store[Obj.MODES_DISPLAY, 0] = value
            self._apply_torque()
        elif index == Obj.PRODUCER_HEARTBEAT:
            self._heartbeat_written = True
        elif index == Obj.CONSUMER_HEARTBEAT:
            self._configure_heartbeats()
        elif index in _PDO_OBJECTS:
            self._pdo_written(index, subindex, value, old)

    def on_sdo(self, data: bytes | bytearray, now_s: float) -> list[Frame]:
        """An SDO request: its response (and any EMCY the write caused)."""
        if self.nmt not in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
            return []
        self._heartbeat_written = False
        self._refresh_statusword()
        response = self.sdo.handle(data)
        if self._heartbeat_written:
            self._restart_heartbeat(now_s)
        frames = [] if response is None else [(FunctionCode.SDO_TX + self.node, response)]
        return frames + self.take_pending()

    # -- PDO configuration ---------------------------------------------------------------

    def _pdo_written(self, index: int, subindex: int, value: int, old: int | None) -> None:
        store = self.store
        if index in _MAP_OF_COMM:  # communication parameter
            if (
                subindex == 1
                and old is not None
                and not old & PDO_NOT_VALID
                and not value & PDO_NOT_VALID
                and (old ^ value) & 0x1FFF_FFFF
            ):
                raise SdoAbortError(SdoAbort.INVALID_VALUE)  # CiA 301: no new id while the PDO is valid
            if subindex == 2 and not (value <= TRANSMISSION_SYNC_MAX or value >= 254):
                raise SdoAbortError(SdoAbort.INVALID_VALUE)
            self._rebuild_pdos()
            return
        comm = _COMM_OF_MAP[index]
        if not store[comm, 1] & PDO_NOT_VALID:
            raise SdoAbortError(SdoAbort.DEVICE_STATE)  # a valid PDO's mapping stays as it is
        if subindex == 0:
            receive = index in (Obj.RPDO1_MAP, Obj.RPDO2_MAP)
            self._layout(index, value, receive)  # raises on a bad mapping
        elif store[index, 0] != 0:
            raise SdoAbortError(SdoAbort.DEVICE_STATE)  # entries change only while the count is 0

    def _layout(self, map_index: int, count: int, receive: bool) -> tuple[MappedObject, ...]:
        objects = []
        for sub in range(1, count + 1):
            entry = self.store[map_index, sub]
            index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
            try:
                var = self.store.variable(index, subindex)
            except SdoAbortError:
                raise SdoAbortError(SdoAbort.NOT_MAPPABLE) from None
            if (
                not var.pdo_mappable
                or not var.fixed_size
                or len(var) != bits
                or bits not in (8, 16, 32)
                or not (var.writable if receive else var.readable)
            ):
                raise SdoAbortError(SdoAbort.NOT_MAPPABLE)
            objects.append(MappedObject(index, subindex, bits, var.data_type in SIGNED_TYPES))
        if sum(o.bits for o in objects) > 64:
            raise SdoAbortError(SdoAbort.PDO_TOO_LONG)
        return tuple(objects)

    def _rebuild_pdos(self) -> None:
        """The PDOs as the objects now say (the counts were checked when written)."""
        self._rpdos = {}
        self._tpdos = []
        self._sync_tpdos = []
        self._buffered.clear()
        for comms, maps, receive in ((_RPDO_COMM, _RPDO_MAP, True), (_TPDO_COMM, _TPDO_MAP, False)):
            for n, (comm, map_index) in enumerate(zip(comms, maps), 1):
                cob = self.store[comm, 1]
                if cob & PDO_NOT_VALID:
                    continue
                try:
                    objects = self._layout(map_index, self.store[map_index, 0], receive)
                except SdoAbortError:
                    continue  # an EDS default that does not map: the PDO stays silent
                name = f"{'RPDO' if receive else 'TPDO'}{n}"
                transmission = self.store[comm, 2]
                keys = tuple((o.index, o.subindex) for o in objects)
                limits = tuple((var.min, var.max) for var in (self.store.variable(*key) for key in keys))
                checks = tuple(
                    (n, low, high) for n, (low, high) in enumerate(limits) if low is not None or high is not None
                )
                pdo = _Pdo(
                    PdoCodec(PdoLayout(name, cob & 0x7FF, objects)),
                    keys,
                    transmission,
                    transmission <= TRANSMISSION_SYNC_MAX,
                    limits=limits,
                    checks=checks,
                    gather=_gather(keys),
                )
                if receive:
                    self._rpdos[cob & 0x7FF] = pdo
                else:
                    self._tpdos.append(pdo)
                    if pdo.synchronous:
                        self._sync_tpdos.append(pdo)

    # -- PDOs ----------------------------------------------------------------------------

    def on_rpdo(self, cob_id: int, data: bytes | bytearray) -> list[Frame]:
        """An RPDO: buffered until the next SYNC (synchronous) or applied now; a payload of
        the wrong length is counted and never acted on."""
        pdo = self._rpdos.get(cob_id)
        if pdo is None or self.nmt is not NmtState.OPERATIONAL:
            return []
        try:
            values = pdo.codec.decode(data)
        except FrameError as error:
            self.rejected[error.kind] += 1
            return []
        if pdo.synchronous:
            self._buffered.append((pdo, values))
            return []
        self._apply_rpdo(pdo, values)
        return self.take_pending()

    def _apply_rpdo(self, pdo: _Pdo, values: tuple[int, ...]) -> None:
        for n, low, high in pdo.checks:
            value = values[n]
            if low is not None and value < low or high is not None and value > high:
                self.rejected["value"] += 1
                return
        objects, written = self.store.values, self._written
        for key, value in zip(pdo.keys, values):
            objects[key] = value
            written(key[0], key[1], value)

    def on_sync(self, q_rad: float, dq_rad_s: float, noise_counts: float) -> list[Frame]:
        """A SYNC: apply the buffered RPDOs (after the plant's period, before the latch),
        latch the encoder and answer with the TPDOs due."""
        if self.nmt is not _OPERATIONAL:
            return []
        if self._buffered:
            buffered, self._buffered = self._buffered, []
            for pdo, values in buffered:
                self._apply_rpdo(pdo, values)
        objects = self.store.values
        objects[_K_POSITION] = self.position_actual(q_rad, noise_counts)
        joint = self.joint
        velocity = round(joint.direction * dq_rad_s * joint.counts_per_rad)
        objects[_K_VELOCITY] = max(-_INT32_MAX - 1, min(_INT32_MAX, velocity))
        self._refresh_statusword()
        frames = self.take_pending() if self._pending else []
        for pdo in self._sync_tpdos:
            pdo.syncs += 1
            if pdo.transmission == 0 or pdo.syncs >= pdo.transmission:
                pdo.syncs = 0
                codec = pdo.codec
                frames.append((codec.cob_id, codec.encode(*pdo.gather(objects))))
        return frames

    def _refresh_statusword(self) -> None:
        """0x6041 (and 0x6077 when not enabled) as the drive is now."""
        values = self.store.values
        state = self.state
        if state is not _OPERATION_ENABLED:
            values[_K_TORQUE_ACTUAL] = 0
        key = (state, self._limited, values[_K_MODES_DISPLAY])
        word = _STATUSWORD.get(key)
        if word is None:
            word = statusword(state, internal_limit=key[1], mode=key[2])
            if len(_STATUSWORD) < _NEXT_STATE_MAX:  # any mode a master writes does not grow it
                _STATUSWORD[key] = word
        values[_K_STATUSWORD] = word

    # -- the encoder ---------------------------------------------------------------------

    def position_actual(self, q_rad: float, noise_counts: float = 0.0) -> int:
        """0x6064 at joint angle ``q_rad``: whole increments from home, plus ``home_count``,
        as a wrapping 32-bit counter (a stuck or slipped sensor as the fault schedule says)."""
        count = wrap_int32(
            math.floor(self.joint.counts_from_home(q_rad) + noise_counts)
            + self.joint.home_count
            + self.encoder_faults.offset_counts
        )
        return self.encoder_faults.hold(count)
