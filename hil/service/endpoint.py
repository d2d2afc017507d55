"""The controller service on Zenoh: command and config queryables, liveliness, telemetry.

Two queryables take the commands, each with a callback run in a Python thread of its own
that zenoh-python keeps (``indirect``: blocked in Rust between queries):

- ``hil/<rig>/cmd/estop``, declared *complete*: zenoh's default query target (best matching)
  sends an estop query to it alone, so an estop never waits behind the other commands'
  queries; its callback carries it out at once (:meth:`ControllerService.estop`, which takes
  no lock a command holds), in that thread: one hand-over less between threads, each of
  which waits for the interpreter lock;
- ``hil/<rig>/cmd/*`` for every other verb (one queryable per verb next to a catch-all would
  answer twice): its callback only sorts, in microseconds, into a bounded queue
  (:data:`COMMAND_QUEUE`) answered one at a time by the command thread, or, when that is
  full, answers ``busy`` at once: every query gets a reply, never silence. An estop query
  reaches this queryable too (both match its key): it is finalised here without a reply, the
  estop queryable answers it.

A command's deadline is its sender's timeout, sent as the query's attachment (JSON
``{"timeout_s": T}``, :func:`deadline_of`); the service withdraws a command not carried out
by :data:`DEADLINE_SHARE` of it, so that a client that gave up never sees it carried out
later. Without one, :data:`hil.service.controller_service.COMMAND_TIMEOUT_S` applies.

The ``hil/<rig>/config`` queryable and the router watch are polled by threads of their own
every :data:`POLL_S`. Every query is answered inside ``with query:``, which finalises it:
otherwise the client waits for its timeout after the reply. The threads wait on Python
queues, never inside a Zenoh call, so that :meth:`ServiceEndpoint.close` can end and join
them: a thread still inside a Zenoh call when the interpreter exits is killed there, and the
process aborts ("FATAL: exception not rethrown", seen in the VM).
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from typing import Any

import zenoh

from hil.loop.realtime import set_rt_priority
from hil.service.controller_service import COMMAND_TIMEOUT_S, ControllerService
from hil.telemetry import messages
from hil.telemetry.keys import RigKeys, Verb, verb_of
from hil.telemetry.publisher import TelemetryPublisher

#: How often the config thread looks for a query [s].
POLL_S = 0.01
#: Commands (not estops) that may wait for the command thread; one more is answered ``busy``.
COMMAND_QUEUE = 32
#: The share of its sender's timeout after which a command is withdrawn (the rest is for
#: the reply's way back).
DEADLINE_SHARE = 0.8
#: The longest deadline a sender may ask for [s].
MAX_TIMEOUT_S = 600.0
#: How long closing waits for a command being carried out [s].
COMMAND_JOIN_S = 15.0


#: How often the endpoint looks at the session's routers [s].
LINK_POLL_S = 0.1


class ServiceEndpoint:
    """Puts a :class:`ControllerService` on a Zenoh session.

    Parameters
    ----------
    service
        The service; gets a :class:`TelemetryPublisher` attached.
    session
        An open session (the caller closes it, after :meth:`close`).
    json_state
        Publish state samples in their JSON form.
    estop_priority
        SCHED_FIFO priority the estop's callback thread takes at its first estop (the loop's,
        where the loop has one; 0: none): that thread waits for the interpreter lock behind the
        loop, the emulator and the publisher, and at normal priority the host may also keep it
        waiting for a processor.
    """

    def __init__(
        self, service: ControllerService, session: zenoh.Session, json_state: bool = False, estop_priority: int = 0
    ) -> None:
        self.service = service
        self.estop_priority = estop_priority
        self._estop_thread_raised = False
        self.session = session
        self.keys = RigKeys(service.rig.name)
        health = service.drives.health
        self.publisher = TelemetryPublisher(
            session,
            self.keys,
            service.robot.arm.forward_kinematics,
            service.rig.period_s,
            lossless=not service.realtime,
            status=service.status,
            bus_counters=lambda: (health.frames_in + health.frames_out, health.data_bytes_in + health.data_bytes_out),
            bitrate_bit_s=service.rig.bus.bitrate_bit_s,
            json_state=json_state,
        )
        service.attach(self.publisher)
        # (query, verb, deadline [monotonic ns]) for the command thread
        self._queued: queue.Queue[tuple[zenoh.Query, str, int]] = queue.Queue(COMMAND_QUEUE)
        #: Queries answered ``busy`` (the command queue was full).
        self.busy_replies = 0
        self._estop: Any = session.declare_queryable(
            self.keys.command(Verb.ESTOP), zenoh.handlers.Callback(self._carry_out_estop, indirect=True), complete=True
        )
        self._commands: Any = session.declare_queryable(
            self.keys.commands, zenoh.handlers.Callback(self._sort_query, indirect=True)
        )
        self._config = session.declare_queryable(self.keys.config, zenoh.handlers.FifoChannel(16))
        self._threads = [
            threading.Thread(target=self._take_commands, name="hil-commands", daemon=True),
            threading.Thread(target=self._answer_config, name="hil-config", daemon=True),
        ]
        self._token: Any = None
        self._closing = threading.Event()
        self._threads.append(threading.Thread(target=self._watch_routers, name="hil-zenoh-link", daemon=True))

    def start(self) -> None:
        """Start publishing and answering; declare ``hil/<rig>/alive/controller``."""
        self.publisher.start()
        for thread in self._threads:
            thread.start()
        self._token = self.session.liveliness().declare_token(self.keys.alive_token("controller"))
        self.publisher.event(
            messages.EventKind.MODE,
            f"controller service of rig {self.service.rig.name} up, mode {self.service.mode}",
            mode=self.service.mode,
        )
        self.publisher.status_changed()

    def close(self) -> None:
        """Publish what is queued, end the answering threads (a command being carried out is
        answered first) and withdraw the token; the caller closes the session."""
        self.publisher.event(
            messages.EventKind.MODE,
            f"controller service of rig {self.service.rig.name} going down",
            mode=self.service.mode,
        )
        self.publisher.stop()
        self._estop.undeclare()
        self._commands.undeclare()  # no more queries sorted; those queued are answered
        self._closing.set()
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout=COMMAND_JOIN_S)
        if self._token is not None:
            self._token.undeclare()

    def _carry_out_estop(self, query: zenoh.Query) -> None:
        """The estop queryable's callback thread: the estop now, then its reply."""
        if self.estop_priority and not self._estop_thread_raised:
            self._estop_thread_raised = True  # once: this thread serves only the estop queryable
            set_rt_priority(self.estop_priority)
        payload = query.payload.to_bytes() if query.payload is not None else b""
        reply = self.service.handle(Verb.ESTOP, payload)  # never raises; an estop is never refused
        self._send(query, bool(reply["ok"]), messages.dumps(reply))

    def _sort_query(self, query: zenoh.Query) -> None:
        """The commands' callback thread: a command to the bounded queue, or ``busy`` at
        once; returns within microseconds."""
        verb = verb_of(str(query.key_expr))
        if verb == Verb.ESTOP:  # the estop queryable has it too, and answers it
            with query:
                return
        item = (query, verb, deadline_of(query, time.monotonic_ns()))
        try:
            self._queued.put_nowait(item)
        except queue.Full:
            self.busy_replies += 1
            reply = messages.reply_refused(
                verb, f"busy: {COMMAND_QUEUE} commands are waiting; try again", busy=True, mode=self.service.mode
            )
            self._send(query, False, messages.dumps(reply))

    def _take_commands(self) -> None:
        """The command thread: answer each queued query, in order, until closed (then what
        is left is answered too)."""
        while True:
            try:
                query, verb, deadline_ns = self._queued.get(timeout=POLL_S)
            except queue.Empty:
                if self._closing.is_set():
                    return
                continue
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                reply = self.service.handle(verb, payload, deadline_ns)
            except Exception as error:  # noqa: BLE001 - answer, whatever happened
                reply = messages.reply_refused(verb, f"internal error: {error}")
            self._send(query, bool(reply["ok"]), messages.dumps(reply))

    @staticmethod
    def _send(query: zenoh.Query, ok: bool, payload: bytes) -> None:
        """Reply and finalise. A reply takes its query's QoS: ``hil cmd`` asks for congestion
        control BLOCK, so that replies are not dropped on a link congested by telemetry (200
        concurrent commands lost 33 of 20 000 replies with the default, DROP)."""
        with query:
            try:
                if ok:
                    query.reply(query.key_expr, payload, encoding=zenoh.Encoding(messages.JSON_ENCODING))
                else:
                    query.reply_err(payload, encoding=zenoh.Encoding(messages.JSON_ENCODING))
            except zenoh.ZError:
                pass  # the session closed, or the client is gone: nobody to tell

    def _answer_config(self) -> None:
        """The config thread: every :data:`POLL_S`, answer what queries came."""
        while not self._closing.is_set():
            try:
                query = self._config.try_recv()
            except zenoh.ZError:  # the session closed: done
                return
            if query is None:
                self._closing.wait(POLL_S)
                continue
            try:
                payload = messages.dumps(self.service.config())
            except Exception as error:  # noqa: BLE001 - answer, whatever happened
                self._send(query, False, messages.dumps(messages.reply_refused("config", f"internal error: {error}")))
                continue
            self._send(query, True, payload)

    def _watch_routers(self) -> None:
        """Every :data:`LINK_POLL_S`: has the session lost every router it had? Then tell the
        service (the rig's ``[service] zenoh_loss``), and again when one is back. Peers that
        come and go (monitors on a bench) are no loss."""
        had_router = False
        while not self._closing.wait(LINK_POLL_S):
            try:
                routers = len(self.session.info.routers_zid())
            except zenoh.ZError:  # the session closed: done
                return
            if routers and not had_router:
                self.service.on_zenoh_link(True)
            elif had_router and not routers:
                self.service.on_zenoh_link(False)
            had_router = routers > 0


def deadline_of(query: zenoh.Query, received_ns: int) -> int:
    """When the service gives up on a command [monotonic ns]: :data:`DEADLINE_SHARE` of the
    sender's timeout (the query's attachment, JSON ``{"timeout_s": T}``, 0 < T ≤
    :data:`MAX_TIMEOUT_S`) after ``received_ns``; without a usable one,
    :data:`hil.service.controller_service.COMMAND_TIMEOUT_S`."""
    timeout_s = COMMAND_TIMEOUT_S / DEADLINE_SHARE
    attachment = query.attachment
    if attachment is not None:
        try:
            asked = json.loads(attachment.to_bytes()).get("timeout_s")
        except (ValueError, AttributeError, RecursionError):
            asked = None
        if (
            isinstance(asked, (int, float))
            and not isinstance(asked, bool)
            and math.isfinite(asked)
            and 0 < asked <= MAX_TIMEOUT_S
        ):
            timeout_s = float(asked)
    return received_ns + int(DEADLINE_SHARE * timeout_s * 1e9)
