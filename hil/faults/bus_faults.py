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

from drivers.protocol import NODE_ID_RANGE, EncoderFrame, FrameError, FunctionCode, NodeCodec
from hil.faults.spec import FaultSpec, FaultSpecError

#: Frames travelling from the controller's channel to the drives' channel, and back.
TO_DRIVES = "to-drives"
TO_CONTROLLER = "to-controller"
DIRECTIONS = (TO_DRIVES, TO_CONTROLLER)
BOTH = "both"

#: ``frame=`` words → function code (None: any frame).
FRAME_CODES: dict[str, FunctionCode | None] = {
    "sync": FunctionCode.SYNC,
    "encoder": FunctionCode.ENCODER,
    "current-cmd": FunctionCode.CURRENT_CMD,
    "status": FunctionCode.STATUS,
    "drive-control": FunctionCode.DRIVE_CONTROL,
    "velocity": FunctionCode.VELOCITY,
    "any": None,
}

#: Function codes that carry a node id.
NODE_CODES = tuple(code for code in FunctionCode if code != FunctionCode.SYNC)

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
    return can.Message(arbitration_id=class_bits, is_error_frame=True, is_extended_id=False,
                       dlc=CAN_ERR_DLC, data=data, check=False)


def is_sync(msg: can.Message) -> bool:
    """Whether ``msg`` is a SYNC (a standard data frame with id 0x080)."""
    return (msg.arbitration_id == FunctionCode.SYNC and not msg.is_extended_id
            and not msg.is_remote_frame and not msg.is_error_frame)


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
    extended ids included).

    Parameters
    ----------
    directions
        Subset of :data:`DIRECTIONS`.
    ids
        Standard ids matched, or None for all frames.
    """

    def __init__(self, directions: frozenset[str], ids: frozenset[int] | None) -> None:
        self.directions = directions
        self.ids = ids

    def matches(self, msg: can.Message) -> bool:
        """Whether ``msg`` (already known to travel in one of :attr:`directions`) is matched."""
        ids = self.ids
        return ids is None or (not msg.is_extended_id and msg.arbitration_id in ids)

    @classmethod
    def from_spec(cls, spec: FaultSpec, default_direction: str = BOTH) -> FrameFilter:
        """Read ``direction``, ``frame``, ``node`` and ``id``; all given must agree.

        Raises
        ------
        FaultSpecError
            For a bad value, a SYNC with a node, or an ``id`` that is not the ``frame`` or
            ``node`` also given (a filter nothing can match).
        """
        directions = _directions(spec, default_direction)
        frame = spec.choice("frame", FRAME_CODES, "any")
        code = FRAME_CODES[frame]
        node = optional_integer(spec, "node", NODE_ID_RANGE.start, NODE_ID_RANGE.stop - 1)
        can_id = optional_integer(spec, "id", 0, MAX_STANDARD_ID)
        ids: frozenset[int] | None
        if code == FunctionCode.SYNC:
            if node is not None:
                raise fail(spec, "node", "a SYNC frame has no node")
            ids = frozenset((int(FunctionCode.SYNC),))
        elif code is not None:
            nodes = NODE_ID_RANGE if node is None else (node,)
            ids = frozenset(int(code) + n for n in nodes)
        elif node is not None:
            ids = frozenset(int(c) + node for c in NODE_CODES)
        else:
            ids = None
        if can_id is not None:
            if ids is not None and can_id not in ids:
                what = (f"a {frame} frame" if code is not None else "a frame") + (f" of node {node}" if node else "")
                raise fail(spec, "id", f"0x{can_id:03X} is not {what}: the filter could match nothing")
            ids = frozenset((can_id,))
        return cls(directions, ids)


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
    """

    kind: ClassVar[str]
    #: Counters every fault of this kind reports, all starting at 0.
    counters: ClassVar[tuple[str, ...]] = ()

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        self.spec = spec
        self.rng = rng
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

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
        self.filter = self.make_filter(spec)
        self.selection = Selection(spec, rng)

    def make_filter(self, spec: FaultSpec) -> FrameFilter:
        """The frames this fault looks at (the common keys; fixed-filter kinds override)."""
        return FrameFilter.from_spec(spec, self.default_direction)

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

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
        self.delay_s = spec.number("delay_s", minimum=0.0, maximum=60.0)

    def act(self, item: Item) -> list[Item]:
        self.counts["delayed"] += 1
        return [(item[0] + self.delay_s, item[1])]


class Duplicate(FrameFault):
    """``duplicate``: selected frames are forwarded followed by ``copies`` copies (default 1)."""

    kind = "duplicate"
    counters = ("matched", "duplicated")

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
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

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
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

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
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

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
        self.as_id = spec.integer("as_id", minimum=0, maximum=MAX_STANDARD_ID)

    def act(self, item: Item) -> list[Item]:
        self.counts["spoofed"] += 1
        return [item, (item[0], copy_frame(item[1], arbitration_id=self.as_id))]


