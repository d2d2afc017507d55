"""The controller service on Zenoh: command and config queryables, liveliness, telemetry.

One queryable on ``hil/<rig>/cmd/*`` takes every verb (one per verb next to a catch-all
would answer twice); it and the ``hil/<rig>/config`` queryable use FIFO channels drained by
threads of their own, never Python callbacks (those run on a thread Zenoh keeps alive, and
slow a 1 kHz loop in the same process). Every query is answered inside ``with query:``, which
finalises it: otherwise the client waits for its timeout after the reply.

The threads poll their channel every :data:`POLL_S` rather than block in ``recv()``, so that
:meth:`ServiceEndpoint.close` can end and join them: a thread still inside a Zenoh call when
the interpreter exits is killed there, and the process aborts ("FATAL: exception not
rethrown", seen in the VM).
"""

from __future__ import annotations

import threading
from typing import Any, Callable

import zenoh

from hil.service.controller_service import ControllerService
from hil.telemetry import messages
from hil.telemetry.keys import RigKeys, verb_of
from hil.telemetry.publisher import TelemetryPublisher

#: How often the answering threads look for a query [s] (a command waits at most this long).
POLL_S = 0.01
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
    """

    def __init__(self, service: ControllerService, session: zenoh.Session, json_state: bool = False) -> None:
        self.service = service
        self.session = session
        self.keys = RigKeys(service.rig.name)
        client = service.client
        self.publisher = TelemetryPublisher(
            session, self.keys, service.robot.arm.forward_kinematics, service.rig.period_s,
            lossless=not service.realtime, status=service.status,
            bus_counters=lambda: (client.frames_in + client.frames_out, client.data_bytes_in + client.data_bytes_out),
            bitrate_bit_s=service.rig.bus.bitrate_bit_s, json_state=json_state,
        )
        service.attach(self.publisher)
        self._commands = session.declare_queryable(self.keys.commands, zenoh.handlers.FifoChannel(64))
        self._config = session.declare_queryable(self.keys.config, zenoh.handlers.FifoChannel(16))
        self._threads = [
            threading.Thread(target=self._answer, args=(self._commands, self._command_reply), name="hil-commands", daemon=True),
            threading.Thread(target=self._answer, args=(self._config, self._config_reply), name="hil-config", daemon=True),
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
        self.publisher.event("mode", f"controller service of rig {self.service.rig.name} up, mode {self.service.mode}",
                             mode=self.service.mode)
        self.publisher.status_changed()

    def close(self) -> None:
        """Publish what is queued, end the answering threads (a command being carried out is
        answered first) and withdraw the token; the caller closes the session."""
        self.publisher.event("mode", f"controller service of rig {self.service.rig.name} going down", mode=self.service.mode)
        self.publisher.stop()
        self._closing.set()
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout=COMMAND_JOIN_S)
        if self._token is not None:
            self._token.undeclare()

    def _answer(self, queryable: Any, reply: Callable[[zenoh.Query], tuple[bool, bytes]]) -> None:
        while not self._closing.is_set():
            try:
                query = queryable.try_recv()
            except zenoh.ZError:  # the session closed: done
                return
            if query is None:
                self._closing.wait(POLL_S)
                continue
            with query:
                try:
                    ok, payload = reply(query)
                except Exception as error:  # noqa: BLE001 - answer, whatever happened
                    ok, payload = False, messages.dumps(messages.reply_refused("?", f"internal error: {error}"))
                try:
                    if ok:
                        query.reply(query.key_expr, payload, encoding=zenoh.Encoding(messages.JSON_ENCODING))
                    else:
                        query.reply_err(payload, encoding=zenoh.Encoding(messages.JSON_ENCODING))
                except zenoh.ZError:
                    return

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

    def _command_reply(self, query: zenoh.Query) -> tuple[bool, bytes]:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        verb = verb_of(str(query.key_expr))
        reply = self.service.handle(verb, payload)
        return bool(reply["ok"]), messages.dumps(reply)

    def _config_reply(self, query: zenoh.Query) -> tuple[bool, bytes]:
        return True, messages.dumps(self.service.config())
