"""Worst-case load of the drive bus of a rig, from the frame table in ``hil_drive.dbc``.

Per control period the controller sends one SYNC and one CURRENT_CMD per joint, and every drive
answers each SYNC with one ENCODER (and one VELOCITY where the rig's ``velocity_source`` is
``drive``); every drive also sends a STATUS every ``status_period_s``.
DRIVE_CONTROL is sent only on a state change and is listed at 0 frames/s. Each frame is counted
at its worst-case length with bit stuffing, so the load is an upper bound.

The DBC is read with a small regular expression, not with cantools, which is a test dependency
only (the tests check this reading against cantools' through the codec lengths).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from drivers.interface import FrameRate
from drivers.protocol import DBC_PATH, FunctionCode, frame_id
from drivers.registry import protocol
from drivers.rig import Rig

#: A message line of a DBC file: ``BO_ <id> <name>: <dlc> <sender>``.
_MESSAGE_LINE = re.compile(r"^BO_\s+(\d+)\s+(\w+)\s*:\s*(\d+)\s+(\w+)", re.MULTILINE)

#: The load above which ``hil bus-load`` fails by default [fraction of the bit rate]. Half the
#: bus leaves room for retransmissions after errors and for event frames (STATUS, DRIVE_CONTROL).
DEFAULT_MAX_LOAD = 0.5


@dataclass(frozen=True)
class DbcMessage:
    """One ``BO_`` line of the DBC: id as declared (node 1), name, data length [bytes], sender."""

    frame_id: int
    name: str
    dlc: int
    sender: str


def read_dbc_messages(path: Path = DBC_PATH) -> dict[str, DbcMessage]:
    """The messages of a DBC file by name, in file order.

    Raises
    ------
    ValueError
        When the file declares no message, a name twice, or a DLC above 8 (classic CAN).
    """
    messages: dict[str, DbcMessage] = {}
    for match in _MESSAGE_LINE.finditer(path.read_text()):
        message = DbcMessage(int(match[1]), match[2], int(match[3]), match[4])
        if message.name in messages:
            raise ValueError(f"{path}: message {message.name} declared twice")
        if message.dlc > 8:
            raise ValueError(f"{path}: message {message.name} has DLC {message.dlc}, above 8 (classic CAN)")
        messages[message.name] = message
    if not messages:
        raise ValueError(f"{path}: no BO_ message lines")
    return messages


def worst_case_frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case length [bits] of a classic CAN data frame with an 11-bit id and ``dlc`` data bytes.

    Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability analysis: refuted,
    revisited and revised", Real-Time Systems 35(3), 239-272 (2007), with g = 34 for 11-bit ids: of the
    47 bits of overhead, 34 (SOF, id, RTR, IDE, r0, DLC, CRC) plus the 8n data bits are subject to
    stuffing, at worst one stuff bit per 4 after the first; the remaining 13 (CRC delimiter, ACK,
    EOF and the 3-bit interframe space) are not::

        bits = 8n + 47 + floor((34 + 8n − 1) / 4)

    So 55 bits for n = 0 up to 135 bits for n = 8. A 29-bit id (``extended``) has 67 bits of
    overhead of which 54 are stuffed: ``8n + 67 + floor((54 + 8n − 1) / 4)``. A remote frame
    is counted as a data frame with n = 0.

    Raises
    ------
    ValueError
        Unless 0 ≤ ``dlc`` ≤ 8.
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"DLC {dlc} outside 0..8 (classic CAN)")
    if extended:
        return 8 * dlc + 67 + (54 + 8 * dlc - 1) // 4
    return 8 * dlc + 47 + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True)
class FrameLoad:
    """One message's share of the bus.

    Attributes
    ----------
    name
        Message name in the DBC.
    frame_ids
        The 11-bit ids it is sent under on this rig (one per drive, or SYNC's one).
    dlc
        Data length [bytes].
    frame_bits
        Worst-case length of one frame [bits], interframe space included.
    frames_per_s
        Frames of this message per second, all ids together [1/s].
    bits_per_s
        ``frame_bits · frames_per_s`` [bit/s].
    load
        ``bits_per_s`` over the bit rate [fraction of the bus].
    """

    name: str
    frame_ids: tuple[int, ...]
    dlc: int
    frame_bits: int
    frames_per_s: float
    bits_per_s: float
    load: float


@dataclass(frozen=True)
class BusLoad:
    """The worst-case periodic load of a rig's bus.

    Attributes
    ----------
    rig
        Rig name.
    bitrate_bit_s
        Bus bit rate [bit/s].
    period_s
        Control period [s].
    frames
        One entry per DBC message, in file order.
    bits_per_s
        Sum over the frames [bit/s].
    load
        ``bits_per_s`` over the bit rate [fraction of the bus].
    """

    rig: str
    bitrate_bit_s: int
    period_s: float
    frames: tuple[FrameLoad, ...]
    bits_per_s: float
    load: float


def bus_load(rig: Rig, dbc_path: Path = DBC_PATH) -> BusLoad:
    """The worst-case periodic load of ``rig``'s bus.

    Raises
    ------
    ValueError
        When a DBC message is no function code of the protocol, or its declared id is not that
        code for node 1 (SYNC: no node).
    """
    messages = read_dbc_messages(dbc_path)
    nodes = [joint.node_id for joint in rig.joints]
    cycle_hz = 1.0 / rig.period_s
    rates_hz = {
        FunctionCode.SYNC: cycle_hz,  # the whole bus, once per period
        FunctionCode.CURRENT_CMD: cycle_hz,  # per drive
        FunctionCode.ENCODER: cycle_hz,  # per drive, one answer per SYNC
        FunctionCode.STATUS: 1.0 / rig.status_period_s,  # per drive, periodic part only
        FunctionCode.DRIVE_CONTROL: 0.0,  # on state changes only
        FunctionCode.VELOCITY: cycle_hz if rig.velocity_source == "drive" else 0.0,  # per drive, if it reports
    }
    frames = []
    for message in messages.values():
        try:
            code = FunctionCode[message.name]
        except KeyError:
            raise ValueError(f"{dbc_path}: message {message.name} is no function code of the protocol") from None
        declared_node = 0 if code == FunctionCode.SYNC else 1
        if message.frame_id != frame_id(code, declared_node):
            raise ValueError(
                f"{dbc_path}: {message.name} declared as id 0x{message.frame_id:03X}, "
                f"expected 0x{frame_id(code, declared_node):03X}"
            )
        ids = (frame_id(code, 0),) if code == FunctionCode.SYNC else tuple(frame_id(code, n) for n in nodes)
        bits = worst_case_frame_bits(message.dlc)
        per_s = rates_hz[code] * len(ids)
        frames.append(
            FrameLoad(message.name, ids, message.dlc, bits, per_s, bits * per_s, bits * per_s / rig.bus.bitrate_bit_s)
        )
    total = sum(frame.bits_per_s for frame in frames)
    return BusLoad(rig.name, rig.bus.bitrate_bit_s, rig.period_s, tuple(frames), total, total / rig.bus.bitrate_bit_s)


def hil_drive_frame_rates(rig: Rig, dbc_path: Path = DBC_PATH) -> list[FrameRate]:
    """hil-drive's frames on ``rig``'s bus, from the DBC (see :func:`bus_load`)."""
    senders = {"SYNC": "controller", "CURRENT_CMD": "controller", "DRIVE_CONTROL": "controller"}
    return [
        FrameRate(
            frame.name, senders.get(frame.name, "drive"), frame.dlc, frame.frames_per_s, frame_ids=frame.frame_ids
        )
        for frame in bus_load(rig, dbc_path).frames
    ]


def rig_bus_load(rig: Rig) -> BusLoad:
    """The worst-case periodic load of ``rig``'s bus under its protocol (the frames its
    :meth:`drivers.interface.DriveBus.frame_rates` lists)."""
    frames = []
    for rate in protocol(rig.drive.protocol).controller_class().frame_rates(rig):
        bits = worst_case_frame_bits(0 if rate.remote else rate.dlc, rate.extended)
        frames.append(
            FrameLoad(
                rate.name,
                rate.frame_ids,
                rate.dlc,
                bits,
                rate.per_second,
                bits * rate.per_second,
                bits * rate.per_second / rig.bus.bitrate_bit_s,
            )
        )
    total = sum(frame.bits_per_s for frame in frames)
    return BusLoad(rig.name, rig.bus.bitrate_bit_s, rig.period_s, tuple(frames), total, total / rig.bus.bitrate_bit_s)
