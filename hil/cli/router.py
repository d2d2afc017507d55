"""``hil router``: a Zenoh router for a bench spread over machines. The controller service,
the emulator and the clients connect to it (``--zenoh-config`` with ``mode: "client"`` or a
peer's ``connect``); with an ``access_control`` section in its config file it decides who may
command and who may only read. Runs until SIGINT or SIGTERM; prints ``hil router: ready`` on
stderr once it listens.

An authenticated bench (TLS, user/password, access control; docs/deployment.md, "An authenticated bench"):

    hil router --make-deployment bench/ --listen tls/10.0.0.5:7447   # certificates, passwords, configs
    hil router --zenoh-config bench/router.json5

With a config that enables access control or user/password authentication, every refusal is
one line on stderr (``--no-log-denials``: none): a message access control dropped
(``hil router: denied: user reader (session c7264fb7): Query (ingress) on hil/scara/cmd/start``)
and a session refused (``hil router: refused a session: wrong password``). Zenoh itself logs
those only at TRACE and DEBUG level; ``RUST_LOG`` is honoured on top.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from typing import Callable

import zenoh

from hil.cli.common import ArgumentParser, add_debug_flag, on_stop_signals, output_directory, run, zenoh_endpoint
from hil.telemetry.deployment import USERS, DeploymentError, make_deployment
from hil.telemetry.router_log import DIRECTIVES, DenialLog, strip_colours
from hil.telemetry.zenoh_session import ZenohSetupError, close_session, load_config, open_session

PROG = "hil router"

#: The listening endpoint unless told otherwise, and that of ``--make-deployment``.
DEFAULT_LISTEN, DEFAULT_DEPLOYMENT_LISTEN = "tcp/127.0.0.1:7447", "tls/127.0.0.1:7447"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil router``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--listen",
        metavar="ENDPOINT",
        type=zenoh_endpoint,
        help=f"where to listen (default {DEFAULT_LISTEN}; tcp/0.0.0.0:7447 for other machines); "
        f"with --make-deployment the tls/HOST:PORT the clients connect to "
        f"(default {DEFAULT_DEPLOYMENT_LISTEN})",
    )
    parser.add_argument(
        "--zenoh-config", metavar="FILE", help="Zenoh's own JSON5 router config instead (TLS, auth, ACL)"
    )
    parser.add_argument(
        "--log-denials",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="one stderr line per message dropped by access control and per session refused "
        "(default: on when the config enables access control or user/password authentication)",
    )
    parser.add_argument(
        "--make-deployment",
        metavar="DIR",
        type=output_directory,
        help="write an authenticated bench into DIR (a throw-away CA, the router's certificate, "
        "passwords, router and client configs) and exit",
    )
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil router``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_router, args, PROG, (ZenohSetupError, DeploymentError))


def router_config(listen: str) -> zenoh.Config:
    """Router mode on ``listen``, multicast scouting off (peers found by scouting could bypass
    the router's access control)."""
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([listen]))
    config.insert_json5("connect/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def refuses_anything(config: zenoh.Config) -> bool:
    """Whether ``config`` enables access control or user/password authentication."""
    return bool(
        json.loads(config.get_json("access_control/enabled"))
        or json.loads(config.get_json("transport/auth/usrpwd/dictionary_file"))
    )


def multicast_warning(config: zenoh.Config, path: str) -> str | None:
    """What to say about a router config file that leaves multicast scouting on (zenoh's
    default), or None."""
    if json.loads(config.get_json("scouting/multicast/enabled")) is False:
        return None
    return (
        f"{path} leaves multicast scouting on: peers that find each other that way can talk around "
        "this router and its access control (scouting/multicast/enabled: false)"
    )


def _router(args: argparse.Namespace) -> int:
    if args.make_deployment:
        return _make_deployment(args.make_deployment, args.listen or DEFAULT_DEPLOYMENT_LISTEN)
    listen = args.listen or DEFAULT_LISTEN
    config = load_config(args.zenoh_config) if args.zenoh_config else router_config(listen)
    log_denials = refuses_anything(config) if args.log_denials is None else args.log_denials
    if args.zenoh_config and (warning := multicast_warning(config, args.zenoh_config)):
        print(f"{PROG}: warning: {warning}", file=sys.stderr, flush=True)
    endpoints = json.loads(config.get_json("listen/endpoints")) if args.zenoh_config else [listen]
    stop = threading.Event()
    with on_stop_signals(lambda name: stop.set()):
        restore = _log_denials() if log_denials else None
        try:
            session = open_session(config, "router")
            try:
                where = ", ".join(map(str, endpoints)) + (f" ({args.zenoh_config})" if args.zenoh_config else "")
                print(
                    f"{PROG}: ready, listening on {where}" + ("; logging refusals" if log_denials else ""),
                    file=sys.stderr,
                    flush=True,
                )
                while not stop.wait(0.5):
                    pass
            finally:
                close_session(session)
        finally:
            if restore is not None:
                restore()
    return 0


def _make_deployment(directory: str, listen: str) -> int:
    made = make_deployment(directory, listen)
    print(f"{PROG}: wrote an authenticated bench for {made.endpoint} into {made.directory}:")
    print(f"  {made.router.name:<15} hil router --zenoh-config {made.router}")
    for user in USERS:
        print(f"  {made.clients[user].name:<15} --zenoh-config for the {user}'s processes")
    print(
        f"  {made.ca_certificate.name:<15} the throw-away CA's certificate (its key is gone); router-cert.pem, "
        "router-key.pem: the router's"
    )
    print("  passwords.txt   user:password per line; the client configs hold the passwords: keep them private")
    return 0


def _log_denials() -> Callable[[], None]:
    """Send zenoh's log (which it prints on file descriptor 1) through a :class:`DenialLog`
    and on to stderr; returns what puts file descriptor 1 back.

    The thread reading the pipe must keep up with zenoh (a full pipe would stall the router's
    threads as they log): it drops a line let through by access control after one substring
    test, which keeps up with tens of thousands of lines a second.
    """
    os.environ["RUST_LOG"] = ",".join([os.environ.get("RUST_LOG") or "warn", *DIRECTIVES])
    os.environ.setdefault("NO_COLOR", "1")
    sys.stdout.flush()
    saved = os.dup(1)
    read_end, write_end = os.pipe()
    os.dup2(write_end, 1)
    os.close(write_end)
    relay = threading.Thread(target=_relay, args=(read_end,), name="hil-router-log", daemon=True)
    relay.start()
    zenoh.init_log_from_env_or(",".join(["warn", *DIRECTIVES]))  # used if RUST_LOG does not parse

    def restore() -> None:
        sys.stdout.flush()
        os.dup2(saved, 1)  # closes the pipe's last write end: the relay reads to its end and stops
        os.close(saved)
        relay.join(timeout=2.0)

    return restore


def _relay(read_end: int) -> None:
    log = DenialLog()
    with open(read_end, encoding="utf-8", errors="replace") as pipe:
        for line in pipe:
            notice, mine = log.feed(line, time.monotonic())
            if notice is not None:
                print(f"{PROG}: {notice}", file=sys.stderr, flush=True)
            elif not mine and line.strip():
                sys.stderr.write(strip_colours(line))
                sys.stderr.flush()
