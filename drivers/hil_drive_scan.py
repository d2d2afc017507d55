"""``hil drives scan`` for hil-drive: listen for STATUS frames, nothing sent.

Every hil-drive drive sends STATUS (``0x280 + node``, 8 bytes, CRC-8) every ``status_period_s``
and on every change, in any state: state, fault, measured current, the CRC-16 of its
configuration and the frames it rejected. A STATUS that fails its checks (length, CRC, values)
is counted, not believed; the configuration CRC is compared with :meth:`drivers.rig.Rig.config_crc`
of the rig's joint at that node.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Callable

import can

from drivers.protocol import FrameError, FunctionCode, NodeCodec, StatusFrame
from drivers.scan import FoundDrive, Seen, compare_with_rig, listen

if TYPE_CHECKING:
    from drivers.rig import JointDrive, Rig

PROTOCOL = "hil-drive"


def _seen(status: StatusFrame, bad_frames: int) -> Seen:
    details = {
        "state": status.state.name.lower(),
        "fault": status.fault.name.lower(),
        "current_a": status.current_a,
        "config_crc": status.config_crc,
        "rejected_frames": status.rejected_frames,
        "bad_status_frames": bad_frames,
    }
    return Seen(status.state.name.lower(), f"config CRC 0x{status.config_crc:04X}", status.fault.name.lower(), details)


def scan(
    bus: can.BusABC,
    rig: "Rig | None",
    listen_s: float,
    probe: bool = False,
    clock: Callable[[], float] = time.monotonic,
) -> list[FoundDrive]:
    """The hil-drive drives that send STATUS on ``bus`` within ``listen_s`` [s], next to ``rig``'s.

    Parameters
    ----------
    bus
        Any python-can bus (no receive filters needed).
    rig
        The rig to compare with, or None.
    listen_s
        How long to listen [s]; at least two of the rig's ``status_period_s`` to be sure.
    probe
        Unused: every hil-drive drive sends STATUS on its own.
    clock
        Monotonic clock [s].

    Returns
    -------
    list of FoundDrive
        See :func:`drivers.scan.compare_with_rig`; a mismatch names the configuration CRC.
    """
    latest: dict[int, StatusFrame] = {}
    bad: dict[int, int] = {}
    codecs: dict[int, NodeCodec] = {}
    status_base = int(FunctionCode.STATUS)

    def take(msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        node = msg.arbitration_id - status_base
        if not 1 <= node <= 127:
            return
        codec = codecs.setdefault(node, NodeCodec(node))
        try:
            latest[node] = codec.decode_status(msg.data)
        except FrameError:
            bad[node] = bad.get(node, 0) + 1

    listen(bus, listen_s, take, clock)
    seen = {node: _seen(status, bad.get(node, 0)) for node, status in latest.items()}

    def differences(index: int, joint: "JointDrive", what: Seen) -> list[str]:
        assert rig is not None
        expected = rig.config_crc(joint)
        got = what.details["config_crc"]
        if got == expected:
            return []
        return [
            f"configuration CRC 0x{got:04X}, the rig's {rig.name} gives 0x{expected:04X} (node id, counts, gear, "
            "torque constant, current limit, direction, home, period, watchdog or velocity source differ)"
        ]

    return compare_with_rig(PROTOCOL, rig, seen, differences)
