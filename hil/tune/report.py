"""The end of a tuning run: write the tuned controller file and the figures, simulate the written
file once more (it must give the objectives the search saw), and build the ``--json`` document
and the text tables. Nothing here prints: the command does."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.control import load_controller
from hil.tune.evaluate import EvalSpec, evaluate_chunk, scalar_run, setting
from hil.tune.objectives import PENALTY, objective_values, unit
from hil.tune.output import controller_toml, plot_convergence, plot_front
from hil.tune.search import SearchResult, compromise
from hil.tune.space import apply, base_values

#: Front members listed in the text output (all are in the JSON).
FRONT_ROWS = 10


@dataclass(frozen=True)
class Context:
    """How the run was made (for the provenance, the JSON and the tables)."""

    command: str
    spec: EvalSpec
    objectives: tuple[str, ...]
    algorithm: str
    population: int
    generations: int
    seed: int
    executor: str
    wall_s: float
    resumed_from: int
    out: Path
    checkpoint: Path


def _space_kind(spec: EvalSpec) -> str:
    from hil.control.registry import LAWS

    return LAWS[str(spec.controller_document["law"])][1]


def conclude(context: Context, found: SearchResult) -> tuple[dict[str, Any], str]:
    """Write the outputs; the JSON document and the text. The document has ``"error"`` instead
    when no member of the search could run."""
    spec, names = context.spec, context.objectives
    kind = _space_kind(spec)
    chosen = 0 if len(names) == 1 else compromise(found.f)
    if np.all(found.f[chosen] >= PENALTY):
        first = found.state.failures[0]["error"] if found.state.failures else "unknown"
        return {"error": f"no candidate could run (first failure: {first})"}, ""
    values = [float(v) for v in found.x[chosen]]
    base_name = str(spec.controller_document["name"])
    tuned_name = f"{base_name}-tuned"
    base = evaluate_chunk(spec, [base_values(spec.space, spec.controller_document)])[0]
    tuned_file = context.out / f"{tuned_name}.toml"
    document = apply(spec.space, spec.controller_document, values)
    document["description"] = f"{document.get('description', base_name)}; tuned by hil tune ({', '.join(names)})"
    provenance = _provenance(context, found, chosen, base_name)
    tuned_file.write_text(controller_toml(document, tuned_name, provenance))
    rerun = _rerun(spec, tuned_file)
    files = {"controller": str(tuned_file), "checkpoint": str(context.checkpoint)}
    files.update(_figures(context, found, chosen, kind))
    payload = _payload(context, found, chosen, values, base, rerun, files, kind)
    (context.out / "result.json").write_text(json.dumps(payload, indent=1, allow_nan=False) + "\n")
    files["result"] = str(context.out / "result.json")
    payload["files"] = files
    return payload, _text(payload)


def shown(path: str) -> str:
    """``path`` relative to the working directory when it is under it (provenance stays short)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return path


def _provenance(context: Context, found: SearchResult, chosen: int, base_name: str) -> list[str]:
    spec = context.spec
    objectives = ", ".join(
        f"{n} {v:.6g} {unit(n, _space_kind(spec))}" for n, v in zip(context.objectives, found.f[chosen])
    )
    return [
        f"Tuned by hil tune from {base_name} ({shown(spec.controller_path)}).",
        f"Command: {context.command}",
        f"{context.algorithm}, population {context.population}, {context.generations} generations, seed "
        f"{context.seed}, {found.state.history[-1].evaluations} runs; space {shown(spec.space.source)}.",
        f"Runs: {shown(spec.trajectory)}, {spec.duration_s:g} s at {spec.period_s:g} s, {spec.substeps} RK4 substeps, "
        f"start {spec.start}, plant of {shown(spec.robot)} (friction on).",
        f"Objectives reached: {objectives}.",
        "Tuned keys: " + ", ".join(spec.space.keys) + ".",
    ]


def _rerun(spec: EvalSpec, path: Path) -> dict[str, Any]:
    """The written file loaded as ``--controller`` would and simulated once more."""
    robot, trajectory, q0, dq0 = setting(spec.robot, spec.trajectory, spec.duration_s, spec.start)
    return scalar_run(spec, robot, trajectory, q0, dq0, load_controller(path, robot))


def _figures(context: Context, found: SearchResult, chosen: int, kind: str) -> dict[str, str]:
    names = context.objectives
    units = [unit(n, kind) for n in names]
    title = (
        f"hil tune {context.spec.controller_document['name']} on {Path(context.spec.robot).stem}: "
        f"{context.algorithm}, population {context.population}, seed {context.seed}"
    )
    files = {
        "convergence": str(plot_convergence(found.state.history, names, units, context.out / "convergence.png", title))
    }
    if len(names) > 1:
        evaluated = np.array(found.state.evaluated_f)
        files["pareto"] = str(plot_front(evaluated, found.f, chosen, names, units, context.out / "pareto.png", title))
    return files


