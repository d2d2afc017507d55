"""``hil bench SUITE``: benchmarks that print numbers and keep them, with the command and the
machine, in ``benchmarks/results/<suite>.md`` and ``.json``.

- ``controllers``: median and p99 µs per evaluation of every law (kinematics included), its
  cost relative to ``pd-mbt`` measured in the same run, and its arithmetic operation count;
- ``fuzzy``: µs per call of the compiled fuzzy evaluators (TS elements, whole maps, SFC);
- ``simulate``: wall time of each paper pairing's full offline run;
- ``codec``: ns per encode and per decode of each drive-protocol frame, against the 2 µs target;
- ``estop``: estop → zero current over Zenoh on loopback, idle, running, holding and under a
  flood of 200 concurrent commands (p50/p99/max over ``--tries`` each).
"""

from __future__ import annotations

import argparse
import datetime
import json
import shlex
import sys
from pathlib import Path
from typing import Any, Callable

from hil.cli.common import ArgumentParser, UsageError, add_debug_flag, bounded_int, output_directory, run

DEFAULT_OUT = Path(__file__).resolve().parents[2] / "benchmarks" / "results"

#: Upper bounds of --batches, --cases, --repeats and --tries (a run of each suite stays within hours).
MAX_BATCHES, MAX_CASES, MAX_REPEATS, MAX_TRIES = 100_000, 10_000, 100, 10_000


