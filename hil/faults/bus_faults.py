"""The fault kinds of the bus proxy (:mod:`hil.faults.proxy`), each built from a :class:`FaultSpec`.

A fault has a **trigger** (when it is active: ``at_s``/``duration_s`` in seconds since the proxy
started, or ``at_sync``/``duration_syncs`` in SYNC frames the controller sent, which keeps
lockstep runs deterministic), and is one of two sorts:

- a **frame fault** acts on frames in flight that pass its **filter** (``direction``, ``frame``,
  ``node``, ``id``) and its **selection** (``p``, ``burst``, ``every``): ``drop``, ``delay``,
  ``duplicate``, ``reorder``, ``corrupt``, ``spoof``, ``encoder-freeze``, ``encoder-jump``,
  ``silence``;
- an **injector** puts frames of its own on the bus at ``rate_hz``: ``babble``,
  ``error-frames``, and ``bus-off``, which also blocks all forwarding while active.

Nothing here touches a bus or a clock: times are passed in [s] since the proxy started, and all
randomness comes from one seeded :class:`random.Random` per fault.
"""

from __future__ import annotations

import math
import random
from typing import Any, ClassVar, NamedTuple

import can

from drivers.frame_roles import ALIASES, ROLES, FrameRoles
from drivers.hil_drive_roles import ROLES as HIL_DRIVE_ROLES
from hil_common.fault_spec import FaultSpec, FaultSpecError

#: Frames travelling from the controller's channel to the drives' channel, and back.
TO_DRIVES = "to-drives"
TO_CONTROLLER = "to-controller"
DIRECTIONS = (TO_DRIVES, TO_CONTROLLER)
BOTH = "both"

#: ``frame=`` words: the roles of :mod:`drivers.frame_roles` and their hil-drive aliases
#: (``encoder`` is the sample answer, ``current-cmd`` the command, ``sync`` the sample request,
#: ``drive-control`` control), and ``any``. Each protocol says which ids each names.
FRAME_WORDS: tuple[str, ...] = (*ALIASES, "status", "velocity", *ROLES, "any")

#: Largest 11-bit identifier.
MAX_STANDARD_ID = 0x7FF

#: Highest injection rate accepted [Hz]: above what a 1 Mbit/s bus can carry (~8 000 frames/s).
MAX_RATE_HZ = 20_000.0

# SocketCAN error frames (linux/can/error.h): the class is in the id bits, details in data[1..3].
CAN_ERR_DLC = 8
CAN_ERR_CRTL = 0x004  # controller problems, data[1]
CAN_ERR_PROT = 0x008  # protocol violation, type in data[2], location in data[3]
CAN_ERR_ACK = 0x020  # no acknowledge on transmission
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100  # the controller restarted after bus-off
CAN_ERR_CRTL_WARNING = 0x04 | 0x08  # RX and TX error counters reached the warning level (96)
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  # RX and TX error counters beyond 127: error passive
CAN_ERR_PROT_STUFF = 0x04
CAN_ERR_PROT_LOC_CRC_SEQ = 0x08
CAN_ERR_PROT_LOC_ACK = 0x19

#: ``class=`` of ``error-frames`` → (id class bits, data[1], data[2], data[3]) as drivers report them.
ERROR_CLASSES: dict[str, tuple[int, int, int, int]] = {
    "bus-error": (CAN_ERR_PROT | CAN_ERR_BUSERROR, 0, CAN_ERR_PROT_STUFF, 0),
    "crc": (CAN_ERR_PROT | CAN_ERR_BUSERROR, 0, 0, CAN_ERR_PROT_LOC_CRC_SEQ),
    "no-ack": (CAN_ERR_ACK | CAN_ERR_PROT | CAN_ERR_BUSERROR, 0, 0, CAN_ERR_PROT_LOC_ACK),
    "warning": (CAN_ERR_CRTL, CAN_ERR_CRTL_WARNING, 0, 0),
    "passive": (CAN_ERR_CRTL, CAN_ERR_CRTL_PASSIVE, 0, 0),
}


class Emission(NamedTuple):
    """One frame the proxy puts on a bus."""

    at_s: float  # when [s since the proxy started]
    direction: str  # TO_DRIVES (onto the drives' channel) or TO_CONTROLLER
    msg: can.Message