def _payload(
    context: Context,
    found: SearchResult,
    chosen: int,
    values: list[float],
    base: dict[str, Any],
    rerun: dict[str, Any],
    files: dict[str, str],
    kind: str,
) -> dict[str, Any]:
    spec, names = context.spec, context.objectives
    start_values = base_values(spec.space, spec.controller_document)
    return {
        "robot": Path(spec.robot).stem,
        "controller": spec.controller_document["name"],
        "controller_file": spec.controller_path,
        "space": spec.space.source,
        "objectives": [{"name": n, "unit": unit(n, kind)} for n in names],
        "algorithm": context.algorithm,
        "population": context.population,
        "generations": context.generations,
        "seed": context.seed,
        "executor": context.executor,
        "evaluations": found.state.history[-1].evaluations,
        "resumed_from_generation": context.resumed_from or None,
        "wall_s": context.wall_s,
        "run": {
            "trajectory": spec.trajectory,
            "duration_s": spec.duration_s,
            "period_s": spec.period_s,
            "substeps": spec.substeps,
            "start": spec.start,
        },
        "parameters": [
            {"key": p.key, "low": p.low, "high": p.high, "base": b, "tuned": v}
            for p, b, v in zip(spec.space.parameters, start_values, values)
        ],
        "base": {"objectives": objective_values(base, names, kind), "figures": _clean(base)},
        "tuned": {
            "objectives": [float(v) for v in found.f[chosen]],
            "figures": _clean(rerun),
            "rerun_objectives": objective_values(rerun, names, kind),
        },
        "front": [
            {"values": [float(v) for v in x], "objectives": [float(v) for v in f]} for x, f in zip(found.x, found.f)
        ],
        "history": [asdict(g) for g in found.state.history],
        "failures": found.state.failures,
        "files": files,
    }


def _clean(result: dict[str, Any]) -> dict[str, Any]:
    """A result without the timing figure (it differs run to run) and None values."""
    return {k: v for k, v in result.items() if v is not None and k != "compute_us_median"}


def _text(payload: dict[str, Any]) -> str:
    objectives = payload["objectives"]
    lines = [
        f"hil tune: robot {payload['robot']}, controller {payload['controller']}, {payload['algorithm']}, "
        f"population {payload['population']}, {payload['generations']} generations, seed {payload['seed']}: "
        f"{payload['evaluations']} runs on {payload['executor']} in {payload['wall_s']:.1f} s",
        f"{'parameter':<36}{'bounds':>22}{'base':>12}{'tuned':>12}",
    ]
    for p in payload["parameters"]:
        bounds = f"[{p['low']:g}, {p['high']:g}]"
        lines.append(f"{p['key']:<36}{bounds:>22}{p['base']:>12.5g}{p['tuned']:>12.5g}")
    lines.append(f"{'objective':<20}{'unit':>6}{'base':>12}{'tuned':>12}{'rerun':>12}")
    for k, o in enumerate(objectives):
        lines.append(
            f"{o['name']:<20}{o['unit']:>6}{_num(payload['base']['objectives'][k]):>12}"
            f"{_num(payload['tuned']['objectives'][k]):>12}{_num(payload['tuned']['rerun_objectives'][k]):>12}"
        )
    if len(objectives) > 1:
        lines.append(f"Pareto front: {len(payload['front'])} members (first {FRONT_ROWS} by {objectives[0]['name']}):")
        for member in payload["front"][:FRONT_ROWS]:
            lines.append("  " + "  ".join(f"{o['name']} {_num(v)}" for o, v in zip(objectives, member["objectives"])))
    figures = payload["tuned"]["figures"]
    if figures.get("rms_joint_error_deg"):
        ss = figures.get("rms_joint_error_ss_deg") or ["—", "—"]
        lines.append(
            f"tuned: RMS q̃ {_pair(figures['rms_joint_error_deg'])} deg, ss {_pair(ss)} deg, peak τ "
            f"{_pair(figures['peak_torque_nm'])} N·m, Σ|Δτ| {_pair(figures['torque_variation_nm'])} N·m"
        )
    for name, path in payload["files"].items():
        lines.append(f"{name}: {path}")
    return "\n".join(lines)


def _num(value: float) -> str:
    return "failed" if value >= PENALTY else f"{value:.5g}"


def _pair(values: list[Any]) -> str:
    return "/".join(v if isinstance(v, str) else f"{v:.4g}" for v in values)
