"""``hil tune``: tune a controller file's numbers with a genetic algorithm over closed-loop
simulations (paper 001 Sec. 5.2: "found applying Genetic Algorithms").

The space file (``configs/tune/``) names dotted keys of the controller file with ``[min, max]``
bounds; each candidate is the controller file with those keys overridden, simulated as
``hil simulate`` does (the robot file's plant, friction on; trajectory, duration and start as
there). One objective: pymoo's GA; several: NSGA-II and a Pareto front. Each generation is
evaluated in this process, in ``--workers N`` local processes, or on a Dask cluster
(``--dask tcp://HOST:8786``); the result is the same for the same ``--seed``.

Writes into ``--out`` (default ``runs/tune-ROBOT-CONTROLLER-TIME``; with ``--resume``, the
checkpoint's directory): ``NAME-tuned.toml`` (a controller file for ``--controller``),
``convergence.png``, ``pareto.png`` (several objectives), ``checkpoint.pkl`` (after every
generation; ``--resume`` it to go on) and ``result.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import re
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from hil.cli.common import (
    ArgumentParser,
    UsageError,
    add_debug_flag,
    bounded_float,
    bounded_int,
    duration,
    input_file,
    output_directory,
    run,
    seed,
)
from hil.cli.simulate import MAX_CYCLES, MAX_SUBSTEPS, PERIOD_RANGE_S
from hil.control import PairingError, load_controller
from hil.control.registry import controller_path
from hil.run.start import StartError, TrajectoryError, check_reachable, check_start, start_state
from hil.trajectories import load_trajectory
from hil.tune.objectives import DEFAULT_OBJECTIVES, OBJECTIVES, SCALAR_ONLY_KEYS, check_objectives
from hil_common.config import ConfigError, load_toml
from hil_common.robots import load_robot

#: Most generations and members per generation the command accepts.
MAX_GENERATIONS = 10_000
MAX_POPULATION = 10_000
#: Most local worker processes.
MAX_WORKERS = 256
#: Where runs go without ``--out``.
RUNS_DIR = Path("runs")
#: ``tcp://HOST:PORT`` (or tls://) of a Dask scheduler.
_DASK_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[^:/\[\]\s]+):(\d{1,5})$")


def objective_name(text: str) -> str:
    """A ``type=`` for ``--objective``: one of :data:`hil.tune.objectives.OBJECTIVES`."""
    if text not in OBJECTIVES:
        raise argparse.ArgumentTypeError(f"unknown objective {text!r}; one of {', '.join(OBJECTIVES)}")
    return text


def dask_address(text: str) -> str:
    """A ``type=`` for ``--dask``: ``tcp://HOST:PORT`` or ``tls://HOST:PORT``."""
    match = _DASK_ADDRESS.match(text)
    if match is None or int(match.group(3)) > 65535:
        raise argparse.ArgumentTypeError(
            f"expected tcp://HOST:PORT (port 0..65535), e.g. tcp://127.0.0.1:8786; got {text!r}"
        )
    return text


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil tune``."""
    parser = ArgumentParser(prog="hil tune", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", required=True, help="robot name or file")
    parser.add_argument("--controller", required=True, help="controller name or file to tune")
    parser.add_argument(
        "--space",
        required=True,
        type=input_file,
        metavar="TUNE.toml",
        help="parameters and bounds (configs/tune/*.toml)",
    )
    parser.add_argument(
        "--objective",
        action="append",
        type=objective_name,
        metavar="NAME",
        help=f"minimise this ({', '.join(OBJECTIVES)}); repeat for a Pareto front "
        "(default: the space file's, else rms_error)",
    )
    parser.add_argument(
        "--generations",
        type=bounded_int(1, MAX_GENERATIONS),
        default=10,
        metavar="N",
        help=f"generations, initial population included, 1..{MAX_GENERATIONS} (default 10)",
    )
    parser.add_argument(
        "--population",
        type=bounded_int(2, MAX_POPULATION),
        default=16,
        metavar="N",
        help=f"members per generation, 2..{MAX_POPULATION} (default 16)",
    )
    parser.add_argument("--seed", type=seed, default=0, help="seed of the search (default 0)")
    parser.add_argument(
        "--workers",
        type=bounded_int(1, MAX_WORKERS),
        default=1,
        metavar="N",
        help="local processes evaluating each generation (default 1: this process)",
    )
    parser.add_argument(
        "--dask",
        type=dask_address,
        metavar="tcp://HOST:PORT",
        help="evaluate each generation on this Dask scheduler's workers",
    )
    parser.add_argument("--trajectory", help="trajectory name or file (default: the robot's paper task)")
    parser.add_argument("--duration", type=duration(), metavar="S", help="run length [s] (default: the trajectory's)")
    parser.add_argument(
        "--period",
        type=bounded_float(*PERIOD_RANGE_S, "s"),
        metavar="S",
        help="control period [s] (default: the robot's)",
    )
    parser.add_argument(
        "--substeps",
        type=bounded_int(1, MAX_SUBSTEPS),
        metavar="N",
        help="RK4 substeps per period (default: the robot's)",
    )
    parser.add_argument("--start", help="on-trajectory | hanging | Q1,Q2 [rad], at rest (default: the robot's)")
    parser.add_argument("--out", type=output_directory, metavar="DIR", help="where results go (see above)")
    parser.add_argument("--resume", type=input_file, metavar="CHECKPOINT", help="go on from a checkpoint.pkl")
    parser.add_argument("--json", action="store_true", help="print one JSON document instead of tables")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil tune``; returns the exit status."""
    from hil.tune.executors import ExecutorError
    from hil.tune.search import CheckpointError

    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return run(_tune, args, "hil tune", (PairingError, TrajectoryError, StartError, ExecutorError, CheckpointError))


