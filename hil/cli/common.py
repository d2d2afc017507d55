"""What every subcommand shares: one-line errors with exit status 2, ``--debug`` for tracebacks,
and the argparse ``type=`` checks that refuse a bad argument before any work starts.

Each ``type=`` factory returns a function argparse calls on the argument's text; a value out of
range is an :class:`argparse.ArgumentTypeError` whose message states the range, which
:class:`ArgumentParser` prints as one line (``hil simulate: error: argument --duration: must be
a number in (0, 600] s; got 'inf' (see --help)``) with exit status 2.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Callable, Iterator, NoReturn

from hil.service.commands import MAX_DURATION_S
from hil_common.config import ConfigError


class UsageError(ValueError):
    """A command-line argument that cannot be used (e.g. a non-positive period)."""


#: Errors that are the user's input, not our bug: one line, exit status 2.
USAGE_ERRORS: tuple[type[BaseException], ...] = (ConfigError, UsageError)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error (exit status 2) instead of the usage and the error."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    """``--debug``: show the full traceback instead of a one-line error."""
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")


# -- the rig and its bus: every subcommand's --rig, --can, --realtime and --lockstep --------------

#: What ``--rig`` takes where a subcommand says no more of it.
RIG_HELP = "rig name or file"
#: What ``--can`` means where a subcommand says no more of it (the controller's bus).
CAN_HELP = "bus, e.g. socketcan:vcan0 (default: the rig's)"
#: ``--realtime`` and ``--lockstep`` as each side of the bus paces itself: the controller sends
#: the SYNC, the plant (the emulator) follows it or the clock.
TIMING_HELP = {
    "controller": ("pace by the wall clock", "one period per SYNC, back to back"),
    "plant": (
        "the plant follows the monotonic clock",
        "the plant advances one period per SYNC (default: the rig's timing)",
    ),
}


def add_rig_argument(
    parser: argparse.ArgumentParser,
    *,
    default: str | None = "scara",
    required: bool = False,
    help: str | None = None,
    metavar: str | None = None,
) -> None:
    """``--rig``: a rig of ``configs/rigs/`` by name, or a rig file (``args.rig``).

    Parameters
    ----------
    default
        The rig without ``--rig`` (None: none, the subcommand decides).
    required
        ``--rig`` must be given (``default`` is then unused).
    help
        What the rig is for in this subcommand (default: :data:`RIG_HELP` and the default).
    metavar
        Shown for the value (default: ``RIG``).
    """
    text = help or (f"{RIG_HELP} (default: {default})" if default is not None else RIG_HELP)
    parser.add_argument("--rig", required=required, default=None if required else default, metavar=metavar, help=text)


def add_bus_arguments(
    parser: argparse.ArgumentParser,
    *,
    can_help: str = CAN_HELP,
    metavar: str = "INTERFACE:CHANNEL",
    checked: bool = False,
    timing: str | None = None,
) -> None:
    """``--can INTERFACE:CHANNEL`` in place of the rig's bus (``args.can``, None: the rig's),
    and with ``timing`` the exclusive ``--realtime`` / ``--lockstep`` in place of the rig's
    timing (``args.timing``: ``"realtime"``, ``"lockstep"`` or None for the rig's; see
    :func:`realtime_flag`). As python-can's ``can.cli.add_bus_arguments``, one definition for
    every subcommand that opens a rig's bus.

    Parameters
    ----------
    can_help
        What the bus is in this subcommand (default: :data:`CAN_HELP`).
    metavar
        Shown for the value.
    checked
        Refuse a malformed value while parsing (:func:`can_channel`); otherwise the subcommand
        checks it when it opens the bus.
    timing
        ``"controller"`` or ``"plant"``: the side whose pacing the flags set (their help,
        :data:`TIMING_HELP`); None: no timing flags.
    """
    if checked:
        parser.add_argument("--can", type=can_channel, metavar=metavar, help=can_help)
    else:
        parser.add_argument("--can", metavar=metavar, help=can_help)
    if timing is None:
        return
    realtime_help, lockstep_help = TIMING_HELP[timing]
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--realtime", dest="timing", action="store_const", const="realtime", help=realtime_help)
    group.add_argument("--lockstep", dest="timing", action="store_const", const="lockstep", help=lockstep_help)


def realtime_flag(args: argparse.Namespace) -> bool | None:
    """``--realtime`` (True), ``--lockstep`` (False) or neither (None: the rig's timing)."""
    return None if args.timing is None else args.timing == "realtime"


def run(
    command: Callable[[argparse.Namespace], int],
    args: argparse.Namespace,
    prog: str,
    usage_errors: tuple[type[BaseException], ...] = (),
) -> int:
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
    except BrokenPipeError:
        raise  # the reader of stdout went away (``| head``): hil.cli.main ends quietly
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


#: The signals :func:`on_stop_signals` turns into a clean stop (SIGHUP where the OS has it).
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM) + (
    (signal.SIGHUP,) if hasattr(signal, "SIGHUP") else ()
)


