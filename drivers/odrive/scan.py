"""``hil drives scan`` for ODrive CANSimple 0.6: listen for Heartbeats, then ask each axis's
Get_Version by a remote frame. Nothing is commanded.

Every axis sends a Heartbeat (``node << 5 | 0x001``, 8 bytes) every ``heartbeat_msg_rate_ms``
in any state: axis error bits, axis state, procedure result. An RTR of Get_Version (``node << 5
| 0x000``) is a request for data only; its answer carries the protocol, hardware and firmware
versions, which are compared with the rig's ``[drive] fw_version``, ``protocol_version`` and
each joint's ``[joints.odrive] hw_version``, as :meth:`drivers.odrive.bus.OdriveBus.configure`
checks them. ``probe`` also asks the node ids 0..63 whose heartbeat was not heard.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Callable

import can

from drivers.odrive import codec
from drivers.odrive.codec import CmdId, FrameError, Heartbeat, Version, error_names
from drivers.odrive.settings import OdriveSettings, settings_of
from drivers.scan import FoundDrive, Seen, compare_with_rig, listen

if TYPE_CHECKING:
    from drivers.rig import JointDrive, Rig

PROTOCOL = "odrive"
#: How long to wait for Get_Version answers after the requests went out [s].
REPLY_S = 0.2

_HEARTBEAT = int(CmdId.HEARTBEAT)
_GET_VERSION = int(CmdId.GET_VERSION)


def _dotted(parts: tuple[int, ...]) -> str:
    return ".".join(str(p) for p in parts)


def _describe(version: Version | None) -> str:
    if version is None:
        return "no Get_Version answer"
    dev = "-dev" if version.fw_version_unreleased else ""
    return (
        f"hw {_dotted(version.hw_version)}, fw {_dotted(version.fw_version)}{dev}, protocol {version.protocol_version}"
    )


def scan(
    bus: can.BusABC,
    rig: "Rig | None",
    listen_s: float,
    probe: bool = False,
    clock: Callable[[], float] = time.monotonic,
) -> list[FoundDrive]:
    """The ODrive axes on ``bus``: their Heartbeats for ``listen_s`` [s], then Get_Version.

    Parameters
    ----------
    bus
        Any python-can bus (no receive filters needed).
    rig
        The rig to compare with, or None.
    listen_s
        How long to listen for Heartbeats [s]; at least two of the axes' heartbeat periods.
    probe
        Also ask Get_Version of every node id 0..63 whose Heartbeat was not heard.
    clock
        Monotonic clock [s].

    Returns
    -------
    list of FoundDrive
        See :func:`drivers.scan.compare_with_rig`; a mismatch names the version that differs.
    """
    heartbeats, versions = _listen_and_ask(bus, rig, listen_s, probe, clock)
    seen = {node: _seen(heartbeats.get(node), versions.get(node)) for node in sorted(set(heartbeats) | set(versions))}
    settings = settings_of(rig.drive.settings) if rig is not None else None

    def differences(index: int, joint: "JointDrive", what: Seen) -> list[str]:
        assert settings is not None
        hw = settings.joints[index].hw_version if index < len(settings.joints) else None
        return _differences(settings, hw, heartbeats.get(joint.node_id), versions.get(joint.node_id))

    return compare_with_rig(PROTOCOL, rig, seen, differences)


def _listen_and_ask(
    bus: can.BusABC, rig: "Rig | None", listen_s: float, probe: bool, clock: Callable[[], float]
) -> tuple[dict[int, Heartbeat], dict[int, Version]]:
    """Every axis's last Heartbeat and its Get_Version answer, by node id.

    Listens ``listen_s`` [s] for Heartbeats (and versions another client asked for), then sends
    a Get_Version RTR to every node heard, in the rig, or (``probe``) any id not yet answered,
    and waits up to :data:`REPLY_S` for the answers.
    """
    heartbeats: dict[int, Heartbeat] = {}
    versions: dict[int, Version] = {}

    def take(msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        node, cmd = codec.split_id(msg.arbitration_id)
        try:
            if cmd == _HEARTBEAT:
                heartbeats[node] = codec.decode_heartbeat(msg.data)
            elif cmd == _GET_VERSION:
                versions[node] = codec.decode_version(msg.data)
        except FrameError:
            pass  # another protocol's frame under this id, or a damaged one: not an axis's word

    listen(bus, listen_s, take, clock)
    ask = set(heartbeats) | ({j.node_id for j in rig.joints} if rig is not None else set())
    if probe:
        ask |= set(range(codec.NODE_ID_MAX + 1))
    ask -= set(versions)
    for node in sorted(ask):
        bus.send(
            can.Message(
                arbitration_id=codec.arbitration_id(node, _GET_VERSION),
                is_extended_id=False,
                is_remote_frame=True,
                dlc=8,
            )
        )
    listen(bus, REPLY_S, take, clock, until=lambda: ask <= set(versions))
    return heartbeats, versions


def _seen(beat: Heartbeat | None, version: Version | None) -> Seen:
    """What one node showed: its axis state and error from the Heartbeat, its versions."""
    state = "no heartbeat" if beat is None else beat.axis_state.name.lower().replace("_", " ")
    fault = "-" if beat is None else error_names(beat.axis_error)
    details: dict[str, object] = {
        "heartbeat": beat is not None,
        "version": None
        if version is None
        else {
            "protocol": version.protocol_version,
            "hw": _dotted(version.hw_version),
            "fw": _dotted(version.fw_version),
            "fw_unreleased": version.fw_version_unreleased,
        },
    }
    if beat is not None:
        details.update(
            axis_error=beat.axis_error, axis_state=beat.axis_state.name, procedure_result=beat.procedure_result.name
        )
    return Seen(state, _describe(version), fault, dict(details))


def _differences(
    settings: OdriveSettings, hw: tuple[int, ...] | None, beat: Heartbeat | None, version: Version | None
) -> list[str]:
    """How one axis differs from the rig's ``[drive]`` versions and its joint's ``hw_version``
    (None: not stated); empty when it matches."""
    if version is None:
        return [f"no Get_Version answer within {REPLY_S:g} s of its RTR"]
    wrong = []
    if version.fw_version != settings.fw_version or version.fw_version_unreleased:
        dev = "-dev" if version.fw_version_unreleased else ""
        wrong.append(f"firmware {_dotted(version.fw_version)}{dev} (rig: {_dotted(settings.fw_version)})")
    if version.protocol_version != settings.protocol_version:
        wrong.append(f"protocol version {version.protocol_version} (rig: {settings.protocol_version})")
    if hw is not None and version.hw_version != hw:
        wrong.append(f"hardware {_dotted(version.hw_version)} (rig: {_dotted(hw)})")
    if beat is None:
        wrong.append("no Heartbeat heard (can.heartbeat_msg_rate_ms 0?)")
    return wrong
