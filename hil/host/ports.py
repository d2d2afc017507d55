"""A free TCP port on loopback, for a Zenoh session that listens there (``hil demo``, the
fault scenarios' stand, the telemetry benchmark, the tests)."""

from __future__ import annotations

import socket


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (another process may take it before
    it is bound again)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])
