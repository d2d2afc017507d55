"""A DBC of a cia402 rig's wire: every frame the controller and its drives exchange, from the
rig's settings and PDO mapping, with the joint-unit scaling where the rig defines one.

The cyclic path decodes with its own ``struct`` codec (:mod:`drivers.cia402.codec`); this
module writes the same layout as DBC text, so that a candump of the bus can be read by a tool
that shares no code with the controller (cantools, SavvyCAN, a vendor's bus monitor): a second,
independent view of the wire. The text is written here by hand, not by cantools, so a cantools
decode of it checks this module as well as the codec.

Frames, per drive ``n`` (CiA 301 predefined connection set)
    ============  ==============  ==========================================================
    frame         COB-ID          signals (scaling)
    ============  ==============  ==========================================================
    SYNC          sync_cob_id     none, or ``counter`` (1..sync_counter_overflow)
    NMT           0x000           ``command``, ``node`` (0: every node)
    RPDO1         0x200 + n       ``controlword``; ``target_torque``: ‰ of 0x6076 → joint N·m
    TPDO1         0x180 + n       ``statusword``; ``position_actual``: motor increments →
                                  joint rad; [``torque_actual``: ‰ → joint N·m]
    TPDO2         0x280 + n       ``velocity_actual``: increments/s → joint rad/s (only with
                                  ``velocity_source = "drive"``)
    EMCY          0x080 + n       ``error_code`` (named), ``error_register``, ``manufacturer``
    HEARTBEAT     0x700 + n       ``nmt_state`` (boot-up, stopped, operational, pre-operational)
    SDO_TX/RX     0x580/0x600+n   ``command``, ``index``, ``subindex``, ``data`` (the
                                  initiate/expedited layout; a segment's bytes read as if it were)
    HEARTBEAT     0x700 + c       the controller's (``controller_node_id``)
    ============  ==============  ==========================================================

Scaling (DBC: physical = raw · factor + offset)
    position: ``direction / counts_per_rad`` rad per increment, offset ``home_rad − direction ·
    home_count / counts_per_rad``: the joint angle :meth:`drivers.rig.Joint.joint_rad` gives
    (before 32-bit unwrapping, which a DBC cannot do). Torque: ``direction · gear_ratio ·
    rated_torque_nm / 1000`` joint N·m per ‰ (the drive's torque is motor side). A signal's raw
    value (cantools ``decode(..., scaling=False)``) is the object's value on the wire.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from drivers.cia402.codec import (
    CONTROLWORD,
    POSITION_ACTUAL,
    STATUSWORD,
    TARGET_TORQUE,
    TORQUE_ACTUAL,
    VELOCITY_ACTUAL,
    DriveMapping,
    MappedObject,
    PdoLayout,
    rig_mappings,
)
from drivers.cia402.emcy import EMCY_DLC, ERROR_CODES
from drivers.cia402.objects import FunctionCode, NmtCommand, NmtState
from drivers.cia402.settings import Cia402Settings
from drivers.cia402.states import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
)

if TYPE_CHECKING:
    from drivers.rig import JointDrive, Rig

__all__ = ["DbcSignal", "DbcFrame", "rig_frames", "rig_dbc", "format_dbc", "CONTROLLER_NODE"]

#: The controller's name in the DBC's node list.
CONTROLLER_NODE = "Controller"

#: Controlword values the controller writes (CiA 402 Table 28), as a value table.
CONTROLWORD_CHOICES: dict[int, str] = {
    CW_DISABLE_VOLTAGE: "disable_voltage",
    CW_QUICK_STOP: "quick_stop",
    CW_SHUTDOWN: "shutdown",
    CW_SWITCH_ON: "switch_on",
    CW_ENABLE_OPERATION: "enable_operation",
    CW_FAULT_RESET: "fault_reset",
}
NMT_STATE_CHOICES: dict[int, str] = {int(s): s.name.lower() for s in NmtState}
NMT_COMMAND_CHOICES: dict[int, str] = {int(c): c.name.lower() for c in NmtCommand}


@dataclass(frozen=True)
class DbcSignal:
    """One signal, little-endian (Intel), as a DBC ``SG_`` line.

    Attributes
    ----------
    name
        Signal name (an identifier).
    start_bit, bits
        Position of its least significant bit and its length [bits].
    signed
        Two's complement.
    factor, offset
        physical = raw · factor + offset.
    unit
        Unit of the physical value (ASCII).
    comment
        What it is (a ``CM_ SG_`` line); empty for none.
    choices
        Raw value → name (a ``VAL_`` line); empty for none.
    """

    name: str
    start_bit: int
    bits: int
    signed: bool = False
    factor: float = 1.0
    offset: float = 0.0
    unit: str = ""
    comment: str = ""
    choices: dict[int, str] = field(default_factory=dict)

    @property
    def raw_range(self) -> tuple[int, int]:
        """The smallest and largest raw value."""
        if self.signed:
            return -(1 << (self.bits - 1)), (1 << (self.bits - 1)) - 1
        return 0, (1 << self.bits) - 1

    @property
    def physical_range(self) -> tuple[float, float]:
        """The smallest and largest physical value (a negative factor swaps the ends)."""
        low, high = (raw * self.factor + self.offset for raw in self.raw_range)
        return (low, high) if low <= high else (high, low)


@dataclass(frozen=True)
class DbcFrame:
    """One frame, as a DBC ``BO_`` block.

    Attributes
    ----------
    name
        Message name (an identifier, unique in the file).
    frame_id
        11-bit COB-ID.
    dlc
        Length [bytes].
    sender, receivers
        Node names.
    signals
        In bit order.
    comment
        What it is (a ``CM_ BO_`` line).
    """

    name: str
    frame_id: int
    dlc: int
    sender: str
    receivers: tuple[str, ...]
    signals: tuple[DbcSignal, ...]
    comment: str = ""


def _identifier(name: str) -> str:
    """``name`` as a DBC identifier (letters, digits, underscores; not starting with a digit)."""
    text = re.sub(r"\W", "_", name)
    return f"N_{text}" if not text or text[0].isdigit() else text


def _pdo_signals(layout: PdoLayout, joint: "JointDrive", rated_torque_nm: float) -> tuple[DbcSignal, ...]:
    """The signals of one PDO of the cyclic mapping, in mapping order, scaled to joint units."""
    rad_per_count = joint.direction / joint.counts_per_rad
    nm_per_permille = joint.direction * joint.gear_ratio * rated_torque_nm / 1000.0
    known: dict[MappedObject, tuple[str, float, float, str, str, dict[int, str]]] = {
        CONTROLWORD: ("controlword", 1.0, 0.0, "", "0x6040", CONTROLWORD_CHOICES),
        STATUSWORD: ("statusword", 1.0, 0.0, "", "0x6041 (the CiA 402 state is in bits 0-3, 5, 6)", {}),
        TARGET_TORQUE: (
            "target_torque",
            nm_per_permille,
            0.0,
            "Nm",
            f"0x6071, raw in per mille of rated torque 0x6076 ({rated_torque_nm * 1000:g} mNm, motor side); "
            f"physical: joint torque",
            {},
        ),
        TORQUE_ACTUAL: (
            "torque_actual",
            nm_per_permille,
            0.0,
            "Nm",
            "0x6077, raw in per mille of rated torque; physical: joint torque",
            {},
        ),
        POSITION_ACTUAL: (
            "position_actual",
            rad_per_count,
            joint.home_rad - joint.home_count * rad_per_count,
            "rad",
            f"0x6064, raw in motor increments ({joint.counts_per_rad:.6g} per joint rad, home count "
            f"{joint.home_count}); physical: joint angle before 32-bit unwrapping",
            {},
        ),
        VELOCITY_ACTUAL: (
            "velocity_actual",
            rad_per_count,
            0.0,
            "rad/s",
            "0x606C, raw in motor increments/s; physical: joint velocity",
            {},
        ),
    }
    signals = []
    start = 0
    for obj in layout.objects:
        name, factor, offset, unit, comment, choices = known[obj]
        signals.append(DbcSignal(name, start, obj.bits, obj.signed, factor, offset, unit, comment, choices))
        start += obj.bits
    return tuple(signals)


def _controller_frames(settings: Cia402Settings, drives: tuple[str, ...]) -> list[DbcFrame]:
    """The frames the controller sends to every drive: NMT, SYNC and its own heartbeat."""
    c = CONTROLLER_NODE
    counter = settings.sync_counter_overflow
    sync_signals = (DbcSignal("counter", 0, 8, comment=f"1..{counter}, 0x1019"),) if counter else ()
    return [
        DbcFrame(
            "NMT",
            FunctionCode.NMT,
            2,
            c,
            drives,
            (
                DbcSignal("command", 0, 8, comment="NMT command specifier", choices=NMT_COMMAND_CHOICES),
                DbcSignal("node", 8, 8, comment="addressed node id, 0: every node"),
            ),
            "NMT module control",
        ),
        DbcFrame(
            "SYNC",
            settings.sync_cob_id,
            1 if counter else 0,
            c,
            drives,
            sync_signals,
            "SYNC: every drive latches its TPDOs and applies the RPDOs received since the last one",
        ),
        DbcFrame(
            f"HEARTBEAT_{c}",
            FunctionCode.HEARTBEAT + settings.controller_node_id,
            1,
            c,
            drives,
            (DbcSignal("nmt_state", 0, 8, choices=NMT_STATE_CHOICES),),
            "the controller's heartbeat, consumed by the drives (0x1016) as their watchdog",
        ),
    ]


def _pdo_frames(joint: "JointDrive", drive: str, mapping: DriveMapping, rated_torque_nm: float) -> list[DbcFrame]:
    """One drive's cyclic frames: the RPDOs the controller sends, then the TPDOs it answers with."""
    c = CONTROLLER_NODE
    n = joint.node_id
    rpdos = [
        DbcFrame(
            f"{layout.name}_{drive}",
            layout.cob_id,
            layout.dlc,
            c,
            (drive,),
            _pdo_signals(layout, joint, rated_torque_nm),
            f"{layout.name} of node {n}, synchronous: acts at the next SYNC",
        )
        for layout in mapping.rpdos
    ]
    tpdos = [
        DbcFrame(
            f"{layout.name}_{drive}",
            layout.cob_id,
            layout.dlc,
            drive,
            (c,),
            _pdo_signals(layout, joint, rated_torque_nm),
            f"{layout.name} of node {n}, answers every SYNC",
        )
        for layout in mapping.tpdos
    ]
    return rpdos + tpdos


