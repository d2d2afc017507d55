"""Both nodes in one process: the controller's bus lets a co-hosted emulator run in its waits.

Where there is no vcan0, ``hil demo`` and the lockstep benchmark put the emulator and the
controller on python-can's virtual bus in one process. A thread per node would make them take
turns on the GIL at the interpreter's switch interval (5 ms), so instead the controller's bus
hands the emulator its turn: before every receive, and every :data:`WAIT_SLICE_S` while a
receive waits, the emulator handles whatever frames are waiting for it. The frames still cross a python-can bus, encoded and
checked at both ends, exactly as on vcan0.
"""

from __future__ import annotations

import queue
import time
from typing import Any, Callable

import can
from can.interfaces.virtual import VirtualBus

#: While a receive waits for a frame, the co-hosted node gets its turn at least this often [s].
WAIT_SLICE_S = 0.0005


class CoHostedBus(can.BusABC):
    """A python-can bus that runs ``service`` (the co-hosted node's turn) around its I/O.

    Parameters
    ----------
    bus
        The controller's own bus (e.g. ``can.Bus(interface="virtual", channel=NAME)``).
    service
        Called with no arguments; must not block (e.g. ``lambda: emulator.poll(0.0)``).
    """

    def __init__(self, bus: can.BusABC, service: Callable[[], Any], **kwargs: Any) -> None:
        self._bus = bus
        self._service = service
        self.emulator: Any = None  # the emulator it turns, for its summary (set by its maker)
        self.channel_info = f"co-hosted {bus.channel_info}"
        super().__init__(channel=str(getattr(bus, "channel_id", "co-hosted")), **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send. The co-hosted node handles it at the next receive, in order: nothing is
        expected back before then."""
        self._bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The co-hosted node's turn, then the next frame that passes the filters (the lean
        path of ``BusABC.recv``: one filter pass, no per-frame logging)."""
        msg, _ = self._recv_internal(timeout)
        if msg is None or self._passes(msg):
            return msg
        return super().recv(timeout)  # a filtered-out frame: the general loop with its deadline

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        # BusABC.set_filters' hook (also run by BusABC.__init__): the filters as a table for _passes.
        self._filter_table = filter_table(filters)

    def _passes(self, msg: can.Message) -> bool:
        """``BusABC._matches_filters``, one set look-up per distinct mask."""
        table = self._filter_table
        if table is None:
            return True
        key_id, extended = msg.arbitration_id, msg.is_extended_id
        for mask, keys in table:
            if (key_id & mask, extended) in keys:
                return True
        return False

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # The wrapped bus's own _recv_internal: this bus's recv() applies the filters once.
        self._service()
        msg, _ = self._bus._recv_internal(0.0)
        if msg is None and timeout:
            # Nothing yet: wait in slices, the co-hosted node's turn before each. A frame that
            # another thread sends it meanwhile (canopen's SDO client, while its Notifier
            # thread waits here) is then answered within a slice, not after the whole wait.
            deadline = time.monotonic() + timeout
            while True:
                self._service()
                remaining = deadline - time.monotonic()
                msg, _ = self._bus._recv_internal(min(remaining, WAIT_SLICE_S) if remaining > 0 else 0.0)
                if msg is not None or remaining <= WAIT_SLICE_S:
                    break
        return msg, False

    def shutdown(self) -> None:
        """Shut the wrapped bus down too."""
        super().shutdown()
        self._bus.shutdown()


def filter_table(filters: can.typechecking.CanFilters | None) -> list[tuple[int, frozenset[tuple[int, bool]]]] | None:
    """python-can receive filters as (mask, {(can_id & mask, extended)}) per distinct mask;
    None for no filters (every frame passes).

    A filter passes a frame when ``frame id & can_mask == can_id & can_mask`` and, if it has an
    ``extended`` key, the frame's is_extended_id equals it (``BusABC.set_filters``): a frame
    passes the table when (id & mask, is_extended_id) is in the set of some mask. A filter
    without ``extended`` is in its set with both."""
    if not filters:
        return None
    table: dict[int, set[tuple[int, bool]]] = {}
    for entry in filters:
        mask = entry["can_mask"]
        keys = table.setdefault(mask, set())
        for extended in (entry["extended"],) if "extended" in entry else (False, True):
            keys.add((entry["can_id"] & mask, extended))
    return [(mask, frozenset(keys)) for mask, keys in table.items()]


def emulator_turn(
    emulator: Any, bus: "LeanVirtualBus", housekeeping_s: float, clock: Callable[[], float] = time.monotonic
) -> Callable[[], None]:
    """The co-hosted emulator's turn for :class:`CoHostedBus`: handle the frames waiting on
    its ``bus``, and do its housekeeping (watchdogs, periodic STATUS, realtime advance) every
    ``housekeeping_s`` [s] of ``clock`` (its monotonic clock); a turn with nothing to do
    costs one queue check and one clock reading.

    The housekeeping is on the wall clock, and a lockstep cycle takes a fraction of a period:
    doing it at every turn that has frames (twice a cycle where the controller's read drains
    the bus before its SYNC) gives the same frames, only at more instants."""
    waiting = bus.queue
    due = [0.0]

    def turn() -> None:
        if not waiting.empty():
            emulator.take_frames()
        now = clock()
        if now >= due[0]:
            emulator.housekeeping(now)
            due[0] = now + housekeeping_s

    return turn


class LeanVirtualBus(VirtualBus):
    """python-can's virtual bus, with a cheaper copy of each sent frame.

    ``VirtualBus.send`` deep-copies every message for every receiver, which is two thirds of
    the cost of a frame here; a new :class:`can.Message` with a copy of the data bytes is the
    same isolation (the receiver gets its own object and buffer) for a tenth of it. Its
    receive queue is a ``queue.SimpleQueue`` (C, unbounded) instead of a locked
    ``queue.Queue``. Interworks with plain virtual buses on the same channel.
    """

    def __init__(self, channel: str, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        lean: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        with can.interfaces.virtual.channels_lock:
            self.channel[self.channel.index(self.queue)] = lean  # type: ignore[call-overload]
        self.queue = lean  # type: ignore[assignment]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Queue an independent copy of ``msg`` for every other bus on the channel, stamped with
        the time of sending (wall clock, as python-can's) unless it carries a stamp of its own
        (a frame a co-hosted proxy forwards keeps the time it reached the proxy)."""
        if not self._open:  # VirtualBus._check_if_open, without its call on the way through
            self._check_if_open()
        stamp = msg.timestamp or time.time()
        own, channel_id = self.queue, self.channel_id
        for bus_queue in self.channel:
            if bus_queue is own and not self.receive_own_messages:
                continue
            try:
                bus_queue.put(copy_message(msg, stamp, channel_id, bus_queue is not own), True, timeout)
            except queue.Full:
                raise can.CanOperationError("Could not send message to one or more recipients") from None

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Without filters, straight from the queue; with filters, ``BusABC.recv``."""
        if self._filters is None:
            return self._recv_internal(timeout)[0]
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            self._check_if_open()
        frames = self.queue
        try:
            if not timeout:
                # A poll mostly finds the queue empty: a look is cheaper than queue.Empty's raise.
                return (None if frames.empty() else frames.get_nowait()), False
            return frames.get(block=True, timeout=timeout), False
        except queue.Empty:  # waited in vain, or another thread took it after the look
            return None, False


def copy_message(msg: can.Message, stamp: float, channel: Any, is_rx: bool) -> can.Message:
    """What ``can.Message(timestamp=stamp, arbitration_id=msg.arbitration_id, ...,
    data=bytes(msg.data), channel=channel, is_rx=is_rx)`` makes of ``msg``, a third of the
    cost: every slot set directly (``tests/plant_emulator/test_cohosted.py`` checks that none
    is left out). FD, bit-rate-switch and error-state flags are not carried over, as python-can's
    constructor called so would not."""
    copy = can.Message.__new__(can.Message)  # no __init__: the slots are set below
    copy.timestamp = stamp
    copy.arbitration_id = msg.arbitration_id
    copy.is_extended_id = msg.is_extended_id
    copy.is_remote_frame = remote = msg.is_remote_frame
    copy.is_error_frame = msg.is_error_frame
    copy.channel = channel
    data = msg.data
    copy.data = bytearray() if data is None or remote else bytearray(data)
    copy.dlc = len(copy.data) if msg.dlc is None else msg.dlc
    copy.is_fd = False
    copy.is_rx = is_rx
    copy.bitrate_switch = False
    copy.error_state_indicator = False
    return copy
