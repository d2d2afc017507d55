"""``hil router``: a Zenoh router for a bench spread over machines. The controller service,
the emulator and the clients connect to it (``--zenoh-config`` with ``mode: "client"`` or a
peer's ``connect``); with an ``access_control`` section in its config file it decides who may
command and who may only read. Runs until SIGINT or SIGTERM; prints ``hil router: ready`` on
stderr once it listens.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading

import zenoh

from hil.cli.common import add_debug_flag, on_stop_signals, run
from hil.telemetry.zenoh_session import ZenohSetupError, close_session, load_config, open_session

PROG = "hil router"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil router``."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--listen", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                        help="where to listen (default tcp/127.0.0.1:7447; tcp/0.0.0.0:7447 for other machines)")
    parser.add_argument("--zenoh-config", metavar="FILE", help="Zenoh's own JSON5 router config instead (TLS, auth, ACL)")
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil router``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_router, args, PROG, (ZenohSetupError,))


def router_config(listen: str) -> zenoh.Config:
    """Router mode on ``listen``, multicast scouting off (peers found by scouting could bypass
    the router's access control)."""
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([listen]))
    config.insert_json5("connect/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def _router(args: argparse.Namespace) -> int:
    config = load_config(args.zenoh_config) if args.zenoh_config else router_config(args.listen)
    stop = threading.Event()
    with on_stop_signals(lambda name: stop.set()):
        session = open_session(config, "router")
        try:
            print(f"{PROG}: ready, listening on {args.zenoh_config or args.listen}", file=sys.stderr, flush=True)
            while not stop.wait(0.5):
                pass
        finally:
            close_session(session)
    return 0
