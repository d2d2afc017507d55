"""The Zenoh session of every hil process, from the command line.

Default (no ``--zenoh-config``): peer mode on loopback with multicast scouting off. One
process *listens* on the hub endpoint (``--zenoh-endpoint``, default
``tcp/127.0.0.1:7447``): the controller service. Every other process (emulator, monitor,
recorder, ``hil cmd``) connects to it and also listens on a free loopback port, so that
Zenoh's gossip links them to each other directly (peers do not route for each other).

``--zenoh-config FILE`` takes Zenoh's own JSON5 configuration instead, passed through
unchanged (a client of a router on another machine, TLS, authentication): it is not
re-modelled here. An authenticated bench's client configs (TLS to a router that checks user
names, passwords and an access-control policy) come from ``configs/zenoh/deploy/``, filled in
by ``hil router --make-deployment`` (:mod:`hil.telemetry.deployment`).

The controller's state publisher never waits on a congested link: the default configuration
sets ``transport/link/tx/queue/congestion_control/drop/wait_before_drop`` to 0 (zenoh's
default waits up to 1 ms before dropping).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import zenoh

from hil_common.config import ConfigError

#: The controller service's listening endpoint unless told otherwise.
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

#: The two roles of the default configuration.
LISTEN, CONNECT = "listen", "connect"

_ENDPOINT = re.compile(r"^(tcp|tls|udp|quic)/[^:/]+:\d{1,5}$")


class ZenohSetupError(RuntimeError):
    """The Zenoh session could not be configured or opened; says which file or endpoint."""


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """``--zenoh-endpoint`` and ``--zenoh-config``, the same for every process."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--zenoh-endpoint",
        default=DEFAULT_ENDPOINT,
        metavar="ENDPOINT",
        help=f"the controller service listens here, the others connect (default {DEFAULT_ENDPOINT})",
    )
    group.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="Zenoh's own JSON5 config file instead of the loopback default (router, TLS, auth)",
    )


def default_config(endpoint: str, role: str) -> zenoh.Config:
    """The loopback peer configuration.

    Parameters
    ----------
    endpoint
        The hub, e.g. ``tcp/127.0.0.1:7447``.
    role
        :data:`LISTEN` (the controller service) or :data:`CONNECT` (every other process).

    Raises
    ------
    ZenohSetupError
        When ``endpoint`` is not ``PROTOCOL/HOST:PORT``.
    """
    if not _ENDPOINT.match(endpoint):
        raise ZenohSetupError(f"--zenoh-endpoint {endpoint!r} is not PROTOCOL/HOST:PORT, e.g. {DEFAULT_ENDPOINT}")
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("transport/link/tx/queue/congestion_control/drop/wait_before_drop", "0")
    if role == LISTEN:
        config.insert_json5("listen/endpoints", json.dumps([endpoint]))
        config.insert_json5("connect/endpoints", "[]")
    else:
        config.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
        # retry the hub quickly: the service may start after its clients
        config.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 1.5}")
    return config


def load_config(path: str | Path) -> zenoh.Config:
    """Zenoh's JSON5 configuration file, as is.

    Raises
    ------
    ConfigError
        Naming the file and what Zenoh said about it.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, "", "no such Zenoh config file")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as error:
        raise ConfigError(path, "", f"not a valid Zenoh config: {_short(error)}") from None


def config_from_args(args: argparse.Namespace, role: str) -> zenoh.Config:
    """The session configuration the command line asks for (see :func:`add_zenoh_arguments`)."""
    if getattr(args, "zenoh_config", None):
        return load_config(args.zenoh_config)
    return default_config(getattr(args, "zenoh_endpoint", DEFAULT_ENDPOINT), role)


def open_session(config: zenoh.Config, what: str = "") -> zenoh.Session:
    """``zenoh.open``, with a one-line error instead of Zenoh's.

    Close the session in a ``finally`` (or use it as a context manager): a process with an
    open session and callbacks does not exit.

    Raises
    ------
    ZenohSetupError
        When the session cannot be opened (e.g. the listening port is taken).
    """
    try:
        return zenoh.open(config)
    except zenoh.ZError as error:
        where = f" ({what})" if what else ""
        raise ZenohSetupError(f"cannot open the Zenoh session{where}: {_short(error)}") from None


def close_session(session: zenoh.Session) -> None:
    """Close a session (a second close is harmless); typed, since zenoh's stub leaves
    ``close`` untyped."""
    session.close()  # type: ignore[no-untyped-call]


def _short(error: BaseException) -> str:
    """Zenoh's message without the source location it appends (`` at /root/.cargo/...``)."""
    return re.sub(r"\s+at /\S+\.rs:\d+\.?", "", str(error)).strip()
