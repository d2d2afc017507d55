"""``hil monitor``: a live terminal view of a rig (mode, controller, tracking error, torques,
loop timing, drives, who is alive, events), or its telemetry as JSON lines.

The view redraws ``--rate`` times a second (default 5). At each refresh it takes every state
sample that arrived since the last one from a ring of ``--ring`` samples (4096, far more than
the 200 a 1 kHz stream brings per refresh), so it never falls behind; it counts the samples
and the gaps in their cycle indices. Without ``--rig`` it watches the rig whose controller
holds a liveliness token (``scara`` when none does; an error when several do).

``--json`` prints one JSON object per line on stdout instead, and loses nothing (a FIFO, not
a ring)::

    {"key": "hil/scara/state", "sample": {"run": 1, "cycle": 0, ...}}     every state sample
    {"key": "hil/scara/status", "message": {...}}                         also stats and events
    {"key": "hil/scara/alive/controller", "alive": true}                  a token came or went
    {"key": "hil/scara/state", "error": "state sample of 3 bytes, ..."}   an undecodable payload

Samples are in the JSON form of :func:`hil.telemetry.state.to_json_dict` (pairs as lists, NaN
as null).

It ends after ``--duration`` seconds, or at SIGINT or SIGTERM (exit status 0), and then
prints one summary line on stderr: frames, refresh interval, samples, gaps, drain+render time.

Exit status: 0 when it ended as asked; 2 for bad input (arguments, the Zenoh config, several
rigs alive and no ``--rig``); 1 for anything else.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

from hil.cli.common import (
    MAX_WALL_DURATION_S,
    ArgumentParser,
    UsageError,
    add_debug_flag,
    add_rig_argument,
    bounded_float,
    bounded_int,
    duration,
    on_stop_signals,
    run,
)
from hil.monitor.discovery import RigDiscoveryError, discover_rig
from hil.monitor.feed import RigFeed
from hil.monitor.model import CycleCounter, MonitorState
from hil.telemetry.keys import check_rig_name
from hil.telemetry.state import to_json_dict
from hil.telemetry.zenoh_session import (
    CONNECT,
    ZenohSetupError,
    add_zenoh_arguments,
    close_session,
    config_from_args,
    open_session,
)

PROG = "hil monitor"

#: Longest wait for a controller's token when no --rig is given [s].
DISCOVERY_S = 1.5

#: State samples the --json FIFO holds (65 s at 1 kHz).
JSON_FIFO = 65536

#: Pause of the --json loop when nothing is queued [s].
JSON_IDLE_S = 0.002

#: Highest --rate [Hz].
MAX_RATE_HZ = 50.0

#: Smallest and largest --ring [samples] (the largest is the --json FIFO's, 65 s at 1 kHz: zenoh
#: allocates the ring up front, and a huge one aborts the process).
MIN_RING, MAX_RING = 16, JSON_FIFO


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil monitor``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_argument(parser, default=None, help="rig name (default: the rig whose controller is alive, else scara)")
    parser.add_argument("--json", action="store_true", help="print every sample and message as a JSON line, no view")
    parser.add_argument(
        "--rate",
        type=bounded_float(0.0, MAX_RATE_HZ, "Hz", low_open=True),
        default=5.0,
        metavar="HZ",
        help=f"refreshes of the view per second, in (0, {MAX_RATE_HZ:g}] (default 5)",
    )
    parser.add_argument(
        "--duration",
        type=duration(MAX_WALL_DURATION_S),
        metavar="S",
        help=f"end after S seconds, in (0, {MAX_WALL_DURATION_S:g}] (default: at SIGINT)",
    )
    parser.add_argument(
        "--ring",
        type=bounded_int(MIN_RING, MAX_RING, "samples"),
        default=4096,
        metavar="N",
        help=f"state samples the view keeps between refreshes, {MIN_RING}..{MAX_RING}; older ones are "
        "dropped (default 4096)",
    )
    add_zenoh_arguments(parser)
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil monitor``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_monitor, args, PROG, (ZenohSetupError, RigDiscoveryError))


def _check(args: argparse.Namespace) -> None:
    if args.rig is not None:
        try:
            check_rig_name(args.rig)
        except ValueError as error:
            raise UsageError(str(error)) from None


def _monitor(args: argparse.Namespace) -> int:
    _check(args)
    stop = threading.Event()
    with on_stop_signals(lambda name: stop.set()):
        session = open_session(config_from_args(args, CONNECT), PROG)
        try:
            rig = args.rig if args.rig is not None else discover_rig(session, DISCOVERY_S)[0]
            feed = RigFeed(session, rig, state_capacity=JSON_FIFO if args.json else args.ring, lossless=args.json)
            deadline = time.monotonic() + args.duration if args.duration is not None else math.inf
            if args.json:
                summary = stream_json(feed, stop, deadline, sys.stdout)
            else:
                summary = live_view(feed, rig, stop, deadline, 1.0 / args.rate)
        finally:
            close_session(session)
    print(f"{PROG}: rig {rig}, {summary.line()}", file=sys.stderr, flush=True)
    return 0


@dataclass
class Summary:
    """What a monitor did, for its last line.

    Attributes
    ----------
    counter
        State samples received and the gaps in their cycle indices.
    elapsed_s
        From the first to the last drain [s].
    undecodable
        Payloads that could not be decoded.
    messages
        Status, stats, event and liveliness messages received (``--json``).
    frame_at_s
        When each frame of the view began [s] (empty with ``--json``).
    refresh_ms
        Drain plus render time of each frame, wall clock [ms].
    drain_ms
        The drain alone [ms].
    cpu_ms
        Drain plus render time of each frame, CPU time of the monitor's thread [ms] (less than
        ``refresh_ms`` on a busy machine).
    """

    counter: CycleCounter
    elapsed_s: float = 0.0
    undecodable: int = 0
    messages: int = 0
    frame_at_s: list[float] = field(default_factory=list)
    refresh_ms: list[float] = field(default_factory=list)
    drain_ms: list[float] = field(default_factory=list)
    cpu_ms: list[float] = field(default_factory=list)

    def line(self) -> str:
        """One line: frames and refresh interval (view), samples, gaps, undecodable, timing."""
        c = self.counter
        samples = (
            f"{c.received} samples, {c.gaps} gaps ({c.missing} missing, {c.backwards} backwards), "
            f"{self.undecodable} undecodable"
        )
        if not self.frame_at_s:
            return f"{samples}, {self.messages} messages in {self.elapsed_s:.2f} s"
        intervals = [b - a for a, b in zip(self.frame_at_s, self.frame_at_s[1:])]
        rate = len(intervals) / sum(intervals) if intervals and sum(intervals) > 0 else math.nan
        interval = (
            f"interval median {statistics.median(intervals) * 1e3:.1f} ms, max {max(intervals) * 1e3:.1f} ms"
            if intervals
            else "no interval"
        )
        return (
            f"{len(self.frame_at_s)} frames in {self.elapsed_s:.2f} s ({rate:.2f} Hz; {interval}); {samples}; "
            f"drain+render median {statistics.median(self.refresh_ms):.2f} ms, max {max(self.refresh_ms):.2f} ms "
            f"(drain median {statistics.median(self.drain_ms):.2f} ms, max {max(self.drain_ms):.2f} ms; "
            f"CPU median {statistics.median(self.cpu_ms):.2f} ms, max {max(self.cpu_ms):.2f} ms)"
        )


def stream_json(feed: RigFeed, stop: threading.Event, deadline_s: float, out: TextIO) -> Summary:
    """Print everything that arrives as JSON lines until ``stop`` is set or ``deadline_s``
    (monotonic [s]) passes, then what is still queued.

    Parameters
    ----------
    feed
        Lossless subscribers of the rig.
    stop
        Set by SIGINT or SIGTERM.
    deadline_s
        When to end (monotonic clock) [s]; ``math.inf`` for never.
    out
        Where the lines go (stdout).
    """
    summary = Summary(CycleCounter())
    start = time.monotonic()
    last_round = False
    while True:
        ending = stop.is_set() or time.monotonic() >= deadline_s
        lines: list[str] = []
        for key, alive in feed.liveliness():
            lines.append(json.dumps({"key": key, "alive": alive}))
        for received in feed.messages():
            if received.value is None:
                summary.undecodable += 1
                lines.append(json.dumps({"key": received.key, "error": received.error}))
            else:
                lines.append(json.dumps({"key": received.key, "message": received.value}))
        summary.messages += len(lines)
        for received in feed.state():
            if received.value is None:
                summary.undecodable += 1
                lines.append(json.dumps({"key": received.key, "error": received.error}))
                continue
            sample = received.value
            summary.counter.add(int(sample["run"]), int(sample["cycle"]))
            lines.append(json.dumps({"key": received.key, "sample": to_json_dict(sample)}))
        if lines:
            try:
                out.write("\n".join(lines) + "\n")
                out.flush()
            except BrokenPipeError:  # the reader went away (``hil monitor --json | head``)
                _silence_stdout()
                break
        if last_round:
            break
        if ending:
            last_round = True  # one more pass for what arrived meanwhile
        elif not lines:
            stop.wait(JSON_IDLE_S)
    summary.elapsed_s = time.monotonic() - start
    return summary


def live_view(
    feed: RigFeed, rig: str, stop: threading.Event, deadline_s: float, period_s: float, console: Any = None
) -> Summary:
    """Draw the view every ``period_s`` [s] until ``stop`` is set or ``deadline_s`` passes.

    Each refresh drains everything queued into the model and redraws. Refreshes follow a fixed
    schedule; one that falls a whole period behind starts the schedule afresh instead of
    drawing in a burst.

    Parameters
    ----------
    feed
        Subscribers of the rig (the state channel a ring).
    rig
        Its name.
    stop
        Set by SIGINT or SIGTERM.
    deadline_s
        When to end (monotonic clock) [s]; ``math.inf`` for never.
    period_s
        Time between refreshes [s].
    console
        A ``rich.console.Console`` (default: stdout's).
    """
    from rich.console import Console
    from rich.live import Live

    from hil.monitor.view import render

    console = console if console is not None else Console()
    start = time.monotonic()
    model = MonitorState(rig, started_at_s=start)
    summary = Summary(model.counter)
    with Live(
        render(model, start), console=console, auto_refresh=False, redirect_stdout=False, redirect_stderr=False
    ) as live:
        next_s = start
        while True:
            t0, cpu0 = time.perf_counter(), time.thread_time()
            now = time.monotonic()
            feed.drain_into(model, now)
            t1 = time.perf_counter()
            live.update(render(model, now), refresh=True)
            spent_ms = (time.perf_counter() - t0) * 1e3
            model.add_refresh(spent_ms)
            summary.frame_at_s.append(now)
            summary.refresh_ms.append(spent_ms)
            summary.drain_ms.append((t1 - t0) * 1e3)
            summary.cpu_ms.append((time.thread_time() - cpu0) * 1e3)
            if stop.is_set() or now >= deadline_s:
                break
            next_s += period_s
            if next_s < time.monotonic() - period_s:
                next_s = time.monotonic()
            stop.wait(max(0.0, min(next_s, deadline_s) - time.monotonic()))
    summary.elapsed_s = summary.frame_at_s[-1] - summary.frame_at_s[0]
    summary.undecodable = model.undecodable
    return summary


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush does not fail too."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
