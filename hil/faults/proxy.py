"""A bus-level fault proxy between the controller's CAN channel and the drives' channel.

The proxy forwards every frame both ways (``to-drives``: from the controller's channel onto the
drives'; ``to-controller``: back) and injects the faults of :mod:`hil.faults.bus_faults` on the
way. It has two parts:

- :class:`FaultProxy`, the pure core: frames in, frames out with the time each is due; no bus,
  no clock (time is passed in [s] since the proxy started), deterministic given a seed;
- :class:`ProxyPump`, which reads both buses, feeds the core and sends what it returns at the
  time it is due;
- :class:`CoHostedProxy`, the same without threads, turned by a controller that hosts the
  emulator in its own process.

Faults apply in the order given, each to what the ones before it left (``duplicate`` then
``corrupt`` corrupts both copies). CAN error frames received on either side are counted and not
forwarded: an error frame reports the state of the bus it was seen on, and a gateway does not
carry it to another bus (``error-frames`` and ``bus-off`` make the proxy's own).
"""

from __future__ import annotations

import heapq
import itertools
import random
import threading
import time
from typing import Any, Callable, Sequence

import can

from drivers.frame_roles import FrameRoles
from drivers.hil_drive_roles import ROLES as HIL_DRIVE_ROLES
from hil.faults.bus_faults import (
    DIRECTIONS,
    TO_CONTROLLER,
    TO_DRIVES,
    BusFault,
    BusOff,
    Emission,
    FrameFault,
    Injector,
    Item,
    build_fault,
    copy_frame,
    is_sync,
)
from hil_common.fault_spec import FaultSpec

__all__ = ["DIRECTIONS", "TO_CONTROLLER", "TO_DRIVES", "CoHostedProxy", "Emission", "FaultProxy", "ProxyPump"]

#: Counters of each direction in :meth:`FaultProxy.summary`.
DIRECTION_COUNTERS = ("received", "forwarded", "injected", "blocked", "error_frames_received")


class FaultProxy:
    """The pure core of the proxy: what to send, where and when, for each frame received.

    Parameters
    ----------
    faults
        The faults, in the order they apply; each is validated here.
    seed
        Seed of every random choice (``p``, the bits ``corrupt`` flips); fault *i* draws from
        its own generator seeded with (seed, i), so adding a fault does not change the others.
    roles
        The rig protocol's frames by role (:func:`drivers.frame_roles.frame_roles`): what
        ``frame=`` and ``node=`` name and what starts a cycle; default hil-drive's.

    Raises
    ------
    FaultSpecError
        For an unknown kind or key or a bad value; the message names the fault and the key.
    """

    def __init__(self, faults: Sequence[FaultSpec], seed: int = 0, roles: FrameRoles = HIL_DRIVE_ROLES) -> None:
        self.seed = seed
        self.roles = roles
        self.faults: list[BusFault] = [
            build_fault(spec, random.Random(f"hil fault-proxy {seed} {index}"), roles)
            for index, spec in enumerate(faults)
        ]
        self._frame_faults = [f for f in self.faults if isinstance(f, FrameFault)]
        self._bus_offs = [f for f in self.faults if isinstance(f, BusOff)]
        # Bus-off reports first: at the instant of a restart they precede the frames it lets out.
        self._injectors: list[Injector | BusOff] = [
            *self._bus_offs,
            *(f for f in self.faults if isinstance(f, Injector)),
        ]
        #: SYNC frames received from the controller so far (the clock of ``at_sync``).
        self.syncs = 0
        self.counts = {direction: {name: 0 for name in DIRECTION_COUNTERS} for direction in DIRECTIONS}
        self._later: list[tuple[float, int, str, can.Message]] = []  # heap of delayed frames
        self._order = itertools.count()  # ties in the heap leave in the order they were made

    def on_frame(self, msg: can.Message, direction: str, now_s: float) -> list[Emission]:
        """Handle a frame received at ``now_s`` [s since start] travelling ``direction``.

        Returns
        -------
        list of Emission
            The frames to send now (``at_s == now_s``), in order: the frame itself unless a
            fault dropped, held or delayed it, and copies or spoofs. Delayed frames come out
            of :meth:`due`. The received object itself is never returned.

        Raises
        ------
        ValueError
            For a direction other than ``to-drives`` or ``to-controller``.
        """
        counts = self.counts.get(direction)
        if counts is None:
            raise ValueError(f"direction {direction!r}: expected one of {', '.join(DIRECTIONS)}")
        counts["received"] += 1
        if msg.is_error_frame:
            counts["error_frames_received"] += 1
            return []
        if direction == TO_DRIVES and is_sync(msg, self.roles):
            # Counted as it arrives, before any fault judges it: at_sync=N hits the N-th SYNC.
            self.syncs += 1
            for fault in self.faults:
                fault.sync(self.syncs, now_s)
        if self._blocked(now_s, direction):
            return []
        items: list[Item] = [(now_s, copy_frame(msg))]
        syncs = self.syncs
        for fault in self._frame_faults:
            items = fault.process(direction, items, now_s, syncs)
            if not items:
                break
        out = []
        for at_s, frame in items:
            if at_s <= now_s:
                out.append(Emission(now_s, direction, frame))
            else:
                heapq.heappush(self._later, (at_s, next(self._order), direction, frame))
        counts["forwarded"] += len(out)
        return out

    def due(self, now_s: float) -> list[Emission]:
        """The delayed and injected frames due up to ``now_s`` [s since start], oldest first,
        each with the time it was due (a late caller sends them late, not never)."""
        out: list[Emission] = []
        later = self._later
        while later and later[0][0] <= now_s:
            at_s, _, direction, frame = heapq.heappop(later)
            if not self._blocked(at_s, direction):
                out.append(Emission(at_s, direction, frame))
                self.counts[direction]["forwarded"] += 1
        for injector in self._injectors:
            for emission in injector.inject(now_s):
                if isinstance(injector, BusOff) or not self._blocked(emission.at_s, emission.direction):
                    out.append(emission)
                    self.counts[emission.direction]["injected"] += 1
        out.sort(key=lambda emission: emission.at_s)  # stable: ties keep their order
        return out

    def repair(self) -> None:
        """End every fault now: from here on frames pass unchanged (the bus was repaired; a
        scenario checks that nothing resumes by itself). The counters stay for the summary."""
        self._frame_faults, self._bus_offs, self._injectors = [], [], []

    def next_due_s(self) -> float | None:
        """When :meth:`due` next has something [s since start], None if nothing is scheduled
        (an ``at_sync`` fault is scheduled once its SYNC came)."""
        times = [self._later[0][0]] if self._later else []
        for injector in self._injectors:
            at_s = injector.next_s()
            if at_s is not None:
                times.append(at_s)
        return min(times) if times else None

    def _blocked(self, now_s: float, direction: str) -> bool:
        for bus_off in self._bus_offs:
            if bus_off.blocks(now_s, self.syncs):
                self.counts[direction]["blocked"] += 1
                return True
        return False

    def summary(self) -> dict[str, Any]:
        """Counters per direction and per fault, JSON-ready.

        Returns
        -------
        dict
            ``seed``; ``syncs`` (SYNCs from the controller); ``pending`` (delayed frames not
            yet due); ``directions``: ``to-drives``/``to-controller`` → received, forwarded
            (incl. copies and spoofs), injected, blocked (by bus-off),
            error_frames_received; ``faults``: one dict per fault in order, with ``kind``,
            ``source`` and its counters (``matched``, ``dropped``, ``delayed``, …).
        """
        return {
            "seed": self.seed,
            "syncs": self.syncs,
            "pending": len(self._later),
            "directions": {direction: dict(counts) for direction, counts in self.counts.items()},
            "faults": [fault.summary() for fault in self.faults],
        }