@contextmanager
def on_stop_signals(stop: Callable[[str], None]) -> Iterator[None]:
    """While inside, SIGINT, SIGTERM and SIGHUP call ``stop(signal name)`` instead of ending
    the process (so the process can shut its bus, session and files down itself: a closed
    terminal or a supervisor's stop is handled as Ctrl-C is); the previous handlers come back
    on the way out. A signal the process was started ignoring (``nohup``'s SIGHUP) stays
    ignored. Only the main thread may install handlers: elsewhere (tests calling ``main``)
    nothing is installed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        stop(signal.Signals(signum).name)

    # a signal the caller ignores stays ignored (nohup's SIGHUP, a shell's background job's SIGINT)
    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS if signal.getsignal(sig) is not signal.SIG_IGN}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)


# -- argparse ``type=`` checks: every argument refused before work starts, its range named -------

#: Longest wall-clock duration of a recorder or monitor [s] (a day; a run is at most
#: :data:`hil.service.commands.MAX_DURATION_S`).
MAX_WALL_DURATION_S = 86400.0

#: Largest seed of a random choice (numpy's and the fault proxy's generators take 0..2**32-1).
MAX_SEED = 2**32 - 1


def _interval(low: float, high: float, low_open: bool, high_open: bool, unit: str) -> str:
    text = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    return f"{text} {unit}" if unit else text


def bounded_float(
    low: float, high: float, unit: str = "", *, low_open: bool = False, high_open: bool = False
) -> Callable[[str], float]:
    """A ``type=`` for a finite number in an interval.

    Parameters
    ----------
    low, high
        The bounds, in the argument's unit.
    unit
        Shown after the interval (``s``, ``Hz``, ``%``, ``m``).
    low_open, high_open
        Whether the bound itself is excluded.

    Returns
    -------
    callable
        Text → float; refuses NaN, infinities and values outside ``[low, high]`` naming the interval.
    """
    interval = _interval(low, high, low_open, high_open, unit)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        inside = (low < value if low_open else low <= value) and (value < high if high_open else value <= high)
        if not (math.isfinite(value) and inside):
            raise argparse.ArgumentTypeError(f"must be a number in {interval}; got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def bounded_int(low: int, high: int, unit: str = "") -> Callable[[str], int]:
    """A ``type=`` for an integer in ``low..high`` (both included); ``unit`` is shown after the range."""
    interval = f"{low}..{high}" + (f" {unit}" if unit else "")

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer in {interval}; got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be an integer in {interval}; got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


def duration(high: float = MAX_DURATION_S) -> Callable[[str], float]:
    """A ``type=`` for a duration [s] in ``(0, high]``; by default a run's bound of
    :data:`hil.service.commands.MAX_DURATION_S` (10 minutes: per-cycle records are allocated up front)."""
    return bounded_float(0.0, high, "s", low_open=True)


def seed(text: str) -> int:
    """A ``type=`` for the seed of a random choice, ``0..2**32-1``."""
    return bounded_int(0, MAX_SEED)(text)


def _writable_directory(path: Path, described: str) -> None:
    """Refuse (``ArgumentTypeError``, the path ``described`` so) unless ``path`` is a directory
    this process may write into."""
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{described} is not a directory")
    if not os.access(path, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write into {described} (permission denied)")


def _alternatives(words: tuple[str, ...]) -> str:
    """``a``, ``a or b``, ``a, b or c``."""
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} or {words[-1]}"


def output_file(*suffixes: str, directory_ok: bool = False) -> Callable[[str], str]:
    """A ``type=`` for a file to write: its directory exists and is writable, it is not a
    directory itself, and (when ``suffixes`` are given) its name ends in one of them.

    Parameters
    ----------
    suffixes
        Allowed endings, e.g. ``".png", ".pdf", ".svg"`` (case-insensitive); none: any.
    directory_ok
        Accept an existing writable directory as well (the command names the file in it).

    Returns
    -------
    callable
        Text → the same text, checked.
    """

    def parse(text: str) -> str:
        path = Path(text)
        if path.is_dir():
            if directory_ok:
                _writable_directory(path, repr(text))
                return text
            raise argparse.ArgumentTypeError(f"{text!r} is a directory; give a file name")
        if suffixes and path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(
                f"{text!r} must end in {_alternatives(suffixes)}" + (" (or be a directory)" if directory_ok else "")
            )
        parent = path.parent
        if not parent.exists():
            raise argparse.ArgumentTypeError(f"the directory {str(parent)!r} of {text!r} does not exist")
        _writable_directory(parent, f"{str(parent)!r} (the directory of {text!r})")
        return text

    parse.__name__ = "file"
    return parse


def output_directory(text: str) -> str:
    """A ``type=`` for a directory to write into: an existing writable directory, or one that can
    be made (its nearest existing ancestor is a writable directory). Returns the text, checked."""
    path = Path(text)
    if path.exists():
        _writable_directory(path, repr(text))
        return text
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise argparse.ArgumentTypeError(f"cannot make directory {text!r}: {str(ancestor)!r} is a file")
    _writable_directory(ancestor, f"{str(ancestor)!r} (to make {text!r} in)")
    return text


def input_file(text: str) -> str:
    """A ``type=`` for a file to read: it exists and is a regular file. Returns the text, checked."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"no such file: {text!r}")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not a file")
    return text


