"""What answers on a bus, next to what the rig file expects: the common half of ``hil drives scan``.

Each protocol's scanner (:attr:`drivers.registry.Protocol.scan`, ``scan(bus, rig, listen_s,
probe=False) -> list[FoundDrive]``) only listens and asks: it never commands a drive (no NMT,
no state request, no setpoint; CANopen's SDO *uploads* and ODrive's remote frames only read).
It hands what it saw per node to :func:`compare_with_rig`, which pairs it with the rig's joints
and says per node whether the rig expects it (``yes``), does not know it (``no``: a foreign
node), expects another drive there (``mismatch``, with what differs) or expects it and it is
silent (``missing``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Mapping

import can

if TYPE_CHECKING:
    from drivers.rig import JointDrive, Rig

#: How long one receive waits at most while listening [s]: short, so that a co-hosted
#: emulator (:class:`plant_emulator.cohosted.CoHostedBus`) gets its turn often.
RECV_SLICE_S = 0.005

#: ``expected`` values of :class:`FoundDrive`.
EXPECTED_KINDS = ("yes", "no", "mismatch", "missing")


@dataclass(frozen=True)
class Seen:
    """What a scanner learnt of one node.

    Attributes
    ----------
    state
        The protocol's state, lower case (``pre-operational, switch on disabled``, ``idle``,
        ``disabled``).
    identity
        Identity or version as one line (``vendor 0x000004A1 product 0x00402001 ...``).
    fault
        The fault as text, ``none`` without one.
    details
        The raw values, for ``--json`` (ints, strings, lists).
    """

    state: str
    identity: str
    fault: str = "none"
    details: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FoundDrive:
    """One node of a scan: seen on the bus, expected by the rig, or both.

    Attributes
    ----------
    node
        Its node id.
    protocol
        The protocol it was scanned with.
    seen
        Whether it answered at all.
    state, identity, fault
        As :class:`Seen` (``-`` for a node that did not answer).
    expected
        ``yes`` (the rig's and matching), ``no`` (answers, the rig has no such node),
        ``mismatch`` (the rig's node, but not the drive it describes) or ``missing`` (the rig's
        node, silent).
    joint
        The rig's joint at that node, None for a foreign one.
    differences
        For a mismatch, one line per difference (``serial 0x1018:04 is 9999, the rig gives 1001``).
    details
        As :class:`Seen`.
    """

    node: int
    protocol: str
    seen: bool
    state: str
    identity: str
    fault: str
    expected: str
    joint: str | None = None
    differences: tuple[str, ...] = ()
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def as_expected(self) -> bool:
        """The rig's node, present and matching (or a foreign one, which stops nothing)."""
        return self.expected in ("yes", "no")

    def as_dict(self) -> dict[str, Any]:
        """The fields as JSON-ready values."""
        return {
            "node": self.node,
            "protocol": self.protocol,
            "seen": self.seen,
            "state": self.state,
            "identity": self.identity,
            "fault": self.fault,
            "expected": self.expected,
            "joint": self.joint,
            "differences": list(self.differences),
            "details": dict(self.details),
        }


def listen(
    bus: can.BusABC,
    listen_s: float,
    take: Callable[[can.Message], None],
    clock: Callable[[], float] = time.monotonic,
    until: Callable[[], bool] | None = None,
) -> None:
    """Hand every frame received for ``listen_s`` [s] to ``take`` (remote and error frames
    included); stop early once ``until()`` is true (checked after each frame)."""
    deadline = clock() + listen_s
    while True:
        remaining = deadline - clock()
        if remaining <= 0:
            return
        msg = bus.recv(min(remaining, RECV_SLICE_S))
        if msg is not None:
            take(msg)
            if until is not None and until():
                return


def compare_with_rig(
    protocol: str,
    rig: "Rig | None",
    seen: Mapping[int, Seen],
    differences: Callable[[int, "JointDrive", Seen], list[str]],
) -> list[FoundDrive]:
    """Pair what was seen with the rig's joints, by node id.

    Parameters
    ----------
    protocol
        The protocol's name.
    rig
        The rig, or None (every node seen is then ``no``: nothing is expected).
    seen
        Per node id that answered, what the scanner learnt.
    differences
        ``differences(joint_index, joint, seen)``: what differs between the drive seen and
        the rig's joint (empty: it matches).

    Returns
    -------
    list of FoundDrive
        The rig's joints in joint order, then the foreign nodes by node id.
    """
    found: list[FoundDrive] = []
    joints = rig.joints if rig is not None else ()
    for index, joint in enumerate(joints):
        what = seen.get(joint.node_id)
        if what is None:
            found.append(
                FoundDrive(
                    joint.node_id,
                    protocol,
                    False,
                    "-",
                    "-",
                    "-",
                    "missing",
                    joint.name,
                    (f"no answer from node {joint.node_id} ({joint.name})",),
                )
            )
            continue
        wrong = tuple(differences(index, joint, what))
        found.append(
            FoundDrive(
                joint.node_id,
                protocol,
                True,
                what.state,
                what.identity,
                what.fault,
                "mismatch" if wrong else "yes",
                joint.name,
                wrong,
                what.details,
            )
        )
    rig_nodes = {joint.node_id for joint in joints}
    for node in sorted(set(seen) - rig_nodes):
        what = seen[node]
        found.append(
            FoundDrive(node, protocol, True, what.state, what.identity, what.fault, "no", None, (), what.details)
        )
    return found