def _tune(args: argparse.Namespace) -> int:
    from hil.tune import search
    from hil.tune.executors import make_executor

    spec, objectives, setup = prepare(args)
    if args.dask and args.workers > 1:
        raise UsageError("--dask and --workers are alternatives: the cluster's workers evaluate")
    out = _out_dir(args)
    checkpoint = out / "checkpoint.pkl"
    executor = make_executor(args.workers, args.dask)
    begun = time.perf_counter()
    try:
        if args.resume:
            algorithm, state = search.resume(Path(args.resume), setup)
        else:
            algorithm, state = search.start(spec, len(objectives), args.population, args.seed, setup)
        resumed = len(state.history)
        found = search.run(
            algorithm,
            state,
            spec,
            objectives,
            executor,
            args.generations,
            checkpoint,
            _progress_bar(args, resumed, objectives),
        )
    finally:
        executor.close()
    wall = time.perf_counter() - begun
    from hil.tune.report import Context, conclude

    context = Context(
        command=command_line(args.argv),
        spec=spec,
        objectives=objectives,
        algorithm="GA" if len(objectives) == 1 else "NSGA-II",
        population=args.population,
        generations=args.generations,
        seed=args.seed,
        executor=executor.name,
        wall_s=wall,
        resumed_from=resumed,
        out=out,
        checkpoint=checkpoint,
    )
    payload, text = conclude(context, found)
    if "error" in payload:
        print(f"hil tune: {payload['error']}", file=sys.stderr)
        return 1
    print(json.dumps(payload, indent=None, allow_nan=False) if args.json else text)
    return 0