def _service_frames(n: int, drive: str) -> list[DbcFrame]:
    """One drive's acyclic frames: its EMCY, the SDO pair to and from it, its heartbeat."""
    c = CONTROLLER_NODE
    emcy = (
        DbcSignal(
            "error_code",
            0,
            16,
            comment="CiA 301 / 402 error code (0x603F); 0: error reset",
            choices={code: _identifier(text) for code, text in ERROR_CODES.items()},
        ),
        DbcSignal("error_register", 16, 8, comment="0x1001"),
        DbcSignal("manufacturer", 24, 40, comment="manufacturer-specific error field"),
    )
    sdo = (
        DbcSignal("command", 0, 8, comment="SDO command specifier"),
        DbcSignal("index", 8, 16, comment="object index (initiate and expedited frames)"),
        DbcSignal("subindex", 24, 8),
        DbcSignal("data", 32, 32, comment="expedited data, size or abort code"),
    )
    return [
        DbcFrame(f"EMCY_{drive}", FunctionCode.EMCY + n, EMCY_DLC, drive, (c,), emcy, f"emergency of node {n}"),
        DbcFrame(f"SDO_TX_{drive}", FunctionCode.SDO_TX + n, 8, drive, (c,), sdo, f"SDO server to client of node {n}"),
        DbcFrame(f"SDO_RX_{drive}", FunctionCode.SDO_RX + n, 8, c, (drive,), sdo, f"SDO client to server of node {n}"),
        DbcFrame(
            f"HEARTBEAT_{drive}",
            FunctionCode.HEARTBEAT + n,
            1,
            drive,
            (c,),
            (DbcSignal("nmt_state", 0, 8, choices=NMT_STATE_CHOICES),),
            f"heartbeat (0x1017) or boot-up of node {n}",
        ),
    ]