#: A frame in flight inside one direction's fault pipeline: (send time [s], frame).
Item = tuple[float, can.Message]


def fail(spec: FaultSpec, key: str, message: str) -> FaultSpecError:
    """An error naming the fault as written and ``key``, worded as :class:`FaultSpec`'s own."""
    return FaultSpecError(f"{spec.source}: {key}: {message}")


def copy_frame(msg: can.Message, arbitration_id: int | None = None, data: bytes | None = None) -> can.Message:
    """A new frame like ``msg`` (id, flags, payload), without its receive timestamp and channel:
    a received object is never sent on, so no bus acts on the other bus's channel name."""
    payload = bytes(msg.data) if data is None else data
    return can.Message(
        arbitration_id=msg.arbitration_id if arbitration_id is None else arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        dlc=msg.dlc,
        data=None if msg.is_remote_frame else payload,
        check=False,
    )


def error_frame(class_bits: int, data: bytes = bytes(CAN_ERR_DLC)) -> can.Message:
    """A CAN error frame as SocketCAN delivers one: ``CAN_ERR_*`` class bits as the (standard)
    id, eight data bytes."""
    return can.Message(
        arbitration_id=class_bits, is_error_frame=True, is_extended_id=False, dlc=CAN_ERR_DLC, data=data, check=False
    )


def is_sync(msg: can.Message, roles: FrameRoles = HIL_DRIVE_ROLES) -> bool:
    """Whether ``msg`` starts a cycle of ``roles``' protocol (hil-drive's and CANopen's SYNC,
    ODrive's first estimates request): what ``at_sync`` counts."""
    return roles.cycle_start(msg)


def optional_integer(spec: FaultSpec, key: str, minimum: int, maximum: int | None = None) -> int | None:
    """The integer ``key`` if given, else None; read either way, so that :meth:`FaultSpec.finish`
    lists it among the known keys when it refuses a typo."""
    value = spec.integer(key, minimum, minimum, maximum)
    return value if key in spec.params else None


def optional_number(spec: FaultSpec, key: str, placeholder: float, minimum: float | None = None) -> float | None:
    """The number ``key`` if given, else None (``placeholder``: any valid value), as
    :func:`optional_integer`."""
    value = spec.number(key, placeholder, minimum)
    return value if key in spec.params else None


def _directions(spec: FaultSpec, default: str) -> frozenset[str]:
    word = spec.choice("direction", DIRECTIONS + (BOTH,), default)
    return frozenset(DIRECTIONS) if word == BOTH else frozenset((word,))


class FrameFilter:
    """Which frames a fault acts on: a direction and a set of 11-bit ids (None: every frame,
    extended ids included), and for a protocol whose request and answer share an id
    (ODrive), whether remote frames.

    Parameters
    ----------
    directions
        Subset of :data:`DIRECTIONS`.
    ids
        Standard ids matched, or None for all frames.
    remote
        True: only remote frames; False: only data frames; None: either.
    """

    def __init__(self, directions: frozenset[str], ids: frozenset[int] | None, remote: bool | None = None) -> None:
        self.directions = directions
        self.ids = ids
        self.remote = remote

    def matches(self, msg: can.Message) -> bool:
        """Whether ``msg`` (already known to travel in one of :attr:`directions`) is matched."""
        ids = self.ids
        if self.remote is not None and msg.is_remote_frame != self.remote:
            return False
        return ids is None or (not msg.is_extended_id and msg.arbitration_id in ids)

    @classmethod
    def from_spec(
        cls, spec: FaultSpec, default_direction: str = BOTH, roles: FrameRoles = HIL_DRIVE_ROLES
    ) -> FrameFilter:
        """Read ``direction``, ``frame``, ``node`` and ``id``; all given must agree.

        Raises
        ------
        FaultSpecError
            For a bad value, a frame the protocol does not have, a node on a frame that has
            none (SYNC), or an ``id`` that is not the ``frame`` or ``node`` also given (a
            filter nothing can match).
        """
        directions = _directions(spec, default_direction)
        frame = spec.choice("frame", FRAME_WORDS, "any")
        node = optional_integer(spec, "node", roles.nodes.start, roles.nodes.stop - 1)
        can_id = optional_integer(spec, "id", 0, MAX_STANDARD_ID)
        ids: frozenset[int] | None
        remote: bool | None = None
        if frame != "any":
            found = roles.ids(frame) if node is None else roles.ids(frame, node)
            if found is None:
                raise fail(spec, "frame", f"{roles.protocol} has no {frame} frames")
            if node is not None and not found:
                raise fail(spec, "node", f"a {frame} frame has no node")
            ids, remote = found, roles.role_remote(frame)
        elif node is not None:
            ids = roles.any_of_node(node)
        else:
            ids = None
        if can_id is not None:
            if ids is not None and can_id not in ids:
                what = (f"a {frame} frame" if frame != "any" else "a frame") + (f" of node {node}" if node else "")
                raise fail(spec, "id", f"0x{can_id:03X} is not {what}: the filter could match nothing")
            ids = frozenset((can_id,))
        return cls(directions, ids, remote)