#: How long one read waits at most [s]: the stop check and the release of due frames are never
#: later than this (a due frame also shortens the wait to its time).
POLL_S = 0.05

#: How long a send may wait for room in the transmit queue [s] before it counts as an error.
SEND_TIMEOUT_S = 0.005


class ProxyPump:
    """Move frames between two buses through a :class:`FaultProxy`.

    One thread reads each bus (the calling thread of :meth:`serve` the controller's, a second
    one the drives'), so a frame waits for nothing but its own bus's wake-up; both hand it to
    the core under one lock and send what the core returns at once, also under the lock, so
    frames leave in the order the core made them. A reader's wait ends at the next due
    delayed or injected frame, which the first reader to wake releases. Each bus is read by
    one thread and written by one at a time (python-can's ``ThreadSafeBus`` contract).

    Parameters
    ----------
    controller_bus, drive_bus
        The controller's and the drives' channels (receive every frame: no filters).
    proxy
        The core.
    clock
        Monotonic clock [s].
    poll_s, send_timeout_s
        :data:`POLL_S`, :data:`SEND_TIMEOUT_S`.
    """

    def __init__(
        self,
        controller_bus: can.BusABC,
        drive_bus: can.BusABC,
        proxy: FaultProxy,
        clock: Callable[[], float] = time.monotonic,
        poll_s: float = POLL_S,
        send_timeout_s: float = SEND_TIMEOUT_S,
    ) -> None:
        self.proxy = proxy
        self.clock = clock
        self.poll_s = poll_s
        self.send_timeout_s = send_timeout_s
        #: Where frames of each direction come from and go to.
        self.source = {TO_DRIVES: controller_bus, TO_CONTROLLER: drive_bus}
        self.sink = {TO_DRIVES: drive_bus, TO_CONTROLLER: controller_bus}
        self.sent = {direction: 0 for direction in DIRECTIONS}
        self.send_errors = {direction: 0 for direction in DIRECTIONS}
        #: Latest a delayed or injected frame left after its due time [s].
        self.late_s_max = 0.0
        self.start_s: float | None = None  # clock time of the proxy's t = 0
        self._lock = threading.Lock()

    def serve(self, should_stop: Callable[[], bool]) -> None:
        """Forward until ``should_stop()`` is true (checked at least every ``poll_s``).

        Raises
        ------
        Exception
            Whatever stopped the drive-side reader (re-raised here after both stopped).
        """
        if self.start_s is None:
            self.start_s = self.clock()
        stop = threading.Event()
        failure: list[BaseException] = []

        def drive_side() -> None:
            try:
                self._read(TO_CONTROLLER, stop.is_set)
            except BaseException as error:  # noqa: BLE001 - handed to the serving thread
                failure.append(error)
                stop.set()

        thread = threading.Thread(target=drive_side, name="fault-proxy drive side", daemon=True)
        thread.start()
        try:
            self._read(TO_DRIVES, lambda: stop.is_set() or should_stop())
        finally:
            stop.set()
            thread.join()
        if failure:
            raise failure[0]

    def _read(self, direction: str, should_stop: Callable[[], bool]) -> None:
        bus, proxy, lock, clock = self.source[direction], self.proxy, self._lock, self.clock
        assert self.start_s is not None
        start_s = self.start_s
        while not should_stop():
            with lock:
                next_s = proxy.next_due_s()
            timeout = self.poll_s
            if next_s is not None:
                timeout = min(timeout, max(0.0, next_s - (clock() - start_s)))
            msg = bus.recv(timeout)
            with lock:
                now_s = clock() - start_s  # inside the lock: the core sees time in order
                if msg is not None:
                    self._send(proxy.on_frame(msg, direction, now_s), now_s)
                self._send(proxy.due(now_s), now_s)

    def _send(self, emissions: list[Emission], now_s: float) -> None:
        for at_s, direction, msg in emissions:
            if now_s - at_s > self.late_s_max:
                self.late_s_max = now_s - at_s
            try:
                self.sink[direction].send(msg, self.send_timeout_s)
            except (can.CanError, OSError):
                self.send_errors[direction] += 1
            else:
                self.sent[direction] += 1

    def summary(self) -> dict[str, Any]:
        """The core's :meth:`FaultProxy.summary` plus, per direction, frames ``sent`` and
        ``send_errors``, and ``late_s_max`` [s]."""
        with self._lock:
            summary = self.proxy.summary()
            for direction, counts in summary["directions"].items():
                counts.update(sent=self.sent[direction], send_errors=self.send_errors[direction])
            summary["late_s_max"] = self.late_s_max
        return summary