def rig_frames(rig: "Rig") -> tuple[DbcFrame, ...]:
    """Every frame of ``rig``'s cia402 bus, in COB-ID order.

    Raises
    ------
    ValueError
        For a rig that is not on cia402 (naming it and its protocol).
    """
    settings = rig.drive.settings
    if not isinstance(settings, Cia402Settings):
        raise ValueError(
            f"rig {rig.name} ({rig.path}): drive protocol {rig.drive.protocol!r}, not cia402: no CiA 402 DBC"
        )
    drives = tuple(_identifier(joint.name) for joint in rig.joints)
    frames = _controller_frames(settings, drives)
    for joint, drive, mapping, own in zip(rig.joints, drives, rig_mappings(rig), settings.joints):
        frames += _pdo_frames(joint, drive, mapping, own.rated_torque_nm)
        frames += _service_frames(joint.node_id, drive)
    return tuple(sorted(frames, key=lambda f: f.frame_id))


def _number(value: float) -> str:
    """A factor, offset or bound in DBC text, exact (``repr``), integers without ``.0``."""
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e15 else repr(float(value))


def _quoted(text: str) -> str:
    return '"' + text.replace("\\", "/").replace('"', "'") + '"'


def format_dbc(frames: tuple[DbcFrame, ...], nodes: tuple[str, ...], version: str = "") -> str:
    """DBC text of ``frames`` between ``nodes``."""
    lines = [
        f"VERSION {_quoted(version)}",
        "",
        "",
        "NS_ :",
        "\tCM_",
        "\tVAL_",
        "",
        "BS_:",
        "",
        f"BU_: {' '.join(nodes)}",
        "",
        "",
    ]
    comments: list[str] = []
    values: list[str] = []
    for frame in frames:
        lines.append(f"BO_ {frame.frame_id} {frame.name}: {frame.dlc} {frame.sender}")
        receivers = ",".join(frame.receivers) or "Vector__XXX"
        for s in frame.signals:
            low, high = s.physical_range
            lines.append(
                f" SG_ {s.name} : {s.start_bit}|{s.bits}@1{'-' if s.signed else '+'} ({_number(s.factor)},{_number(s.offset)}) "
                f"[{_number(low)}|{_number(high)}] {_quoted(s.unit)} {receivers}"
            )
            if s.comment:
                comments.append(f"CM_ SG_ {frame.frame_id} {s.name} {_quoted(s.comment)};")
            if s.choices:
                table = " ".join(f"{raw} {_quoted(name)}" for raw, name in sorted(s.choices.items()))
                values.append(f"VAL_ {frame.frame_id} {s.name} {table} ;")
        lines.append("")
        if frame.comment:
            comments.append(f"CM_ BO_ {frame.frame_id} {_quoted(frame.comment)};")
    lines.append("")
    return "\n".join(lines + comments + [""] + values) + "\n"


def rig_dbc(rig: "Rig") -> str:
    """The DBC text of ``rig``'s cia402 bus (:func:`rig_frames`).

    Raises
    ------
    ValueError
        For a rig that is not on cia402.
    """
    frames = rig_frames(rig)
    nodes = (CONTROLLER_NODE, *(_identifier(joint.name) for joint in rig.joints))
    return format_dbc(frames, nodes, f"hil cia402 rig {rig.name}")