class Trigger:
    """When a fault is active: a time window or a window of SYNC counts.

    ``at_s`` (default 0) and ``duration_s`` (default: forever) are seconds since the proxy
    started. ``at_sync`` instead starts the fault with the ``at_sync``-th SYNC the controller
    sent (counting from 1; that SYNC and everything after it), for ``duration_syncs`` SYNCs
    (default: forever): in lockstep the SYNCs are not periodic in wall time, their count is.

    Parameters
    ----------
    spec
        The fault; its ``at_s``, ``duration_s``, ``at_sync`` and ``duration_syncs`` are read.
    """

    def __init__(self, spec: FaultSpec) -> None:
        given = spec.params
        self.at_s = spec.number("at_s", 0.0, minimum=0.0)
        duration_s = optional_number(spec, "duration_s", 1.0)
        self.at_sync = optional_integer(spec, "at_sync", 0)
        self.duration_syncs = optional_integer(spec, "duration_syncs", 1)
        if duration_s is not None and not duration_s > 0.0:
            raise fail(spec, "duration_s", f"must be positive, got {duration_s:g}")
        self.duration_s = math.inf if duration_s is None else duration_s
        #: When the fault starts and stops being active [s since start]; None while not known.
        self.start_s: float | None
        self.end_s: float | None
        if self.at_sync is None:
            if self.duration_syncs is not None:
                raise fail(spec, "duration_syncs", "counts SYNCs from at_sync; give at_sync too (or duration_s)")
            self.start_s, self.end_s = self.at_s, self.at_s + self.duration_s
        else:
            if "at_s" in given:
                raise fail(spec, "at_sync", "give at_s or at_sync, not both")
            if duration_s is not None:
                raise fail(spec, "duration_s", "at_sync counts SYNCs: give the length as duration_syncs")
            self.start_s, self.end_s = (0.0 if self.at_sync == 0 else None), None

    def sync(self, syncs: int, now_s: float) -> None:
        """Note the ``syncs``-th SYNC from the controller, seen at ``now_s`` [s]."""
        if self.at_sync is None:
            return
        if syncs == self.at_sync:
            self.start_s = now_s
        if self.duration_syncs is not None and syncs == self.at_sync + self.duration_syncs:
            self.end_s = now_s

    def active(self, now_s: float, syncs: int) -> bool:
        """Whether the fault applies at ``now_s`` [s] after ``syncs`` SYNCs."""
        if self.at_sync is None:
            return self.at_s <= now_s < self.at_s + self.duration_s
        if syncs < self.at_sync:
            return False
        return self.duration_syncs is None or syncs < self.at_sync + self.duration_syncs


