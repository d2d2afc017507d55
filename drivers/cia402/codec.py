"""The cyclic path's own codec: SYNC, PDOs of a mapping, heartbeat, NMT — pure ``struct``.

canopen's PDO objects (``canopen.pdo.base``) decode through per-variable Python objects and
callbacks on a Notifier thread, tens of microseconds per frame; here a PDO is one precompiled
:class:`struct.Struct` of its mapped objects (:class:`PdoLayout`), checked byte for byte
against canopen's encoding of the same map in the tests. Every decoder takes any bytes and
either returns or raises :class:`FrameError` (kind ``dlc`` or ``value``); nothing else.

The rig's cyclic mapping (:func:`cyclic_mapping`), per drive:

========  =============  ===============================================================
PDO       COB-ID         objects (bits)
========  =============  ===============================================================
RPDO1     0x200 + node   controlword 0x6040 (16), target torque 0x6071 (16) — 4 bytes
TPDO1     0x180 + node   statusword 0x6041 (16), position actual 0x6064 (32)
                         [, torque actual 0x6077 (16) with ``torque_actual``] — 6 / 8 bytes
TPDO2     0x280 + node   velocity actual 0x606C (32), only where the rig's
                         ``velocity_source`` is ``drive`` — 4 bytes
========  =============  ===============================================================

All synchronous (transmission type 1): TPDOs answer every SYNC, RPDOs take effect at the next.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

from drivers.cia402.objects import FunctionCode, NmtState, Obj

if TYPE_CHECKING:
    from drivers.rig import Rig

__all__ = [
    "FrameError",
    "MappedObject",
    "PdoLayout",
    "PdoCodec",
    "DriveMapping",
    "cyclic_mapping",
    "encode_sync",
    "decode_sync",
    "encode_heartbeat",
    "decode_heartbeat",
    "encode_nmt",
    "decode_nmt",
    "codec_cases",
    "wrap_int32",
]

#: Rejected-frame kinds of the cia402 protocol (``BusHealth.rejected``).
FRAME_ERROR_KINDS = (
    "error-frame",
    "unknown-id",
    "remote",
    "extended",
    "dlc",
    "value",
    "stale",
    "repeated",
    "unsolicited",
)
#: Of those, the kinds that mean a frame was damaged (``BusHealth.corrupted``).
CORRUPTION_KINDS = frozenset(("dlc", "value"))


class FrameError(ValueError):
    """A frame that must not be acted on.

    Parameters
    ----------
    kind
        One of :data:`FRAME_ERROR_KINDS`.
    message
        What was wrong.
    """

    def __init__(self, kind: str, message: str) -> None:
        self.kind = kind
        super().__init__(message)


@dataclass(frozen=True)
class MappedObject:
    """One object mapped into a PDO: index, sub-index, length [bits], signedness."""

    index: int
    subindex: int
    bits: int
    signed: bool

    @property
    def entry(self) -> int:
        """The mapping entry as written to 0x16xx / 0x1Axx: index << 16 | sub << 8 | bits."""
        return self.index << 16 | self.subindex << 8 | self.bits


#: The objects of the cyclic mapping, with their EDS types (the tests check them against it).
CONTROLWORD = MappedObject(Obj.CONTROLWORD, 0, 16, False)
TARGET_TORQUE = MappedObject(Obj.TARGET_TORQUE, 0, 16, True)
STATUSWORD = MappedObject(Obj.STATUSWORD, 0, 16, False)
POSITION_ACTUAL = MappedObject(Obj.POSITION_ACTUAL, 0, 32, True)
VELOCITY_ACTUAL = MappedObject(Obj.VELOCITY_ACTUAL, 0, 32, True)
TORQUE_ACTUAL = MappedObject(Obj.TORQUE_ACTUAL, 0, 16, True)

_FORMATS = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h", (32, False): "I", (32, True): "i"}


def struct_format(objects: tuple[MappedObject, ...]) -> str:
    """The little-endian ``struct`` format of a PDO of ``objects``.

    Raises
    ------
    ValueError
        An object whose length is not 8, 16 or 32 bits, or more than 64 bits in all.
    """
    if sum(o.bits for o in objects) > 64:
        raise ValueError(f"{sum(o.bits for o in objects)} bits mapped: a PDO carries at most 64")
    try:
        return "<" + "".join(_FORMATS[o.bits, o.signed] for o in objects)
    except KeyError:
        raise ValueError("only 8-, 16- and 32-bit objects are mapped") from None


@dataclass(frozen=True)
class PdoLayout:
    """One PDO: its name, COB-ID and mapped objects, in order."""

    name: str
    cob_id: int
    objects: tuple[MappedObject, ...]

    @property
    def dlc(self) -> int:
        """Its length [bytes]."""
        return sum(o.bits for o in self.objects) // 8


class PdoCodec:
    """Encode and decode one :class:`PdoLayout` (pure; one ``struct.Struct``)."""

    def __init__(self, layout: PdoLayout) -> None:
        self.layout = layout
        self.cob_id = layout.cob_id
        self.dlc = layout.dlc
        self._struct = struct.Struct(struct_format(layout.objects))
        self._pack = self._struct.pack
        self._unpack = self._struct.unpack

    def encode(self, *values: int) -> bytes:
        """The payload of ``values``, one per mapped object.

        Raises
        ------
        FrameError
            ``value``: a value outside its object's range or not an integer.
        """
        try:
            return self._pack(*values)
        except struct.error as error:
            raise FrameError("value", f"{self.layout.name}: {error}") from None

    def decode(self, data: bytes | bytearray) -> tuple[int, ...]:
        """The mapped objects' values of a payload.

        Raises
        ------
        FrameError
            ``dlc``: a payload of another length than the mapping's.
        """
        if len(data) != self.dlc:
            raise FrameError("dlc", f"{self.layout.name} of {len(data)} bytes, the mapping gives {self.dlc}")
        return self._unpack(data)


@dataclass(frozen=True)
class DriveMapping:
    """One drive's cyclic PDOs: the RPDOs the controller sends, the TPDOs it answers each SYNC with."""

    node: int
    rpdos: tuple[PdoLayout, ...]
    tpdos: tuple[PdoLayout, ...]


