"""``hil bench controllers``: median and p99 µs per evaluation of every law, its cost relative
to ``pd-mbt`` measured in the same run, and its arithmetic operation count. Results go to
``benchmarks/results/`` with the command and the machine.
"""

from __future__ import annotations

import argparse
import datetime
import json
import shlex
import sys
from pathlib import Path

from hil.cli.common import add_debug_flag, run

DEFAULT_OUT = Path(__file__).resolve().parents[2] / "benchmarks" / "results"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil bench``."""
    parser = argparse.ArgumentParser(prog="hil bench", description=__doc__)
    parser.add_argument("suite", choices=["controllers"], help="what to benchmark")
    parser.add_argument("--batches", type=int, default=300, help="timed batches per law (default 300)")
    parser.add_argument("--cases", type=int, default=200, help="inputs per batch (default 200)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results directory (default benchmarks/results)")
    parser.add_argument("--no-write", action="store_true", help="print only, write no files")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil bench``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_bench, args, "hil bench")


def _bench(args: argparse.Namespace) -> int:
    from hil.bench.controllers import format_results, run_benchmark
    from hil.bench.machine import machine_info

    if args.batches < 1 or args.cases < 1:
        raise ValueError("--batches and --cases must be at least 1")
    results = run_benchmark(args.batches, args.cases)
    command = "hil bench " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["bench"] else "hil bench controllers"
    record = {
        "command": command,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine_info(),
        **results,
    }
    table = format_results(results)
    if args.json:
        print(json.dumps(record))
    else:
        print(table)
    if not args.no_write:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "controllers.json").write_text(json.dumps(record, indent=2) + "\n")
        machine = ", ".join(f"{k} {v}" for k, v in record["machine"].items())
        (args.out / "controllers.md").write_text(
            f"# hil bench controllers\n\nCommand: `{command}`  \nDate: {record['date']}  \nMachine: {machine}\n\n"
            f"{args.batches} batches × {args.cases} inputs per law, laws interleaved batch by batch; "
            f"µs per evaluation, kinematics included.\n\n{table}\n"
        )
        if not args.json:
            print(f"results: {args.out / 'controllers.md'}")
    return 0