class Selection:
    """Which matching frames (while active) a frame fault acts on.

    ``burst`` = B: the first B matching frames, then none; with ``every`` = E (E ≥ B): the first
    B of every E (``every`` alone: one in E). ``p``: each frame the pattern selects is then
    taken with probability p, drawn from the fault's own seeded generator.

    Parameters
    ----------
    spec
        The fault; its ``p``, ``burst`` and ``every`` are read.
    rng
        The fault's generator.
    """

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        self.p = spec.number("p", 1.0, minimum=0.0, maximum=1.0)
        self.burst = optional_integer(spec, "burst", 1)
        self.every = optional_integer(spec, "every", 1)
        if self.every is not None and self.burst is not None and self.burst > self.every:
            raise fail(spec, "burst", f"a burst of {self.burst} does not fit in every {self.every}")
        self.rng = rng
        self.index = 0  # matching frames seen while active

    def skip(self) -> None:
        """Count a matching frame the fault cannot act on (it still counts towards burst/every)."""
        self.index += 1

    def take(self) -> bool:
        """Judge the next matching frame."""
        index = self.index
        self.index += 1
        if self.every is not None:
            if index % self.every >= (self.burst or 1):
                return False
        elif self.burst is not None and index >= self.burst:
            return False
        return self.p >= 1.0 or self.rng.random() < self.p


class BusFault:
    """A fault of the proxy: its spec, trigger and counters.

    Parameters
    ----------
    spec
        The fault as written; keys are read here and by subclasses (the proxy calls
        :meth:`FaultSpec.finish` after construction).
    rng
        This fault's own generator (so one fault's draws do not depend on the others).
    roles
        The protocol's frames by role (default hil-drive's).
    """

    kind: ClassVar[str]
    #: Counters every fault of this kind reports, all starting at 0.
    counters: ClassVar[tuple[str, ...]] = ()

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        self.spec = spec
        self.rng = rng
        self.roles = roles
        self.trigger = Trigger(spec)
        self.counts = {name: 0 for name in self.counters}

    def sync(self, syncs: int, now_s: float) -> None:
        """Note the ``syncs``-th SYNC from the controller at ``now_s`` [s]."""
        self.trigger.sync(syncs, now_s)

    def summary(self) -> dict[str, Any]:
        """Kind, source and counters, JSON-ready."""
        return {"kind": self.kind, "source": self.spec.source, **self.counts}


class FrameFault(BusFault):
    """A fault acting on the frames in flight that pass its filter and selection."""

    counters: ClassVar[tuple[str, ...]] = ("matched",)
    default_direction: ClassVar[str] = BOTH

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.filter = self.make_filter(spec)
        self.selection = Selection(spec, rng)

    def make_filter(self, spec: FaultSpec) -> FrameFilter:
        """The frames this fault looks at (the common keys; fixed-filter kinds override)."""
        return FrameFilter.from_spec(spec, self.default_direction, self.roles)

    def process(self, direction: str, items: list[Item], now_s: float, syncs: int) -> list[Item]:
        """Pass one direction's frames in flight through this fault.

        Parameters
        ----------
        direction
            Where the frames travel.
        items
            (send time [s], frame) as left by the faults before this one.
        now_s
            When the original frame arrived [s since start]; the trigger is judged at it.
        syncs
            SYNCs seen so far (this frame included if it is one).
        """
        if direction not in self.filter.directions:
            return items
        out: list[Item] = []
        for item in items:
            if self.filter.matches(item[1]):
                out.extend(self.on_match(item, now_s, syncs))
            else:
                out.append(item)
        return out

    def on_match(self, item: Item, now_s: float, syncs: int) -> list[Item]:
        """A frame that passed the filter: act on it if active and selected."""
        if not self.trigger.active(now_s, syncs):
            return self.untouched(item)
        self.counts["matched"] += 1
        if not self.selection.take():
            return self.untouched(item)
        return self.act(item)

    def untouched(self, item: Item) -> list[Item]:
        """A matching frame the fault lets through as it is (inactive, or not selected)."""
        return [item]

    def act(self, item: Item) -> list[Item]:
        """What the fault does to one selected frame."""
        raise NotImplementedError


class Drop(FrameFault):
    """``drop``: selected frames are not forwarded."""

    kind = "drop"
    counters = ("matched", "dropped")

    def act(self, item: Item) -> list[Item]:
        self.counts["dropped"] += 1
        return []


class Delay(FrameFault):
    """``delay``: selected frames are forwarded ``delay_s`` [s] late (later frames may overtake)."""

    kind = "delay"
    counters = ("matched", "delayed")

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.delay_s = spec.number("delay_s", minimum=0.0, maximum=60.0)

    def act(self, item: Item) -> list[Item]:
        self.counts["delayed"] += 1
        return [(item[0] + self.delay_s, item[1])]