class CoHostedProxy:
    """The proxy without threads, for a controller that hosts the emulator in its own process
    (:class:`plant_emulator.cohosted.CoHostedBus`): each turn forwards what the controller
    sent, lets the emulator answer, forwards its answers back, and releases what fell due.

    A realtime loop in one Python process cannot afford the pump's thread hand-overs (each a
    wake-up and the interpreter lock: a median of about 100 µs per frame and hop, and
    milliseconds now and then); here a frame costs the core's few microseconds. Delayed frames
    leave at the first turn after their time.

    Parameters
    ----------
    proxy
        The core.
    controller_side, drive_side
        The proxy's own buses on the controller's and on the drives' channel.
    emulator_turn
        The co-hosted emulator's turn (:func:`plant_emulator.cohosted.emulator_turn`).
    clock
        Monotonic clock [s].
    """

    def __init__(
        self,
        proxy: FaultProxy,
        controller_side: can.BusABC,
        drive_side: can.BusABC,
        emulator_turn: Callable[[], None],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.proxy = proxy
        self._side = {TO_DRIVES: drive_side, TO_CONTROLLER: controller_side}  # where each direction goes
        self._source = {TO_DRIVES: controller_side, TO_CONTROLLER: drive_side}
        self._emulator_turn = emulator_turn
        self._clock = clock
        self._start_s = clock()
        self.send_errors = 0

    def turn(self) -> None:
        """One turn: controller → drives, the emulator, drives → controller, due frames."""
        now_s = self._clock() - self._start_s
        self._forward(TO_DRIVES, now_s)
        self._emulator_turn()
        self._forward(TO_CONTROLLER, now_s)
        self._send(self.proxy.due(now_s))

    def _forward(self, direction: str, now_s: float) -> None:
        source, proxy = self._source[direction], self.proxy
        while (msg := source.recv(0.0)) is not None:
            emissions = proxy.on_frame(msg, direction, now_s)
            for emission in emissions:
                # a proxy on a bus forwards within microseconds: the frame reaches the other side
                # when it was sent (plus any delay the fault gave it), not when this turn ran
                emission.msg.timestamp = msg.timestamp + (emission.at_s - now_s)
            self._send(emissions)

    def _send(self, emissions: list[Emission]) -> None:
        for _, direction, msg in emissions:
            try:
                self._side[direction].send(msg)
            except can.CanError:
                self.send_errors += 1