class _NodeFault(FrameFault):
    """A fault of one drive's frames to the controller: ``node`` is required, the filter fixed."""

    codes: ClassVar[tuple[FunctionCode, ...]] = ()

    def make_filter(self, spec: FaultSpec) -> FrameFilter:
        self.node = spec.integer("node", minimum=NODE_ID_RANGE.start, maximum=NODE_ID_RANGE.stop - 1)
        return FrameFilter(frozenset((TO_CONTROLLER,)), frozenset(int(code) + self.node for code in self.codes))


class _EncoderRewrite(_NodeFault):
    """Rewrite the count of ``node``'s ENCODER frames in flight and recompute the CRC: a sensor
    fault upstream of the drive's CRC, which the controller cannot tell from a true reading.
    Frames that do not decode (wrong length or CRC) pass untouched as ``undecodable``."""

    codes = (FunctionCode.ENCODER,)
    counters = ("matched", "rewritten", "undecodable")

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
        self.codec = NodeCodec(self.node)
        self._frame = EncoderFrame(0, 0, 0)  # the matching frame being judged, decoded

    def on_match(self, item: Item, now_s: float, syncs: int) -> list[Item]:
        try:
            self._frame = self.codec.decode_encoder(item[1].data)
        except FrameError:
            self.counts["undecodable"] += 1
            return [item]
        return super().on_match(item, now_s, syncs)

    def untouched(self, item: Item) -> list[Item]:
        self.observe(self._frame.count)
        return [item]

    def act(self, item: Item) -> list[Item]:
        frame = self._frame
        self.counts["rewritten"] += 1
        # The drive's own encoder is wrong, so the drive signs the wrong count: a valid CRC.
        data = self.codec.encode_encoder(self.rewrite(frame.count), frame.sync_counter, frame.status)
        return [(item[0], copy_frame(item[1], data=data))]

    def observe(self, count: int) -> None:
        """A count forwarded as it was."""

    def rewrite(self, count: int) -> int:
        """The count sent instead of ``count`` (raw, modulo 2**24 when encoded)."""
        raise NotImplementedError


class EncoderFreeze(_EncoderRewrite):
    """``encoder-freeze``: selected ENCODER frames of ``node`` carry the last count forwarded
    unchanged before them (or, if none was, the first selected frame's own)."""

    kind = "encoder-freeze"

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
        self.held_count: int | None = None

    def observe(self, count: int) -> None:
        self.held_count = count

    def rewrite(self, count: int) -> int:
        if self.held_count is None:
            self.held_count = count
        return self.held_count


class EncoderJump(_EncoderRewrite):
    """``encoder-jump``: selected ENCODER frames of ``node`` carry their count plus ``counts``
    (a step in the measured position; with ``burst=1``, a one-frame glitch)."""

    kind = "encoder-jump"

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
        self.offset = spec.integer("counts")
        if self.offset == 0:
            raise fail(spec, "counts", "must not be 0")

    def rewrite(self, count: int) -> int:
        return count + self.offset


class Silence(_NodeFault):
    """``silence``: ``node``'s ENCODER, STATUS and VELOCITY frames are dropped, as if the drive
    fell off the bus (what is sent to it still goes through)."""

    kind = "silence"
    codes = (FunctionCode.ENCODER, FunctionCode.STATUS, FunctionCode.VELOCITY)
    counters = ("matched", "dropped")

    def act(self, item: Item) -> list[Item]:
        self.counts["dropped"] += 1
        return []


class Injector(BusFault):
    """A fault that puts frames of its own on the bus, ``rate_hz`` per second towards
    ``direction`` while active, the k-th at ``start + k / rate_hz`` (no drift)."""

    counters: ClassVar[tuple[str, ...]] = ("injected",)
    default_rate_hz: ClassVar[float] = 1000.0

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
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

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
        self.can_id = spec.integer("id", 0x001, minimum=0, maximum=MAX_STANDARD_ID)

    def make(self, index: int) -> can.Message:
        return can.Message(arbitration_id=self.can_id, is_extended_id=False,
                           data=(index % 2**64).to_bytes(8, "little"), check=False)


class ErrorFrames(Injector):
    """``error-frames``: CAN error frames of ``class`` (default ``bus-error``; see
    :data:`ERROR_CLASSES`) at ``rate_hz`` (default 10), towards ``direction`` (default both)."""

    kind = "error-frames"
    default_rate_hz = 10.0

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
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

    def __init__(self, spec: FaultSpec, rng: random.Random) -> None:
        super().__init__(spec, rng)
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
    for cls in (Drop, Delay, Duplicate, Reorder, Corrupt, Spoof, Babble, ErrorFrames, BusOff,
                EncoderFreeze, EncoderJump, Silence)
}


def build_fault(spec: FaultSpec, rng: random.Random) -> BusFault:
    """The fault ``spec`` describes, every key checked.

    Raises
    ------
    FaultSpecError
        For an unknown kind, an unknown key or a bad value; the message names fault and key.
    """
    cls = KINDS.get(spec.kind)
    if cls is None:
        raise spec.unknown_kind(KINDS)
    fault = cls(spec, rng)
    spec.finish()
    return fault