class Duplicate(FrameFault):
    """``duplicate``: selected frames are forwarded followed by ``copies`` copies (default 1)."""

    kind = "duplicate"
    counters = ("matched", "duplicated")

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.copies = spec.integer("copies", 1, minimum=1, maximum=100)

    def act(self, item: Item) -> list[Item]:
        self.counts["duplicated"] += self.copies
        return [item] + [(item[0], copy_frame(item[1])) for _ in range(self.copies)]


class Reorder(FrameFault):
    """``reorder``: a selected frame is held and forwarded right after the next frame that
    passes the filter (active or not), so the two swap places. A frame held when the proxy
    stops is never sent (``holding`` says so)."""

    kind = "reorder"
    counters = ("matched", "reordered", "holding")

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.held: can.Message | None = None

    def on_match(self, item: Item, now_s: float, syncs: int) -> list[Item]:
        if self.held is not None:  # this frame overtakes the held one, and cannot be held itself
            if self.trigger.active(now_s, syncs):
                self.counts["matched"] += 1
                self.selection.skip()
            held, self.held = self.held, None
            self.counts["holding"] = 0
            self.counts["reordered"] += 1
            return [item, (item[0], held)]
        return super().on_match(item, now_s, syncs)

    def act(self, item: Item) -> list[Item]:
        self.held = item[1]
        self.counts["holding"] = 1
        return []


