"""``hil drives scan`` for CiA 402 over CANopen: listen for boot-ups, heartbeats and EMCYs, then
read each node's identity by expedited SDO upload. Nothing is commanded: no NMT command, no SDO
download, no PDO.

What is read, per node
    0x1000 device type (profile 402 in its low 16 bits), 0x1018 sub 1..4 identity (vendor,
    product, revision, serial), and of a CiA 402 device 0x6502 supported modes (cyclic
    synchronous torque, bit 9), 0x6076 rated torque, 0x6041 statusword (the power state) and
    0x603F error code: what :func:`drivers.cia402.configure.configure_drives` checks against
    the rig, so that a scan that matches means configure's checks pass.
Which nodes
    Every node whose boot-up, heartbeat or EMCY was heard within ``listen_s``, and the rig's
    nodes (a drive with 0x1017 = 0 sends no heartbeat, and its boot-up may be long past). With
    ``probe``, also every other node id 1..127: one upload of 0x1000 to each at once, then the
    rest of the objects of those that answered.
The NMT state
    Only a heartbeat says it (SDO works in PRE-OPERATIONAL and OPERATIONAL alike); a node
    that sent none is reported ``no heartbeat``.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Callable

import can

from drivers.cia402 import sdo_client
from drivers.cia402.codec import FrameError, decode_heartbeat
from drivers.cia402.emcy import Emcy, decode_emcy, error_name
from drivers.cia402.objects import (
    PROFILE_402,
    SUPPORTED_MODE_CST_BIT,
    FunctionCode,
    NmtState,
    Obj,
    abort_text,
    object_name,
)
from drivers.cia402.settings import Cia402Settings, JointCia402
from drivers.cia402.states import FAULT_STATES, state_of
from drivers.scan import FoundDrive, Seen, compare_with_rig, listen

if TYPE_CHECKING:
    from drivers.rig import JointDrive, Rig

PROTOCOL = "cia402"
#: SDO answer timeout without a rig (a rig gives ``[drive] sdo_timeout_s``) [s].
DEFAULT_SDO_TIMEOUT_S = 0.3
#: Node ids of CANopen.
NODE_IDS = range(1, 128)

_IDENTITY = (("vendor id", 1), ("product code", 2), ("revision", 3), ("serial number", 4))
#: The CiA 402 objects read of a device whose type says profile 402.
_PROFILE_OBJECTS = ((Obj.SUPPORTED_MODES, 0), (Obj.RATED_TORQUE, 0), (Obj.STATUSWORD, 0), (Obj.ERROR_CODE, 0))

_NMT_NAMES = {
    int(NmtState.BOOT_UP): "boot-up",
    int(NmtState.STOPPED): "stopped",
    int(NmtState.OPERATIONAL): "operational",
    int(NmtState.PRE_OPERATIONAL): "pre-operational",
}


class _Listener:
    """Takes every frame: heartbeats, boot-ups and EMCYs of any node, SDO answers."""

    def __init__(self) -> None:
        self.nmt: dict[int, int] = {}
        self.booted: set[int] = set()
        self.emcy: dict[int, Emcy] = {}
        self.answers: dict[int, bytes] = {}

    def take(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        cob_id, data = msg.arbitration_id, bytes(msg.data)
        try:
            if FunctionCode.HEARTBEAT < cob_id <= FunctionCode.HEARTBEAT + 127:
                node = cob_id - FunctionCode.HEARTBEAT
                state = decode_heartbeat(data)
                if state == NmtState.BOOT_UP:
                    self.booted.add(node)
                    state = NmtState.PRE_OPERATIONAL  # a boot-up leaves the node pre-operational
                self.nmt[node] = state
            elif FunctionCode.EMCY < cob_id <= FunctionCode.EMCY + 127:
                self.emcy[cob_id - FunctionCode.EMCY] = decode_emcy(data)
            elif FunctionCode.SDO_TX < cob_id <= FunctionCode.SDO_TX + 127 and len(data) == 8:
                self.answers[cob_id - FunctionCode.SDO_TX] = data
        except FrameError:
            pass  # a damaged frame, or another protocol's under this id: not a CANopen node's word


def _request(bus: can.BusABC, node: int, index: int, subindex: int) -> None:
    bus.send(
        can.Message(
            arbitration_id=FunctionCode.SDO_RX + node,
            is_extended_id=False,
            data=sdo_client.upload_request(index, subindex),
        )
    )


def _upload(
    bus: can.BusABC,
    heard: _Listener,
    node: int,
    index: int,
    subindex: int,
    timeout_s: float,
    clock: Callable[[], float],
) -> int | str:
    """The unsigned value of (index, sub) of ``node``, or why there is none (one line)."""
    heard.answers.pop(node, None)
    _request(bus, node, index, subindex)
    deadline = clock() + timeout_s
    while clock() < deadline:
        listen(bus, deadline - clock(), heard.take, clock, until=lambda: node in heard.answers)
        data = heard.answers.pop(node, None)
        if data is None:
            break
        try:
            value = sdo_client.parse_response(data, index, subindex)
        except sdo_client.SdoAborted as abort:
            return f"SDO abort 0x{abort.code:08X} ({abort_text(abort.code)})"
        except FrameError:
            continue  # an answer to someone else's request: keep waiting
        return int.from_bytes(value, "little")
    return f"no SDO answer within {timeout_s:g} s"


def _read_node(
    bus: can.BusABC,
    heard: _Listener,
    node: int,
    timeout_s: float,
    clock: Callable[[], float],
    device_type: int | str | None = None,
) -> dict[str, int | str]:
    values: dict[str, int | str] = {}
    values["device_type"] = (
        device_type if device_type is not None else _upload(bus, heard, node, Obj.DEVICE_TYPE, 0, timeout_s, clock)
    )
    if isinstance(values["device_type"], str) and values["device_type"].startswith("no SDO answer"):
        return values  # no SDO server there (a controller's heartbeat, a dead node): ask no more
    for name, sub in _IDENTITY:
        values[name] = _upload(bus, heard, node, Obj.IDENTITY, sub, timeout_s, clock)
    device = values["device_type"]
    if isinstance(device, int) and device & 0xFFFF == PROFILE_402:
        for index, sub in _PROFILE_OBJECTS:
            values[Obj(index).name.lower()] = _upload(bus, heard, node, index, sub, timeout_s, clock)
    return values


def _hex(value: int | str | None) -> str:
    return f"0x{value:08X}" if isinstance(value, int) else "?"


def _seen(node: int, heard: _Listener, values: dict[str, int | str]) -> Seen:
    nmt = heard.nmt.get(node)
    parts = ["no heartbeat" if nmt is None else _NMT_NAMES.get(nmt, f"NMT 0x{nmt:02X}")]
    word = values.get("statusword")
    power = state_of(word) if isinstance(word, int) else None
    if power is not None:
        parts.append(power.value)
    device = values.get("device_type")
    if isinstance(device, str):
        identity = device
    else:
        identity = (
            f"type {_hex(device)}, vendor {_hex(values.get('vendor id'))}, product "
            f"{_hex(values.get('product code'))}, revision {_hex(values.get('revision'))}, serial "
            f"{values.get('serial number') if isinstance(values.get('serial number'), int) else '?'}"
        )
    faults = []
    if power in FAULT_STATES:
        code = values.get("error_code")
        faults.append(
            f"{power.value}" + (f", error code 0x{code:04X} {error_name(code)}" if isinstance(code, int) else "")
        )
    emcy = heard.emcy.get(node)
    if emcy is not None and not emcy.is_reset:
        faults.append(f"last {emcy.describe()}")
    details: dict[str, object] = {
        "nmt": None if nmt is None else _NMT_NAMES.get(nmt, nmt),
        "boot_up": node in heard.booted,
        **{key.replace(" ", "_"): value for key, value in values.items()},
    }
    if power is not None:
        details["power_state"] = power.value
    return Seen(", ".join(parts), identity, "; ".join(faults) or "none", dict(details))


def _probe_device_types(
    bus: can.BusABC, heard: _Listener, silent: list[int], timeout_s: float, clock: Callable[[], float]
) -> dict[int, int | str]:
    """The device type 0x1000 of each node of ``silent`` that answers, or its abort (one line),
    by node id: one upload request to each at once, then one answer window for the whole bus."""
    for node in silent:
        _request(bus, node, Obj.DEVICE_TYPE, 0)
    answered: dict[int, int | str] = {}

    def collect(msg: can.Message) -> None:
        heard.take(msg)
        for node, data in list(heard.answers.items()):
            try:
                answered[node] = int.from_bytes(sdo_client.parse_response(data, Obj.DEVICE_TYPE, 0), "little")
            except sdo_client.SdoAborted as abort:
                answered[node] = f"SDO abort 0x{abort.code:08X} ({abort_text(abort.code)})"
            except FrameError:
                pass
            del heard.answers[node]

    listen(bus, timeout_s, collect, clock)
    return answered


def scan(
    bus: can.BusABC,
    rig: "Rig | None",
    listen_s: float,
    probe: bool = False,
    clock: Callable[[], float] = time.monotonic,
) -> list[FoundDrive]:
    """The CANopen nodes on ``bus`` (see the module docstring), next to ``rig``'s drives.

    Parameters
    ----------
    bus
        Any python-can bus (no receive filters needed).
    rig
        The rig to compare with, or None.
    listen_s
        How long to listen for boot-ups, heartbeats and EMCYs first [s].
    probe
        Also ask every silent node id 1..127 for its device type.
    clock
        Monotonic clock [s].

    Returns
    -------
    list of FoundDrive
        See :func:`drivers.scan.compare_with_rig`; a mismatch names each object that differs.
    """
    settings = rig.drive.settings if rig is not None else None
    timeout_s = settings.sdo_timeout_s if isinstance(settings, Cia402Settings) else DEFAULT_SDO_TIMEOUT_S
    heard = _Listener()
    listen(bus, listen_s, heard.take, clock)
    nodes = set(heard.nmt) | set(heard.emcy) | ({j.node_id for j in rig.joints} if rig is not None else set())
    types: dict[int, int | str] = {}
    if probe:
        types = _probe_device_types(bus, heard, [n for n in NODE_IDS if n not in nodes], timeout_s, clock)
        nodes |= set(types)
    seen: dict[int, Seen] = {}
    for node in sorted(nodes):
        values = _read_node(bus, heard, node, timeout_s, clock, types.get(node))
        answered_sdo = not (isinstance(values["device_type"], str) and values["device_type"].startswith("no SDO"))
        if answered_sdo or node in heard.nmt or node in heard.emcy:
            seen[node] = _seen(node, heard, values)

    def differences(index: int, joint: "JointDrive", what: Seen) -> list[str]:
        if not isinstance(settings, Cia402Settings):
            return [f"the rig's protocol is {rig.drive.protocol if rig is not None else '?'}, not cia402"]
        return _differences(settings.joints[index], what.details)

    return compare_with_rig(PROTOCOL, rig, seen, differences)


def _differences(expected: JointCia402, got: dict[str, Any]) -> list[str]:
    """How the objects read of one node (``got``: :class:`Seen` details) differ from what its
    joint's ``[joints.cia402]`` table expects; empty when configure's checks would pass."""
    device = got.get("device_type")
    if not isinstance(device, int):
        return [f"device type {object_name(Obj.DEVICE_TYPE)}: {device}"]
    wrong = []
    if device & 0xFFFF != PROFILE_402:
        wrong.append(
            f"device type {object_name(Obj.DEVICE_TYPE)} is 0x{device:08X} (profile {device & 0xFFFF}), "
            "not a CiA 402 drive"
        )
    for (name, sub), want in zip(_IDENTITY, expected.identity):
        value = got.get(name.replace(" ", "_"))
        if value != want:
            shown = f"0x{value:08X}" if isinstance(value, int) else str(value)
            wrong.append(f"{name} {object_name(Obj.IDENTITY, sub)} is {shown}, the rig gives 0x{want:08X}")
    modes = got.get("supported_modes")
    if isinstance(modes, int) and not modes & SUPPORTED_MODE_CST_BIT:
        wrong.append(
            f"supported drive modes {object_name(Obj.SUPPORTED_MODES)} 0x{modes:08X} lack cyclic "
            "synchronous torque (bit 9)"
        )
    rated = got.get("rated_torque")
    if rated is not None and rated != expected.rated_torque_mnm:
        wrong.append(
            f"rated torque {object_name(Obj.RATED_TORQUE)} is {rated} mN·m, the rig gives "
            f"{expected.rated_torque_mnm} mN·m"
        )
    return wrong
