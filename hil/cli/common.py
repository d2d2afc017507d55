"""What every subcommand shares: one-line errors with exit status 2, ``--debug`` for tracebacks."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from contextlib import contextmanager
from types import FrameType
from typing import Callable, Iterator

from hil.config import ConfigError

class UsageError(ValueError):
    """A command-line argument that cannot be used (e.g. a non-positive period)."""


#: Errors that are the user's input, not our bug: one line, exit status 2.
USAGE_ERRORS: tuple[type[BaseException], ...] = (ConfigError, UsageError)


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    """``--debug``: show the full traceback instead of a one-line error."""
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")


def run(command: Callable[[argparse.Namespace], int], args: argparse.Namespace, prog: str,
        usage_errors: tuple[type[BaseException], ...] = ()) -> int:
    """Run a subcommand; map input errors to exit 2 and other failures to exit 1, each one line.

    Parameters
    ----------
    command
        The subcommand body; returns the exit status.
    args
        Parsed arguments (must have ``debug``).
    prog
        Name shown before the message, e.g. ``hil simulate``.
    usage_errors
        Extra exception types that mean bad input (exit 2).
    """
    try:
        return command(args)
    except USAGE_ERRORS + usage_errors as error:
        if args.debug:
            raise
        print(f"{prog}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # noqa: BLE001 - the CLI's last line of defence
        if args.debug:
            raise
        print(f"{prog}: error: {type(error).__name__}: {error} (run with --debug for the traceback)", file=sys.stderr)
        return 1


@contextmanager
def on_stop_signals(stop: Callable[[str], None]) -> Iterator[None]:
    """While inside, SIGINT and SIGTERM call ``stop(signal name)`` instead of ending the
    process (so the process can shut its bus, session and files down itself); the previous
    handlers come back on the way out. Only the main thread may install handlers: elsewhere
    (tests calling ``main``) nothing is installed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        stop(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