class Corrupt(FrameFault):
    """``corrupt``: flip ``bits`` (default 1) distinct random bits of the payload and leave the
    CRC as it was, so the receiver must reject the frame. Frames without a payload pass."""

    kind = "corrupt"
    counters = ("matched", "corrupted", "bits_flipped", "no_payload")

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.bits = spec.integer("bits", 1, minimum=1, maximum=64 * 8)

    def act(self, item: Item) -> list[Item]:
        at_s, msg = item
        data = bytearray(msg.data) if not msg.is_remote_frame else bytearray()
        if not data:
            self.counts["no_payload"] += 1
            return [item]
        positions = self.rng.sample(range(8 * len(data)), min(self.bits, 8 * len(data)))
        for bit in positions:
            data[bit // 8] ^= 1 << (bit % 8)
        self.counts["corrupted"] += 1
        self.counts["bits_flipped"] += len(positions)
        return [(at_s, copy_frame(msg, data=bytes(data)))]


class Spoof(FrameFault):
    """``spoof``: selected frames are forwarded and then sent again, same payload, under the id
    ``as_id``: node 1's ENCODER as 0x183 looks like a foreign node; node 2's as 0x181 fails
    node 1's CRC (the CRC covers the id). Drop the original with a ``drop`` after this fault."""

    kind = "spoof"
    counters = ("matched", "spoofed")

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.as_id = spec.integer("as_id", minimum=0, maximum=MAX_STANDARD_ID)

    def act(self, item: Item) -> list[Item]:
        self.counts["spoofed"] += 1
        return [item, (item[0], copy_frame(item[1], arbitration_id=self.as_id))]


class _NodeFault(FrameFault):
    """A fault of one drive's frames to the controller: ``node`` is required, the filter fixed
    to the frames of :attr:`roles_of` (the protocol's, see :mod:`drivers.frame_roles`)."""

    roles_of: ClassVar[tuple[str, ...]] = ()

    def make_filter(self, spec: FaultSpec) -> FrameFilter:
        roles = self.roles
        self.node = spec.integer("node", minimum=roles.nodes.start, maximum=roles.nodes.stop - 1)
        ids: set[int] = set()
        for role in self.roles_of:
            ids |= roles.ids(role, self.node) or frozenset()
        # a request and its answer may share an id (ODrive): only answers travel this way
        remote = False if roles.remote else None
        return FrameFilter(frozenset((TO_CONTROLLER,)), frozenset(ids), remote)


class _EncoderRewrite(_NodeFault):
    """Rewrite the position of ``node``'s sample answers in flight, as the protocol encodes it
    (hil-drive recomputes its CRC; cia402 writes position actual, INT32; odrive pos_estimate,
    float32 turns): a sensor fault upstream of the drive's encoding, which the controller
    cannot tell from a true reading. Frames that do not decode (wrong length, CRC, NaN) pass
    untouched as ``undecodable``."""

    roles_of = ("sample",)
    counters = ("matched", "rewritten", "undecodable")

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        if roles.position is None:
            raise fail(spec, "kind", f"{roles.protocol} gives no way to rewrite a sample's position")
        self.field = roles.position
        self._position = 0.0  # the matching frame being judged, its position

    def on_match(self, item: Item, now_s: float, syncs: int) -> list[Item]:
        try:
            self._position = self.field.read(self.node, item[1].data)
        except ValueError:
            self.counts["undecodable"] += 1
            return [item]
        return super().on_match(item, now_s, syncs)

    def untouched(self, item: Item) -> list[Item]:
        self.observe(self._position)
        return [item]

    def act(self, item: Item) -> list[Item]:
        self.counts["rewritten"] += 1
        # The drive's own encoder is wrong, so the drive encodes the wrong position correctly.
        data = self.field.write(self.node, item[1].data, self.rewrite(self._position))
        return [(item[0], copy_frame(item[1], data=data))]

    def observe(self, position: float) -> None:
        """A position forwarded as it was."""

    def rewrite(self, position: float) -> float:
        """The position sent instead of ``position`` (the field's unit; wrapped when encoded)."""
        raise NotImplementedError


class EncoderFreeze(_EncoderRewrite):
    """``encoder-freeze``: selected sample answers of ``node`` carry the last position
    forwarded unchanged before them (or, if none was, the first selected frame's own)."""

    kind = "encoder-freeze"

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.held: float | None = None

    def observe(self, position: float) -> None:
        self.held = position

    def rewrite(self, position: float) -> float:
        if self.held is None:
            self.held = position
        return self.held


class EncoderJump(_EncoderRewrite):
    """``encoder-jump``: selected sample answers of ``node`` carry their position plus
    ``counts`` encoder counts (a step in the measured position; with ``burst=1``, a one-frame
    glitch)."""

    kind = "encoder-jump"

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.offset = spec.integer("counts")
        if self.offset == 0:
            raise fail(spec, "counts", "must not be 0")
        self.step = self.field.from_counts(self.node, self.offset)

    def rewrite(self, position: float) -> float:
        return position + self.step


class Silence(_NodeFault):
    """``silence``: ``node``'s sample, status and velocity frames are dropped, as if the drive
    fell off the bus (what is sent to it still goes through)."""

    kind = "silence"
    roles_of = ("sample", "status", "velocity")
    counters = ("matched", "dropped")

    def act(self, item: Item) -> list[Item]:
        self.counts["dropped"] += 1
        return []


class Injector(BusFault):
    """A fault that puts frames of its own on the bus, ``rate_hz`` per second towards
    ``direction`` while active, the k-th at ``start + k / rate_hz`` (no drift)."""

    counters: ClassVar[tuple[str, ...]] = ("injected",)
    default_rate_hz: ClassVar[float] = 1000.0

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.directions = tuple(d for d in DIRECTIONS if d in _directions(spec, BOTH))
        self.rate_hz = spec.number("rate_hz", self.default_rate_hz, minimum=1e-3, maximum=MAX_RATE_HZ)
        self.sent = 0  # ticks emitted

    def next_s(self) -> float | None:
        """When the next injected frame is due [s], None if not scheduled (yet or any more)."""
        start, end = self.trigger.start_s, self.trigger.end_s
        if start is None:
            return None
        at_s = start + self.sent / self.rate_hz
        if end is not None and at_s >= end:
            return None
        return at_s

    def inject(self, now_s: float) -> list[Emission]:
        """The frames due up to ``now_s`` [s], each stamped with its own due time."""
        out: list[Emission] = []
        at_s = self.next_s()
        while at_s is not None and at_s <= now_s:
            msg = self.make(self.sent)
            for i, direction in enumerate(self.directions):
                out.append(Emission(at_s, direction, msg if i == 0 else copy_frame(msg)))
            self.counts["injected"] += len(self.directions)
            self.sent += 1
            at_s = self.next_s()
        return out

    def make(self, index: int) -> can.Message:
        """The ``index``-th frame injected."""
        raise NotImplementedError


class Babble(Injector):
    """``babble``: a babbling node at the high-priority ``id`` (default 0x001), 8 data bytes
    holding the frame's index (little-endian), ``rate_hz`` (default 1000), towards
    ``direction`` (default both)."""

    kind = "babble"

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.can_id = spec.integer("id", 0x001, minimum=0, maximum=MAX_STANDARD_ID)

    def make(self, index: int) -> can.Message:
        return can.Message(
            arbitration_id=self.can_id, is_extended_id=False, data=(index % 2**64).to_bytes(8, "little"), check=False
        )


class ErrorFrames(Injector):
    """``error-frames``: CAN error frames of ``class`` (default ``bus-error``; see
    :data:`ERROR_CLASSES`) at ``rate_hz`` (default 10), towards ``direction`` (default both)."""

    kind = "error-frames"
    default_rate_hz = 10.0

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.error_class = spec.choice("class", ERROR_CLASSES, "bus-error")
        class_bits, *details = ERROR_CLASSES[self.error_class]
        data = bytearray(CAN_ERR_DLC)
        data[1:4] = bytes(details)
        self.frame = error_frame(class_bits, bytes(data))

    def make(self, index: int) -> can.Message:
        return copy_frame(self.frame)


class BusOff(BusFault):
    """``bus-off``: while active nothing is forwarded, either way, not even delayed or injected
    frames; at the start an error frame with ``CAN_ERR_BUSOFF`` goes towards ``direction``
    (default both), and at the end (if any) one with ``CAN_ERR_RESTARTED``, as SocketCAN
    reports a controller that went bus-off and was restarted."""

    kind = "bus-off"
    counters = ("injected", "blocked")

    def __init__(self, spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        super().__init__(spec, rng, roles)
        self.directions = tuple(d for d in DIRECTIONS if d in _directions(spec, BOTH))
        self._reported_start = False
        self._reported_end = False

    def blocks(self, now_s: float, syncs: int) -> bool:
        """Whether forwarding is blocked at ``now_s`` [s] after ``syncs`` SYNCs; a frame this
        is asked about and blocks is counted as ``blocked``."""
        if self.trigger.active(now_s, syncs):
            self.counts["blocked"] += 1
            return True
        return False

    def next_s(self) -> float | None:
        """When the next error frame is due [s], or None."""
        if not self._reported_start:
            return self.trigger.start_s
        end = self.trigger.end_s
        if not self._reported_end and end is not None and math.isfinite(end):  # restarted
            return end
        return None

    def inject(self, now_s: float) -> list[Emission]:
        """The bus-off and restarted error frames due up to ``now_s`` [s]."""
        out: list[Emission] = []
        at_s = self.next_s()
        while at_s is not None and at_s <= now_s:
            class_bits = CAN_ERR_RESTARTED if self._reported_start else CAN_ERR_BUSOFF
            if self._reported_start:
                self._reported_end = True
            self._reported_start = True
            out.extend(Emission(at_s, direction, error_frame(class_bits)) for direction in self.directions)
            self.counts["injected"] += len(self.directions)
            at_s = self.next_s()
        return out


#: Every kind the proxy injects.
KINDS: dict[str, type[BusFault]] = {
    cls.kind: cls
    for cls in (
        Drop,
        Delay,
        Duplicate,
        Reorder,
        Corrupt,
        Spoof,
        Babble,
        ErrorFrames,
        BusOff,
        EncoderFreeze,
        EncoderJump,
        Silence,
    )
}


def build_fault(spec: FaultSpec, rng: random.Random, roles: FrameRoles = HIL_DRIVE_ROLES) -> BusFault:
    """The fault ``spec`` describes on ``roles``' protocol (default hil-drive), every key checked.

    Raises
    ------
    FaultSpecError
        For an unknown kind, an unknown key or a bad value; the message names fault and key.
    """
    cls = KINDS.get(spec.kind)
    if cls is None:
        raise spec.unknown_kind(KINDS)
    fault = cls(spec, rng, roles)
    spec.finish()
    return fault