def prepare(args: argparse.Namespace) -> tuple[Any, tuple[str, ...], dict[str, Any]]:
    """Check every input and build the evaluation spec, the objectives and the run's setup (what a
    checkpoint must match). Raises the errors ``main`` reports with exit 2."""
    from hil.tune.evaluate import VECTORISE_FROM, EvalSpec, absolute
    from hil.tune.space import read_space

    robot = load_robot(args.robot)
    path = controller_path(args.controller)
    base = load_controller(path, robot)  # the file is valid and of this robot
    document = load_toml(path).data
    space_top = load_toml(args.space)
    space = read_space(space_top, document, str(path))
    trajectory_name = args.trajectory or str(robot.trajectory)
    trajectory = load_trajectory(trajectory_name, args.duration)
    length, period = trajectory.duration_s, robot.control_period_s if args.period is None else args.period
    substeps = robot.integrator_substeps if args.substeps is None else args.substeps
    if length < period or length / period > MAX_CYCLES:
        raise UsageError(
            f"--duration {length:g} s at --period {period:g} s: between one period and {MAX_CYCLES} cycles"
        )
    objectives = tuple(args.objective or space.objectives or DEFAULT_OBJECTIVES)
    problem = check_objectives(objectives, base.space, length)
    if problem:
        if args.objective:
            raise UsageError(f"--objective: {problem}")
        raise ConfigError(args.space, "objectives", problem)
    if base.space != trajectory.space:
        raise TrajectoryError(
            f"controller {base.name} works in {base.space} space but trajectory "
            f"{trajectory.name} is in {trajectory.space} space"
        )
    start = args.start or robot.start
    check_reachable(robot.arm, trajectory, robot.min_abs_sin_q2, length, base.maps)
    q0, _ = start_state(robot.arm, trajectory, start)
    check_start(robot.arm, trajectory, q0, robot.min_abs_sin_q2)
    spec = EvalSpec(
        robot=absolute(args.robot, "robots"),
        controller_document=document,
        controller_path=str(path.resolve()),
        space=space,
        trajectory=absolute(trajectory_name, "trajectories"),
        duration_s=length,
        period_s=period,
        substeps=substeps,
        start=start,
        scalar_figures=base.space == "joint" and any(name in SCALAR_ONLY_KEYS for name in objectives),
        vectorise=args.population >= VECTORISE_FROM,
    )
    setup = {
        "robot": spec.robot,
        "controller": spec.controller_path,
        "controller_document": document,
        "parameters": [(p.key, p.low, p.high) for p in space.parameters],
        "objectives": list(objectives),
        "population": args.population,
        "seed": args.seed,
        "trajectory": spec.trajectory,
        "duration_s": length,
        "period_s": period,
        "substeps": substeps,
        "start": start,
    }
    return spec, objectives, setup


def _out_dir(args: argparse.Namespace) -> Path:
    """``--out``, else the checkpoint's directory on ``--resume``, else a new ``runs/tune-…``."""
    if args.out:
        out = Path(args.out)
    elif args.resume:
        out = Path(args.resume).parent
    else:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        stem = Path(args.controller).stem
        out = RUNS_DIR / f"tune-{Path(args.robot).stem}-{stem}-{stamp}"
        suffix = 2
        while out.exists():
            out = RUNS_DIR / f"tune-{Path(args.robot).stem}-{stem}-{stamp}-{suffix}"
            suffix += 1
    out.mkdir(parents=True, exist_ok=True)
    return out


def _progress_bar(args: argparse.Namespace, resumed: int, objectives: tuple[str, ...]) -> Any:
    """A callback drawing one tqdm bar step per generation on stderr (nothing with ``--quiet``)."""
    from tqdm import tqdm

    bar = tqdm(
        total=args.generations,
        initial=resumed,
        file=sys.stderr,
        unit="gen",
        desc="hil tune",
        disable=args.quiet,
        leave=True,
    )

    def step(generation: Any) -> None:
        bar.set_postfix_str(", ".join(f"{n} {b:.4g}" for n, b in zip(objectives, generation.best)), refresh=False)
        bar.update(1)
        if generation.index >= args.generations:
            bar.close()

    return step


def command_line(argv: list[str]) -> str:
    """The command as a user would type it (for the tuned file's provenance)."""
    return "hil tune " + " ".join(shlex.quote(a) for a in argv)
