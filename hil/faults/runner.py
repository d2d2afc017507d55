"""Run fault scenarios and report them: one row per scenario (expected, observed, time to
safe, pass/fail), as a table or JSON."""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass
from typing import Any, Iterable, cast

from drivers.rig import Rig
from drivers.transport import socketcan_available
from hil.faults.catalogue import SCENARIOS
from hil.faults.scenarios import FAULT_AT_S, InProcessBody, Observation, ProcessBody, Scenario


@dataclass
class Outcome:
    """One scenario run: what it saw, whether it passed, how long it took."""

    scenario: Scenario
    observation: Observation
    status: str  # pass, FAIL, skip, n/a (not for the rig's protocol), error
    wall_s: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        obs = self.observation
        return {
            "number": self.scenario.number,
            "name": self.scenario.name,
            "fault": self.scenario.fault,
            "expected": self.scenario.expected,
            "observed": obs.observed,
            "time_to_safe": obs.time_to_safe,
            "time_to_safe_ms": obs.time_to_safe_ms,
            "status": self.status,
            "wall_s": round(self.wall_s, 2),
            "checks": [{"check": name, "ok": ok} for name, ok in obs.checks],
            "details": obs.details,
        }


#: The robots whose tasks the scenarios are derived for: the SCARA's (horizontal, operational
#: space, 1 kHz) and the CICESE arm's (vertical under gravity, joint space, 400 Hz).
ROBOTS = ("scara", "cicese")


def refusal(rig: Rig) -> str | None:
    """Why the scenarios cannot run on ``rig`` (None: they can). They derive their cycle numbers
    from its period, their thresholds from its ``[safety]`` limits, and their task from its
    robot's (:data:`ROBOTS`)."""
    from hil_common.robots import load_robot

    robot = load_robot(rig.robot).name
    if robot not in ROBOTS:
        return (
            f"robot {robot!r}: the scenarios are derived for the tasks of {' and '.join(ROBOTS)} (rigs scara*, cicese*)"
        )
    if rig.safety is None:
        return "no [safety] table: the scenarios check the supervisor's limits and derive their thresholds from them"
    cycles = FAULT_AT_S / rig.period_s
    if abs(cycles - round(cycles)) > 1e-6:
        return (
            f"period_s = {rig.period_s:g}: the faults start at t = {FAULT_AT_S:g} s, which must be a whole "
            "number of periods"
        )
    return None


def select(names: Iterable[str]) -> list[Scenario]:
    """Scenarios by number or name (all when ``names`` is empty).

    Raises
    ------
    ValueError
        For a number or name that is no scenario.
    """
    wanted = list(names)
    if not wanted:
        return list(SCENARIOS)
    by_key = {str(s.number): s for s in SCENARIOS} | {s.name: s for s in SCENARIOS}
    unknown = [name for name in wanted if name not in by_key]
    if unknown:
        raise ValueError(f"no scenario {unknown[0]!r}; `hil faults run --list` lists them")
    return [by_key[name] for name in wanted]


def run_one(scenario: Scenario, rig: str, can_spec: str | None) -> Outcome:
    """Run one scenario; a process scenario without a kernel CAN channel is skipped, and an
    exception is an ``error`` row, not the end of the suite."""
    started = time.perf_counter()
    if scenario.needs == "kernel-can":
        interface, _, channel = (can_spec or "").partition(":")
        if interface != "socketcan" or not socketcan_available(channel):
            why = (
                f"needs a kernel CAN channel shared by two processes (--can socketcan:vcan0); "
                f"{can_spec or 'none given'} is not one here (CI runs it in the VM)"
            )
            return Outcome(scenario, Observation(observed=why), "skip", 0.0)
    try:
        if scenario.needs == "kernel-can":  # the rig's two processes on the shared channel
            observation = cast(ProcessBody, scenario.body)(rig, can_spec or "")
        else:
            observation = cast(InProcessBody, scenario.body)(rig)
        status = "n/a" if observation.not_applicable else "pass" if observation.passed else "FAIL"
    except Exception as error:  # noqa: BLE001 - one row says what broke; the suite goes on
        observation = Observation(
            observed=f"{type(error).__name__}: {error}", details={"traceback": traceback.format_exc()}
        )
        status = "error"
    return Outcome(scenario, observation, status, time.perf_counter() - started)


def format_table(outcomes: list[Outcome], width: int = 52) -> str:
    """A plain-text table: scenario, expected, observed, time to safe, pass/fail."""

    def cut(text: str, n: int) -> str:
        return text if len(text) <= n else text[: n - 1] + "…"

    header = f"{'#':>2}  {'scenario':<19} {'expected':<{width}} {'observed':<{width}} {'time to safe':<40} result"
    lines = [header, "-" * len(header)]
    for o in outcomes:
        s, obs = o.scenario, o.observation
        lines.append(
            f"{s.number:>2}  {s.name:<19} {cut(s.expected, width):<{width}} {cut(obs.observed, width):<{width}} "
            f"{cut(obs.time_to_safe, 40):<40} {o.status}"
        )
        for name in obs.failed_checks:
            lines.append(f"{'':>4}failed: {name}")
    counts = {status: sum(o.status == status for o in outcomes) for status in ("pass", "FAIL", "error", "skip", "n/a")}
    lines.append(
        ", ".join(f"{n} {status}" for status, n in counts.items() if n)
        + f" of {len(outcomes)} scenarios in {sum(o.wall_s for o in outcomes):.1f} s"
    )
    return "\n".join(lines)
