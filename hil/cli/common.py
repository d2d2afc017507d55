"""What every subcommand shares: one-line errors with exit status 2, ``--debug`` for tracebacks."""

from __future__ import annotations

import argparse
import sys
from typing import Callable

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