def cyclic_mapping(node: int, velocity: bool, torque_actual: bool) -> DriveMapping:
    """The mapping of drive ``node`` (the table in the module docstring).

    Parameters
    ----------
    node
        Node id.
    velocity
        Whether TPDO2 carries velocity actual (the rig's ``velocity_source = "drive"``).
    torque_actual
        Whether TPDO1 also carries torque actual.
    """
    tpdo1 = (STATUSWORD, POSITION_ACTUAL) + ((TORQUE_ACTUAL,) if torque_actual else ())
    tpdos = [PdoLayout("TPDO1", FunctionCode.TPDO1 + node, tpdo1)]
    if velocity:
        tpdos.append(PdoLayout("TPDO2", FunctionCode.TPDO2 + node, (VELOCITY_ACTUAL,)))
    return DriveMapping(
        node, (PdoLayout("RPDO1", FunctionCode.RPDO1 + node, (CONTROLWORD, TARGET_TORQUE)),), tuple(tpdos)
    )


def rig_mappings(rig: "Rig") -> tuple[DriveMapping, ...]:
    """Every drive's mapping in ``rig`` (its settings say whether torque actual is sent)."""
    torque_actual = bool(getattr(rig.drive.settings, "torque_actual", False))
    velocity = rig.velocity_source == "drive"
    return tuple(cyclic_mapping(joint.node_id, velocity, torque_actual) for joint in rig.joints)


def wrap_int32(value: int) -> int:
    """``value`` modulo 2**32, as a signed 32-bit integer (how a position counter wraps)."""
    return (value + 0x8000_0000) % 0x1_0000_0000 - 0x8000_0000


# -- SYNC ---------------------------------------------------------------------------------

_EMPTY = b""


def encode_sync(counter: int | None = None) -> bytes:
    """SYNC payload: empty, or the counter byte (1..240, CiA 301 with 0x1019 > 1)."""
    return _EMPTY if counter is None else bytes((counter,))


