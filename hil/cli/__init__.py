"""The ``hil`` command: one subcommand per module of this package, each with ``main(argv)``."""

from __future__ import annotations

import importlib
import os
import signal
import sys

#: subcommand → (module, one-line help)
SUBCOMMANDS = {
    "demo": ("hil.cli.demo", "plant emulator + controller over CAN (vcan0, else in-process), result table"),
    "serve": ("hil.cli.serve", "the controller as a service: idle until started over Zenoh, telemetry on hil/<rig>/**"),
    "router": ("hil.cli.router", "a Zenoh router for a bench across machines (access control in its config)"),
    "run": ("hil.cli.run", "the controller process: a control law driving a rig over CAN"),
    "emulate": ("hil.cli.emulate", "the plant-emulator process: emulated drives and arm on a CAN bus"),
    "bus-load": ("hil.cli.bus_load", "worst-case CAN bus load of a rig, from the DBC"),
    "simulate": ("hil.cli.simulate", "closed-loop simulation of a robot and controller, no bus"),
    "tune": (
        "hil.cli.tune",
        "tune a controller file's parameters with a genetic algorithm (GA / NSGA-II), locally or on Dask",
    ),
    "fit-maps": ("hil.cli.fit_maps", "fit or check fuzzy maps of J^T and B·J^-1 (ANFIS hybrid learning)"),
    "monitor": ("hil.cli.monitor", "live terminal view of a rig over Zenoh (or its telemetry as JSON lines)"),
    "cmd": ("hil.cli.cmd", "send a command (start, stop, estop, set-gains, ...) to a rig's controller service"),
    "record": ("hil.cli.record", "record a rig's Zenoh telemetry (and CAN bus) into an MCAP file"),
    "report": ("hil.cli.report", "the papers' tables, loop timing and figures from an MCAP recording"),
    "faults": (
        "hil.cli.faults",
        "the fault-scenario suite: every fault drives the rig to a safe state, with time-to-safe",
    ),
    "fault-proxy": (
        "hil.cli.fault_proxy",
        "a bus-level fault proxy between two CAN channels (drop, delay, corrupt, babble, ...)",
    ),
    "drives": (
        "hil.cli.drives",
        "bring-up: hil drives scan lists what answers on the bus next to the rig (commands nothing)",
    ),
    "bench": ("hil.cli.bench", "benchmarks that print and keep numbers"),
}

#: Subcommands whose line in ``hil --help`` ends with the names of a registry of theirs, read when
#: the help is printed (a new suite shows without an edit here): subcommand → (module, registry).
LISTED = {"bench": ("hil.cli.bench", "SUITES")}


def _help_line(name: str) -> str:
    """The one-line help of subcommand ``name``, with the names of its registry if it has one."""
    text = SUBCOMMANDS[name][1]
    if name in LISTED:
        module, registry = LISTED[name]
        text += ": " + ", ".join(getattr(importlib.import_module(module), registry))
    return text


def _usage() -> str:
    lines = ["usage: hil COMMAND [ARGS] (hil COMMAND --help for each)", "", "commands:"]
    lines += [f"  {name:<10} {_help_line(name)}" for name in SUBCOMMANDS]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hil`` console script; returns the exit status."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args:
        print(_usage(), file=sys.stderr)
        return 2
    if args[0] in ("-h", "--help"):
        print(_usage())
        return 0
    if args[0] == "--version":
        from hil import __version__

        print(__version__)
        return 0
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(f"hil: error: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(SUBCOMMANDS[name][0])
    try:
        status = int(module.main(rest))
        sys.stdout.flush()
    except SystemExit as stop:  # argparse: --help (0) or a refused argument (2), already printed
        return _exit_status(stop.code)
    except BrokenPipeError:
        return _reader_gone()
    return status


def _exit_status(code: object) -> int:
    """The status a :class:`SystemExit` stands for (as the interpreter would exit with it)."""
    if code is None or isinstance(code, int):
        return int(code or 0)
    print(code, file=sys.stderr)
    return 1


def _reader_gone() -> int:
    """The reader of stdout went away (``hil report … | head``): end quietly, as a tool that
    SIGPIPE ends would, with status 128 + SIGPIPE. What is still buffered goes to /dev/null, so
    that the interpreter's last flush raises nothing either."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # a stdout without a file descriptor (a test's capture)
        pass
    return 128 + signal.SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