def can_channel(text: str) -> str:
    """A ``type=`` for ``INTERFACE:CHANNEL`` with an interface python-can has (e.g.
    ``socketcan:vcan0``, ``virtual:bench``). Returns the text, checked; whether the bus opens is
    for the command to say."""
    from drivers.transport import parse_can_spec  # imports python-can: only when --can is given

    try:
        parse_can_spec(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("--can ")) from None
    return text


#: ``PROTOCOL/HOST:PORT`` of a Zenoh endpoint; HOST may be a bracketed IPv6 address.
_ENDPOINT = re.compile(r"^(tcp|tls|udp|quic)/(\[[0-9A-Fa-f:.]+\]|[^:/\[\]\s]+):(\d{1,5})$")


def zenoh_endpoint(text: str) -> str:
    """A ``type=`` for a Zenoh endpoint ``PROTOCOL/HOST:PORT`` (tcp, tls, udp or quic; port
    0..65535). Returns the text, checked."""
    match = _ENDPOINT.match(text)
    if match is None or int(match.group(3)) > 65535:
        raise argparse.ArgumentTypeError(
            f"expected PROTOCOL/HOST:PORT (tcp, tls, udp or quic; port 0..65535), e.g. tcp/127.0.0.1:7447; got {text!r}"
        )
    return text