def decode_sync(data: bytes | bytearray) -> int | None:
    """The SYNC counter, None for a SYNC without one.

    Raises
    ------
    FrameError
        ``dlc`` for more than one byte; ``value`` for a counter outside 1..240.
    """
    length = len(data)
    if length == 0:
        return None
    if length != 1:
        raise FrameError("dlc", f"SYNC of {length} bytes, expected 0 or 1")
    counter = data[0]
    if not 1 <= counter <= 240:
        raise FrameError("value", f"SYNC counter {counter} outside 1..240")
    return counter


# -- heartbeat and NMT --------------------------------------------------------------------

_NMT_STATES = frozenset(int(s) for s in NmtState)


def encode_heartbeat(state: int) -> bytes:
    """A heartbeat (or boot-up, state 0) payload."""
    return bytes((state,))


def decode_heartbeat(data: bytes | bytearray) -> int:
    """The NMT state a heartbeat reports (:class:`~drivers.cia402.objects.NmtState` value).

    Raises
    ------
    FrameError
        ``dlc`` unless one byte; ``value`` for a state that does not exist.
    """
    if len(data) != 1:
        raise FrameError("dlc", f"heartbeat of {len(data)} bytes, expected 1")
    state = data[0]
    if state not in _NMT_STATES:
        raise FrameError("value", f"heartbeat state 0x{state:02X} is no NMT state")
    return state


def encode_nmt(command: int, node: int) -> bytes:
    """An NMT command payload (``node`` 0: every node)."""
    return bytes((command, node))


def decode_nmt(data: bytes | bytearray) -> tuple[int, int]:
    """(command, node) of an NMT payload.

    Raises
    ------
    FrameError
        ``dlc`` unless two bytes; ``value`` for a node above 127.
    """
    if len(data) != 2:
        raise FrameError("dlc", f"NMT command of {len(data)} bytes, expected 2")
    if data[1] > 127:
        raise FrameError("value", f"NMT command for node {data[1]}")
    return data[0], data[1]


# -- hil bench codec ------------------------------------------------------------------------


def codec_cases(
    rig_or_mapping: "Rig | DriveMapping",
) -> dict[tuple[str, str], tuple[Callable[..., Any], tuple[Any, ...]]]:
    """(frame, ``encode`` | ``decode``) → (function, arguments) for every cyclic frame, in the
    shape of :func:`hil.benchmarks.codec.codec_cases` (for ``hil bench codec``).

    Parameters
    ----------
    rig_or_mapping
        A rig (its first drive's mapping) or one drive's :class:`DriveMapping`.
    """
    from drivers.cia402.emcy import decode_emcy, encode_emcy
    from drivers.cia402.states import state_of

    mapping = rig_or_mapping if isinstance(rig_or_mapping, DriveMapping) else rig_mappings(rig_or_mapping)[0]
    cases: dict[tuple[str, str], tuple[Callable[..., Any], tuple[Any, ...]]] = {
        ("SYNC", "encode"): (encode_sync, ()),
        ("SYNC", "decode"): (decode_sync, (encode_sync(),)),
        ("SYNC+counter", "encode"): (encode_sync, (17,)),
        ("SYNC+counter", "decode"): (decode_sync, (encode_sync(17),)),
        ("HEARTBEAT", "encode"): (encode_heartbeat, (NmtState.OPERATIONAL,)),
        ("HEARTBEAT", "decode"): (decode_heartbeat, (b"\x05",)),
        ("EMCY", "encode"): (encode_emcy, (0x8130, 0x11)),
        ("EMCY", "decode"): (decode_emcy, (encode_emcy(0x8130, 0x11),)),
        ("statusword", "decode"): (state_of, (0x1237,)),
    }
    samples: dict[int, int] = {
        Obj.CONTROLWORD: 0x000F,
        Obj.TARGET_TORQUE: -1234,
        Obj.STATUSWORD: 0x1237,
        Obj.POSITION_ACTUAL: -123456789,
        Obj.VELOCITY_ACTUAL: 98765,
        Obj.TORQUE_ACTUAL: 321,
    }
    for layout in mapping.rpdos + mapping.tpdos:
        codec = PdoCodec(layout)
        values = tuple(samples.get(o.index, 0) for o in layout.objects)
        cases[layout.name, "encode"] = (codec.encode, values)
        cases[layout.name, "decode"] = (codec.decode, (codec.encode(*values),))
    return cases