def _controllers(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.controllers import DuplicateNameError, format_results, run_benchmark

    try:
        results = run_benchmark(args.batches, args.cases, args.controller)
    except DuplicateNameError as error:
        raise UsageError(str(error)) from None
    note = (
        f"{args.batches} batches × {args.cases} inputs per law, laws interleaved batch by batch; "
        "µs per evaluation, kinematics included."
    )
    return results, format_results(results), note


def _fuzzy(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.fuzzy import benchmark_fuzzy, format_fuzzy

    results = benchmark_fuzzy(repeats=args.batches)
    return {"cases": results}, format_fuzzy(results), f"{args.batches} batches of 1000 calls per case."


def _simulate(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.simulation import benchmark_simulation, format_simulation

    results = benchmark_simulation(args.repeats)
    return results, format_simulation(results), f"{args.repeats} runs per pairing, median and max wall time."


def _codec(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.codec import benchmark_codec, format_codec

    results = benchmark_codec(batches=args.batches)
    note = (
        f"{args.batches} batches of {results['calls_per_batch']} calls per case; ns per call, median over "
        f"the batch means, loop overhead included; target ≤ {results['target_ns']:g} ns median."
    )
    return results, format_codec(results), note


def _lockstep(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.lockstep import benchmark_lockstep, format_lockstep

    results = benchmark_lockstep(args.repeats)
    note = (
        f"{args.repeats} runs for the speed (median); fidelity: every controller of each rig once in "
        "`hil simulate`, once in lockstep with ideal sensors, once with the rig's encoders and velocity estimator."
    )
    return results, format_lockstep(results), note


def _realtime(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.realtime import NOTE, PACING_S, benchmark_realtime, format_realtime

    results = benchmark_realtime(args.repeats)
    note = NOTE.format(repeats=args.repeats, pacing=PACING_S)
    return results, format_realtime(results), note


def _telemetry(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.telemetry import DURATION_S, TARGET_US, benchmark_telemetry, format_telemetry

    results = benchmark_telemetry(args.repeats)
    note = (
        f"{args.repeats} realtime runs of the SCARA's task ({DURATION_S:g} s at 1 kHz, normal priority) without "
        f"telemetry (a plain loop) and {args.repeats} with (the controller service publishing state every cycle on "
        "Zenoh over loopback, a subscriber in another process), alternating; emulator and controller in one "
        "process over python-can's virtual bus, garbage collector frozen. Busy time: wake-up to the end of the "
        f"cycle's work, the telemetry hand-off included; the cost is the difference of the medians (target ≤ "
        f"{TARGET_US:g} µs)."
    )
    return results, format_telemetry(results), note


def _safety(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.safety import CALLS, benchmark_safety, format_safety

    results = benchmark_safety(args.batches, args.repeats)
    note = (
        f"The supervisor's checks of one cycle alone ({args.batches} batches of {CALLS} cycles, ns per cycle, "
        f"loop overhead included), and the lockstep loop's busy time with and without the rig's [safety], "
        f"{args.repeats} alternating runs each of the SCARA's 20-s task over the in-process emulator."
    )
    return results, format_safety(results), note


def _estop(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.estop import FLOOD, benchmark_estop, format_estop

    results = benchmark_estop(args.tries)
    note = (
        f"The SCARA rig in realtime at 1 kHz, co-hosted (the emulator turned by the loop's reads, as `hil serve "
        f"--in-process`), the service's loop thread at SCHED_FIFO 50 ({results['service_realtime']}), its Zenoh "
        f"session listening on loopback, a client session in the same process. {args.tries} estops per situation "
        f"(idle; running the paper's task, 50–300 ms in; holding after a 0.1-s trajectory; running with {FLOOD} "
        "commands sent at once just before the estop); estop → zero current is the client's send to the "
        "service's first zero-current frames (the same monotonic clock); the reply is the first to arrive."
    )
    return results, format_estop(results), note


def _batch(args: argparse.Namespace) -> tuple[dict[str, Any], str, str]:
    from hil.benchmarks.batch import POPULATION, benchmark_batch, format_batch

    results = benchmark_batch(args.repeats)
    note = (
        f"Each paper controller's whole task: a population of {POPULATION} candidates (parameters spread ±20 % "
        f"around the file's) by `simulate_population` in 1 and in 2 processes, and the file's controller by "
        f"scalar `simulate`, alternating, {args.repeats} repeats; medians. Runs/min = members × 60 / wall s."
    )
    return results, format_batch(results), note


#: The suites by name, in the order ``hil --help`` lists them: each returns its results, its
#: table and the note kept with them.
SUITES: dict[str, Callable[[argparse.Namespace], tuple[dict[str, Any], str, str]]] = {
    "controllers": _controllers,
    "fuzzy": _fuzzy,
    "simulate": _simulate,
    "codec": _codec,
    "lockstep": _lockstep,
    "realtime": _realtime,
    "telemetry": _telemetry,
    "safety": _safety,
    "estop": _estop,
    "batch": _batch,
}


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil bench``."""
    parser = ArgumentParser(prog="hil bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("suite", choices=sorted(SUITES), help="what to benchmark")
    parser.add_argument(
        "--batches",
        type=bounded_int(1, MAX_BATCHES),
        default=300,
        help=f"timed batches (controllers, fuzzy, codec, safety), 1..{MAX_BATCHES} (default 300)",
    )
    parser.add_argument(
        "--cases",
        type=bounded_int(1, MAX_CASES),
        default=200,
        help=f"inputs per batch (controllers), 1..{MAX_CASES} (default 200)",
    )
    parser.add_argument(
        "--repeats",
        type=bounded_int(1, MAX_REPEATS),
        default=3,
        help=f"runs per pairing (simulate, lockstep, realtime, telemetry, safety), 1..{MAX_REPEATS} (default 3)",
    )
    parser.add_argument(
        "--controller",
        action="append",
        default=[],
        metavar="NAME|FILE",
        help="controllers: time this controller file too (a user law), after the papers' laws; repeatable",
    )
    parser.add_argument(
        "--tries",
        type=bounded_int(1, MAX_TRIES),
        default=100,
        help=f"estops per situation (estop), 1..{MAX_TRIES} (default 100)",
    )
    parser.add_argument(
        "--out",
        type=output_directory,
        default=DEFAULT_OUT,
        help="results directory, made if missing (default benchmarks/results)",
    )
    parser.add_argument("--no-write", action="store_true", help="print only, write no files")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil bench``; returns the exit status."""
    from hil.control.registry import PairingError  # imports numpy: not for ``hil --help``

    given = sys.argv[2:] if argv is None else argv
    args = build_parser().parse_args(given)
    args.command = "hil bench " + " ".join(shlex.quote(a) for a in given)
    return run(_bench, args, "hil bench", (PairingError,))


def _bench(args: argparse.Namespace) -> int:
    from hil.host.machine import machine_info

    results, table, note = SUITES[args.suite](args)
    record = {
        "command": args.command,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine_info(),
        **results,
    }
    print(json.dumps(record) if args.json else table)
    if not args.no_write:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{args.suite}.json").write_text(json.dumps(record, indent=2) + "\n")
        machine = ", ".join(f"{k} {v}" for k, v in record["machine"].items())
        (out / f"{args.suite}.md").write_text(
            f"# {args.command}\n\nDate: {record['date']}  \nMachine: {machine}\n\n{note}\n\n{table}\n"
        )
        if not args.json:
            print(f"results: {out / (args.suite + '.md')}")
    return 0
