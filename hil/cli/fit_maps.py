"""``hil fit-maps``: fit fuzzy maps of Jᵀ or B·J⁻¹ by ANFIS hybrid learning, or check a map file.

Fitting (paper 000 Sec. 5)::

    hil fit-maps --preset paper-lowcost --out configs/fuzzy/bjinv_lowcost_fitted.toml
    hil fit-maps --matrix BJinv --mf gbellmf --mfs 3,3 --inputs angle+radius --order 1 --epochs 300 --out m.toml

Checking::

    hil fit-maps --check configs/fuzzy/jt_table6.toml configs/fuzzy/bjinv_lowcost_tables11-14.toml

Both print, per element, the RMS error on the uniform 5 mm Cartesian grid of the workspace (the
paper's "quadratic error", with Tables 2–4 alongside when the setup is one of the paper's) and
max ‖Ψ1‖ (Jᵀ) or ‖Ψ2‖ (B·J⁻¹) of Sec. 4, which must stay below 1. Progress goes to stderr.

A fitted map records the robot it was fitted on (``robot`` key); ``--check`` compares a map with
the exact matrices of that robot, and refuses a ``--robot`` naming another one.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from hil.cli.common import (
    ArgumentParser,
    UsageError,
    add_debug_flag,
    bounded_float,
    bounded_int,
    input_file,
    output_file,
    run,
    seed,
)
from hil.fitting import fit_matrix, to_fuzzy_map
from hil.fitting.anfis import MF_TYPES, AnfisOptions, ElementSpec, FitResult, TSModel
from hil.fitting.quality import PAPER_ERRORS, MapQuality, PaperReference, assess, match_paper
from hil.fitting.workspace import exact_matrices, polar_grid, random_points
from hil.fuzzy.maps import ELEMENT_NAMES, MATRIX_KINDS, FuzzyMatrixMap, Workspace, load_map, to_polar, write_map
from hil.fuzzy.takagi_sugeno import FuzzyDomainError
from hil_common.config import ConfigError
from hil_common.models import KinematicsError
from hil_common.robots import Robot, load_robot

PROG = "hil fit-maps"
#: The robot fitted on unless ``--robot`` says otherwise: paper 000's SCARA.
DEFAULT_ROBOT = "scara"
INPUT_CHOICES = {"angle": ("angle",), "angle+radius": ("angle", "radius")}
#: Most membership functions per input (--mfs): 10 × 10 rules per element, whose least squares
#: stay well within memory and a few seconds per epoch.
MAX_MFS = 10
#: Most premise gradient steps (--epochs).
MAX_EPOCHS = 100_000
#: Finest and coarsest Cartesian grid spacing (--grid-spacing, --train grid:H) [m].
SPACING_RANGE_M = (0.001, 0.1)
#: Most points of the evaluation grid or a training set (the least squares hold one row per point
#: and rule consequent).
MAX_POINTS = 200_000
#: Largest radius bound of the workspace (--radius-min, --radius-max) [m]; the arm's reach is checked after.
MAX_RADIUS_M = 10.0


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil fit-maps``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--check", nargs="+", metavar="FILE", type=input_file, help="evaluate existing map files instead of fitting"
    )
    setup = parser.add_argument_group("map structure (a preset sets all; explicit flags override it)")
    setup.add_argument("--preset", choices=sorted(PAPER_ERRORS), help="paper 000's setup of Table 2, 3 or 4")
    setup.add_argument("--matrix", choices=MATRIX_KINDS, help="JT = J^T, BJinv = B·J^-1")
    setup.add_argument("--mf", choices=MF_TYPES, help="input membership-function type (default trimf)")
    setup.add_argument(
        "--mfs",
        metavar="SPEC",
        help=f'MFs per input, 1..{MAX_MFS}: "3" (every input), "3,2" (angle, radius), or four groups for the '
        'elements 11/12/21/22, e.g. "3,2/2,2/2,2/2,2" (default 3)',
    )
    setup.add_argument("--inputs", choices=sorted(INPUT_CHOICES), help="map inputs (default angle+radius)")
    setup.add_argument("--order", type=int, choices=(0, 1), help="consequents: 0 constant, 1 linear (default 0)")
    learning = parser.add_argument_group("hybrid learning")
    learning.add_argument(
        "--epochs",
        type=bounded_int(0, MAX_EPOCHS),
        default=200,
        metavar="N",
        help=f"premise gradient steps, 0..{MAX_EPOCHS} (default 200)",
    )
    learning.add_argument(
        "--step",
        type=bounded_float(0.0, 1.0, low_open=True),
        default=0.01,
        metavar="K",
        help="initial step, in units of each input's range, in (0, 1] (0.01)",
    )
    learning.add_argument(
        "--train",
        default="grid",
        metavar="SET",
        help='training set: "grid" (the evaluation grid), "grid:H" (Cartesian, spacing H m), '
        f'"polar:NAxNR" or "random:N" (uniform by area, --seed); at most {MAX_POINTS} points (default grid)',
    )
    learning.add_argument(
        "--seed", type=seed, default=0, help="seed of the random training set, 0..2**32-1 (default 0)"
    )
    learning.add_argument(
        "--out",
        metavar="FILE",
        type=output_file(".toml"),
        help="write the fitted map here (a .toml map file in an existing directory)",
    )
    domain = parser.add_argument_group("workspace and evaluation grid (defaults: paper 000 Sec. 5)")
    domain.add_argument(
        "--robot", help=f"robot name or file (default {DEFAULT_ROBOT}; with --check, the robot the map file names)"
    )
    angle, radius = bounded_float(-math.pi, math.pi, "rad"), bounded_float(0.0, MAX_RADIUS_M, "m", low_open=True)
    domain.add_argument("--angle-min", type=angle, metavar="RAD", help="in [-pi, pi] (default 0)")
    domain.add_argument("--angle-max", type=angle, metavar="RAD", help="in [-pi, pi] (default pi/2)")
    domain.add_argument("--radius-min", type=radius, metavar="M", help="default 0.295")
    domain.add_argument("--radius-max", type=radius, metavar="M", help="default 0.495")
    domain.add_argument(
        "--grid-spacing",
        type=bounded_float(*SPACING_RANGE_M, "m"),
        default=0.005,
        metavar="M",
        help=f"Cartesian evaluation grid spacing, in [{SPACING_RANGE_M[0]:g}, {SPACING_RANGE_M[1]:g}] (0.005)",
    )
    output = parser.add_argument_group("output")
    output.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    output.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil fit-maps``; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as stop:  # --help (0) or a usage error (2), already printed
        return int(stop.code) if isinstance(stop.code, int) else 2
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return run(_command, args, PROG, (KinematicsError, FuzzyDomainError))


def _command(args: argparse.Namespace) -> int:
    if args.check:
        fit_flags = [
            f for f in ("preset", "matrix", "mf", "mfs", "inputs", "order", "out") if getattr(args, f) is not None
        ]
        if fit_flags:
            raise UsageError(f"--check evaluates files as they are; --{fit_flags[0]} does not apply")
        return _check(args)
    return _fit(args)


# -- settings -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Grid:
    """The evaluation point set and the exact matrices on it."""

    workspace: Workspace
    spacing_m: float
    x: np.ndarray
    y: np.ndarray
    exact: dict[str, np.ndarray]

    def describe(self) -> str:
        ws = self.workspace
        return (
            f"Cartesian lattice h = {self.spacing_m * 1e3:g} mm anchored at the origin, closed sector "
            f"angle {ws.angle_min_rad:g}..{ws.angle_max_rad:.6g} rad, radius {ws.radius_min_m:g}..{ws.radius_max_m:g} m: "
            f"{self.x.size} points"
        )


def _workspace(args: argparse.Namespace, base: Workspace) -> Workspace:
    bounds = {
        "angle_min_rad": base.angle_min_rad if args.angle_min is None else args.angle_min,
        "angle_max_rad": base.angle_max_rad if args.angle_max is None else args.angle_max,
        "radius_min_m": base.radius_min_m if args.radius_min is None else args.radius_min,
        "radius_max_m": base.radius_max_m if args.radius_max is None else args.radius_max,
    }
    if not all(math.isfinite(v) for v in bounds.values()):
        raise UsageError("workspace bounds must be finite")
    if not -math.pi <= bounds["angle_min_rad"] < bounds["angle_max_rad"] <= math.pi:
        raise UsageError("need -pi <= --angle-min < --angle-max <= pi (atan2's range)")
    try:
        return Workspace(**bounds)
    except ValueError as error:
        raise UsageError(str(error)) from None


def _grid(arm: Any, workspace: Workspace, spacing_m: float) -> _Grid:
    if not 0.0 < spacing_m <= 0.1:
        raise UsageError(f"--grid-spacing must be in (0, 0.1] m, got {spacing_m}")
    l1, l2 = arm.link_length_m
    if not (abs(l1 - l2) < workspace.radius_min_m and workspace.radius_max_m < l1 + l2):
        raise UsageError(
            f"radius range {workspace.radius_min_m:g}..{workspace.radius_max_m:g} m is out of reach: the arm reaches "
            f"strictly between {abs(l1 - l2):g} and {l1 + l2:g} m (J is singular at the ends)"
        )
    _check_points(workspace, spacing_m, "the evaluation grid", "a coarser --grid-spacing")
    x, y = workspace.cartesian_grid(spacing_m)
    if x.size < 4:
        raise UsageError(f"the evaluation grid has only {x.size} points; use a finer --grid-spacing")
    return _Grid(workspace, spacing_m, x, y, exact_matrices(arm, x, y))


def _check_points(workspace: Workspace, spacing_m: float, what: str, instead: str) -> None:
    """Refuse a Cartesian grid of more than :data:`MAX_POINTS` points before making it (its
    count is about the sector's area over h²)."""
    area_m2 = (
        0.5
        * (workspace.angle_max_rad - workspace.angle_min_rad)
        * (workspace.radius_max_m**2 - workspace.radius_min_m**2)
    )
    estimate = area_m2 / spacing_m**2
    if estimate > MAX_POINTS:
        raise UsageError(
            f"{what} at h = {spacing_m * 1e3:g} mm has about {estimate:.0f} points; at most {MAX_POINTS} "
            f"(use {instead})"
        )


def _parse_mfs(text: str, n_inputs: int) -> dict[str, tuple[int, ...]]:
    groups = text.split("/")
    if len(groups) not in (1, 4):
        raise UsageError(f'--mfs {text!r}: give one group for all elements or four ("a,r/a,r/a,r/a,r")')
    counts = []
    for group in groups:
        try:
            values = tuple(int(v) for v in group.split(","))
        except ValueError:
            raise UsageError(f"--mfs {text!r}: expected integers separated by commas") from None
        if len(values) == 1:
            values = values * n_inputs
        if len(values) != n_inputs or any(not 1 <= v <= MAX_MFS for v in values):
            raise UsageError(
                f"--mfs {text!r}: need {n_inputs} count(s) in 1..{MAX_MFS} per element for {n_inputs} input(s)"
            )
        counts.append(values)
    if len(counts) == 1:
        counts *= 4
    return dict(zip(ELEMENT_NAMES, counts))


def _specs(args: argparse.Namespace) -> tuple[str, dict[str, ElementSpec], PaperReference | None]:
    preset = PAPER_ERRORS[args.preset] if args.preset else None
    matrix = args.matrix or (preset.matrix if preset else None)
    if matrix is None:
        raise UsageError("give --matrix (JT or BJinv) or a --preset")
    base = preset.specs["11"] if preset else ElementSpec(("angle", "radius"), "trimf", (3, 3), 0)
    inputs = INPUT_CHOICES[args.inputs] if args.inputs else base.inputs
    mf = args.mf or base.mf_type
    order = base.order if args.order is None else args.order
    if args.mfs:
        counts = _parse_mfs(args.mfs, len(inputs))
    elif preset is not None and inputs == base.inputs:
        counts = {e: preset.specs[e].n_mfs for e in ELEMENT_NAMES}
    else:
        counts = _parse_mfs("3", len(inputs))
    specs = {e: ElementSpec(inputs, mf, counts[e], order) for e in ELEMENT_NAMES}
    return matrix, specs, match_paper(matrix, specs)


def _training_set(args: argparse.Namespace, grid: _Grid) -> tuple[np.ndarray, np.ndarray, str]:
    kind, _, value = args.train.partition(":")
    form = f'--train {args.train!r}: expected "grid", "grid:H", "polar:NAxNR" or "random:N"'
    if kind == "grid" and not value:
        return grid.x, grid.y, f"the evaluation grid ({grid.x.size} points)"
    if kind == "grid":
        spacing = _number(value, float, form)
        if not SPACING_RANGE_M[0] <= spacing <= SPACING_RANGE_M[1]:  # NaN too
            raise UsageError(f"--train {args.train!r}: H must be in [{SPACING_RANGE_M[0]:g}, {SPACING_RANGE_M[1]:g}] m")
        _check_points(grid.workspace, spacing, f"--train {args.train!r}", "a larger H")
        x, y = grid.workspace.cartesian_grid(spacing)
        return x, y, f"Cartesian grid h = {spacing * 1e3:g} mm ({x.size} points)"
    if kind == "polar":
        counts = [_number(v, int, form) for v in value.lower().split("x")]
        if len(counts) != 2:
            raise UsageError(form)
        n_angle, n_radius = counts
        if not (n_angle >= 2 and n_radius >= 2 and n_angle * n_radius <= MAX_POINTS):
            raise UsageError(f"--train {args.train!r}: NA and NR at least 2 each, NA·NR at most {MAX_POINTS}")
        x, y = polar_grid(grid.workspace, n_angle, n_radius)
        return x, y, f"polar grid {n_angle} x {n_radius}"
    if kind == "random":
        n = _number(value, int, form)
        if not 1 <= n <= MAX_POINTS:
            raise UsageError(f"--train {args.train!r}: N must be in 1..{MAX_POINTS}")
        x, y = random_points(grid.workspace, n, args.seed)
        return x, y, f"{n} random points (seed {args.seed})"
    raise UsageError(form)


def _number(text: str, kind: type[float] | type[int], form: str) -> Any:
    """``kind(text)``, or a :class:`UsageError` saying ``form``."""
    try:
        return kind(text)
    except ValueError:
        raise UsageError(form) from None


# -- the two commands ---------------------------------------------------------------------------


def _mapped(fmap: FuzzyMatrixMap, grid: _Grid) -> np.ndarray:
    angle, radius = to_polar(grid.x, grid.y)
    return fmap.evaluate_grid(angle, radius)


def _structure(fmap: FuzzyMatrixMap) -> dict[str, ElementSpec] | None:
    try:
        return {f"{i}{j}": TSModel.from_takagi_sugeno(ts).spec for (i, j), ts in fmap.elements.items()}
    except ValueError:  # e.g. trapmf inputs: a valid map, just not a setup of the paper's
        return None


def _map_robot(args: argparse.Namespace, path: str, fmap: FuzzyMatrixMap) -> Robot:
    """The robot a map file was made for; ``--robot``, if given, must be that one."""
    if args.robot is None:
        try:
            return load_robot(fmap.robot)
        except ConfigError as error:
            raise ConfigError(path, "robot", f"cannot load robot {fmap.robot!r} ({error})") from None
    robot = load_robot(args.robot)
    if robot.name != fmap.robot:
        raise UsageError(f"{path} was made for robot {fmap.robot!r}, not {robot.name!r} (--robot {args.robot})")
    return robot


def _check(args: argparse.Namespace) -> int:
    reports = []
    for path in args.check:
        fmap = load_map(path)
        robot = _map_robot(args, path, fmap)
        workspace = _workspace(args, fmap.workspace)
        grid = _grid(robot.arm, workspace, args.grid_spacing)
        quality = assess(fmap.matrix, _mapped(fmap, grid), grid.exact[fmap.matrix], grid.x, grid.y)
        structure = _structure(fmap)
        paper = match_paper(fmap.matrix, structure) if structure else None
        reports.append(_report(str(path), fmap, quality, paper, grid, structure, None))
    if args.json:
        print(json.dumps({"command": "check", "maps": reports}, indent=2))
    else:
        for index, report in enumerate(reports):
            if index:
                print()
            print("\n".join(_table(report)))
    return 0


def _fit(args: argparse.Namespace) -> int:
    matrix, specs, paper = _specs(args)
    robot = load_robot(args.robot or DEFAULT_ROBOT)
    grid = _grid(robot.arm, _workspace(args, Workspace()), args.grid_spacing)
    x, y, train_text = _training_set(args, grid)
    targets = exact_matrices(robot.arm, x, y)[matrix]
    options = AnfisOptions(epochs=args.epochs, initial_step=args.step)

    begun = time.perf_counter()
    progress = None if args.quiet else _Progress(sys.stderr, matrix, specs, args.epochs)
    results = fit_matrix(specs, x, y, targets, grid.workspace, options, progress)
    if progress is not None:
        progress.done()
    elapsed = time.perf_counter() - begun

    setup = args.preset or "custom"
    source = (
        f"hil fit-maps ({setup}): ANFIS hybrid learning on robot {robot.name}, {_describe_specs(specs)}, "
        f"{args.epochs} epochs, training set {train_text}"
    )
    fmap = to_fuzzy_map(matrix, robot.name, {e: r.model for e, r in results.items()}, grid.workspace, source)
    quality = assess(matrix, _mapped(fmap, grid), grid.exact[matrix], grid.x, grid.y)
    report = _report(args.out, fmap, quality, paper, grid, specs, results)
    report["fit"] = {"epochs": args.epochs, "training_set": train_text, "wall_time_s": elapsed, "setup": setup}
    if args.out:
        comment = "\n".join([f"written by: {PROG} {' '.join(args.argv)}"] + _table(report))
        write_map(args.out, fmap, comment=comment)
    if args.json:
        print(json.dumps({"command": "fit", "maps": [report]}, indent=2))
    else:
        print("\n".join(_table(report)))
        print(f"fitted in {elapsed:.1f} s; " + (f"wrote {args.out}" if args.out else "not written (no --out)"))
    return 0


# -- output -------------------------------------------------------------------------------------


def _describe_specs(specs: dict[str, ElementSpec]) -> str:
    first = specs["11"]
    counts = "/".join("x".join(map(str, specs[e].n_mfs)) for e in ELEMENT_NAMES)
    return f"{first.mf_type}, inputs {'+'.join(first.inputs)}, order {first.order}, MFs {counts}"


def _report(
    path: str | None,
    fmap: FuzzyMatrixMap,
    quality: MapQuality,
    paper: PaperReference | None,
    grid: _Grid,
    structure: dict[str, ElementSpec] | None,
    results: dict[str, FitResult] | None,
) -> dict[str, Any]:
    elements: dict[str, Any] = {}
    for e in ELEMENT_NAMES:
        entry: dict[str, Any] = {"rms": quality.rms[e], "max_abs": quality.max_abs[e]}
        if structure:
            entry["mfs"] = list(structure[e].n_mfs)
        if paper:
            entry["paper_rms"] = paper.rms[e]
            entry["ratio_to_paper"] = quality.rms[e] / paper.rms[e]
        if results:
            entry["training_rms"] = results[e].rms
            entry["best_epoch"] = results[e].best_epoch
        elements[e] = entry
    summary = quality.as_dict()
    del summary["rms"], summary["max_abs"]
    return {
        "file": path,
        "matrix": fmap.matrix,
        "robot": fmap.robot,
        "source": fmap.source,
        "setup": _describe_specs(structure) if structure else "not a trimf/gbellmf grid map",
        "paper": {"table": paper.table, "key": paper.key, "note": paper.note} if paper else None,
        "elements": elements,
        **summary,
        "grid": {"spacing_m": grid.spacing_m, "n_points": int(grid.x.size), "description": grid.describe()},
    }


def _table(report: dict[str, Any]) -> list[str]:
    paper = report["paper"]
    fitted = "training_rms" in report["elements"]["11"]
    title = f"{report['matrix']} map" + (f" {report['file']}" if report["file"] else "")
    lines = [title, f"  robot:  {report['robot']}", f"  source: {report['source']}", f"  setup:  {report['setup']}"]
    header = f"  {'element':<8}{'MFs':<6}{'RMS':>10}"
    if paper:
        header += f"{paper['table']:>10}{'ratio':>8}"
    header += f"{'max |err|':>11}"
    if fitted:
        header += f"{'train RMS':>11}{'best epoch':>12}"
    lines.append(header)
    for e, entry in report["elements"].items():
        mfs = "x".join(map(str, entry["mfs"])) if "mfs" in entry else "-"
        row = f"  {e:<8}{mfs:<6}{entry['rms']:>10.4f}"
        if paper:
            row += f"{entry['paper_rms']:>10.3f}{entry['ratio_to_paper']:>8.2f}"
        row += f"{entry['max_abs']:>11.4f}"
        if fitted:
            row += f"{entry['training_rms']:>11.4f}{entry['best_epoch']:>12d}"
        lines.append(row)
    if paper and paper["note"]:
        lines.append(f"  note: {paper['note']}")
    psi = report["psi"]
    x, y = report["psi_max_at_m"]
    verdict = "holds" if report["psi_max"] < 1.0 else "FAILS"
    lines.append(
        f"  max ||{psi}|| = {report['psi_max']:.3f} at (x, y) = ({x:.3f}, {y:.3f}) m; "
        f"||{psi}|| >= 1 on {100.0 * report['psi_unstable_fraction']:.1f} % of the grid "
        f"(Sec. 4 precondition ||{psi}|| < 1 {verdict})"
    )
    lines.append(f"  grid: {report['grid']['description']}")
    return lines


class _Progress:
    """Epoch-by-epoch progress on a stream: one rewritten line on a terminal, else every 10 %."""

    def __init__(self, stream: TextIO, matrix: str, specs: dict[str, ElementSpec], epochs: int) -> None:
        self.stream = stream
        self.matrix = matrix
        self.specs = specs
        self.epochs = epochs
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.every = max(1, epochs // 10)
        self.started = time.perf_counter()
        self.element: str | None = None
        self.pending = False  # a \r line without its newline

    def __call__(self, element: str, epoch: int, rms: float, step: float) -> None:
        if element != self.element:
            self.done()
            self.element = element
        spec = self.specs[element]
        text = (
            f"{PROG}: {self.matrix}{element} {'x'.join(map(str, spec.n_mfs))} {spec.mf_type} "
            f"epoch {epoch:>4d}/{self.epochs} training RMS {rms:.5f} step {step:.4f} "
            f"({time.perf_counter() - self.started:.1f} s)"
        )
        if self.tty:
            self.stream.write("\r" + text)
            self.pending = True
            if epoch == self.epochs:
                self.done()
        elif epoch == self.epochs or epoch % self.every == 0:
            self.stream.write(text + "\n")
        self.stream.flush()

    def done(self) -> None:
        """End the current terminal line, if any."""
        if self.pending:
            self.stream.write("\n")
            self.stream.flush()
            self.pending = False


if __name__ == "__main__":
    sys.exit(main())
