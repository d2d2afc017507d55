"""The soak: a long realtime run of the whole rig with a random fault every few seconds and
random mode commands, then an account of every safe stop.

One :class:`hil.faults.stand.ScenarioStand` in realtime timing, co-hosted (the controller's reads turn
the fault proxy and the emulator, no threads between them: the way ``hil serve --in-process``
runs realtime), with its service on Zenoh, and ``hil record`` as a process of its own writing
the MCAP file. Faults are drawn up front from a seeded generator, so that a soak can be
repeated: emulator faults (encoder freeze and jump, a drive's own fault, a silent drive) on
plant time, which in realtime is the wall clock since the emulator started, and bus faults
(corrupted and dropped ENCODER bursts, error-frame bursts, bus-off) on the proxy's clock, which
starts with it. An operator thread sends a random command every ``command_every_s``: start,
stop, set-controller, set-gains, estop, and clear-fault then start when the service sits in
fault or estop.

At the end the recording is read back. Every ``fault`` event must be *explained*: it follows an
injected fault that was active within :data:`EXPLAIN_S` before it (a fault of the drive, the
bus or the sensor), or it follows a stall of the loop itself (a cycle of the 100 before it woke
at least :data:`STALL_PERIODS` periods late: the drives' watchdog trips, or a model-based law
corrects what the arm did meanwhile with a torque step beyond the rate limit), counted apart as
a host stall; else it is unexplained. Estops are the operator's and counted
apart. The resident set size is taken at the start and the end.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from drivers.rig import load_rig
from hil.control.gains import gains_of
from hil.faults.stand import ScenarioStand
from hil.host.machine import rss_mb
from hil.host.parent_watch import child_env
from hil.recording.reader import read_recording
from hil.supervisor import Mode

#: A safe stop within this long after an injected fault became active is explained by it [s].
EXPLAIN_S = 1.0
#: A safe stop is put down to a host stall when the loop woke at least this many periods late
#: in the 100 cycles before it (and no injected fault explains it).
STALL_PERIODS = 2.0


@dataclass(frozen=True)
class PlannedFault:
    """One fault of the soak: where it is injected, its spec, and when it is active [s]."""

    where: str  # emulator | proxy
    spec: str
    at_s: float
    duration_s: float


def plan_faults(duration_s: float, every_s: tuple[float, float], seed: int) -> list[PlannedFault]:
    """A random fault every ``every_s`` (min, max) seconds from t = 3 s until ``duration_s``."""
    rng = random.Random(seed)
    plan: list[PlannedFault] = []
    t = 3.0
    while True:
        t += rng.uniform(*every_s)
        if t > duration_s - 2.0:
            return plan
        joint, node = rng.choice((1, 2)), rng.choice((1, 2))
        kind = rng.choice(
            (
                "encoder-freeze",
                "encoder-jump",
                "drive-fault",
                "drive-silent",
                "corrupt",
                "drop",
                "error-frames",
                "bus-off",
            )
        )
        at = round(t, 3)
        if kind == "encoder-freeze":
            plan.append(PlannedFault("emulator", f"encoder-freeze:joint={joint},at_s={at},duration_s=0.3", at, 0.3))
        elif kind == "encoder-jump":
            counts = rng.choice((-1, 1)) * rng.randint(5000, 50000)
            plan.append(
                PlannedFault(
                    "emulator", f"encoder-jump:joint={joint},at_s={at},counts={counts},duration_s=0.2", at, 0.2
                )
            )
        elif kind == "drive-fault":
            plan.append(PlannedFault("emulator", f"drive-fault:joint={joint},at_s={at}", at, 0.0))
        elif kind == "drive-silent":
            plan.append(PlannedFault("emulator", f"drive-silent:joint={joint},at_s={at},duration_s=0.1", at, 0.1))
        elif kind == "corrupt":
            plan.append(
                PlannedFault(
                    "proxy",
                    f"corrupt:frame=encoder,node={node},direction=to-controller,bits=2,at_s={at},duration_s=0.5",
                    at,
                    0.5,
                )
            )
        elif kind == "drop":
            plan.append(
                PlannedFault(
                    "proxy",
                    f"drop:frame=encoder,node={node},direction=to-controller,at_s={at},duration_s=0.02",
                    at,
                    0.02,
                )
            )
        elif kind == "error-frames":
            plan.append(
                PlannedFault(
                    "proxy", f"error-frames:rate_hz=200,direction=to-controller,at_s={at},duration_s=0.3", at, 0.3
                )
            )
        else:
            plan.append(PlannedFault("proxy", f"bus-off:at_s={at},duration_s=0.2", at, 0.2))


@dataclass
class SoakReport:
    """What a soak did and found; :meth:`as_dict` is its JSON."""

    duration_s: float
    seed: int
    faults: list[PlannedFault]
    commands: dict[str, int] = field(default_factory=dict)
    replies_refused: int = 0
    safe_stops: list[dict[str, Any]] = field(default_factory=list)
    unexplained: list[dict[str, Any]] = field(default_factory=list)
    estops: int = 0
    runs: int = 0
    rss_mb_start: float = 0.0
    rss_mb_end: float = 0.0
    recording: str = ""
    recorded_events: int = 0
    dropped_samples: int = 0
    host_stalls: int = 0
    watchdog_s: float = 0.02
    period_s: float = 0.001

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        kinds: dict[str, int] = {}
        for stop in self.safe_stops:
            kinds[stop["stop_kind"]] = kinds.get(stop["stop_kind"], 0) + 1
        return {
            "duration_s": self.duration_s,
            "seed": self.seed,
            "faults_injected": len(self.faults),
            "commands": self.commands,
            "replies_refused": self.replies_refused,
            "runs": self.runs,
            "safe_stops": len(self.safe_stops),
            "safe_stops_by_kind": kinds,
            "stops": self.safe_stops,
            "estops": self.estops,
            "unexplained": self.unexplained,
            "rss_mb_start": round(self.rss_mb_start, 1),
            "rss_mb_end": round(self.rss_mb_end, 1),
            "recording": self.recording,
            "recorded_events": self.recorded_events,
            "dropped_samples": self.dropped_samples,
            "host_stalls": self.host_stalls,
        }


class _Operator:
    """Random mode commands, one every ``every_s``, from a thread of its own."""

    def __init__(self, stand: ScenarioStand, every_s: float, seed: int, report: SoakReport) -> None:
        self.stand, self.every_s, self.rng, self.report = stand, every_s, random.Random(seed + 1), report
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="soak-operator", daemon=True)

    def _send(self, verb: str, payload: dict[str, Any] | None = None) -> dict[str, Any]:
        self.report.commands[verb] = self.report.commands.get(verb, 0) + 1
        reply = self.stand.command(verb, payload)
        self.report.replies_refused += not reply["ok"]
        return reply

    def _run(self) -> None:
        """Between runs: disable a hold, clear a fault, put the arm back at the task's start
        (by hand, as on a bench: a safe stop leaves it coasting) and start; while running: a
        random stop, controller switch, gain change or estop."""
        service, rng = self.stand.service, self.rng
        while not self.stop.wait(self.every_s):
            if service.mode in (Mode.FAULT, Mode.ESTOP):
                self._send("clear-fault")
            elif service.mode == Mode.IDLE and service.holding:
                self._send("stop")  # the hold ends, drives disabled
            elif service.mode == Mode.IDLE:
                self.stand.place_arm_at_start()
                time.sleep(0.05)
                self._send("start")
            elif service.mode == Mode.RUNNING:
                roll = rng.random()
                if roll < 0.3:
                    self._send("stop")
                elif roll < 0.55:
                    self._send("set-controller", {"controller": rng.choice(("pd", "pd-mbt", "pd-fm-lowcost"))})
                elif roll < 0.8:
                    gains = gains_of(service.controller)
                    name = rng.choice(sorted(gains))
                    value, scale = gains[name], rng.uniform(0.8, 1.2)
                    new = [v * scale for v in value] if isinstance(value, (list, tuple)) else value * scale
                    self._send("set-gains", {name: new})
                elif roll < 0.85:
                    self._send("estop", {"reason": "soak operator"})
                    self.report.estops += 1

    def start(self) -> None:
        self.thread.start()

    def join(self) -> None:
        self.stop.set()
        self.thread.join(30.0)


def run_soak(
    duration_s: float = 600.0,
    seed: int = 1,
    fault_every_s: tuple[float, float] = (3.0, 6.0),
    command_every_s: float = 1.5,
    workdir: Path | None = None,
) -> SoakReport:
    """Run the soak on the SCARA rig in realtime; returns its report (see the module)."""
    faults = plan_faults(duration_s, fault_every_s, seed)
    report = SoakReport(duration_s, seed, faults)
    report.watchdog_s, report.period_s = load_rig("scara").watchdog_s, load_rig("scara").period_s
    rig = replace(load_rig("scara"), timing="realtime")
    workdir = workdir or Path(tempfile.mkdtemp(prefix="hil-soak-"))
    path = workdir / "soak.mcap"
    # The recorder is a process of its own, as on a bench: in this one it would compete for
    # the interpreter lock with the realtime loop, the emulator and the proxy.
    stand = ScenarioStand(
        rig,
        emulator_faults=[f.spec for f in faults if f.where == "emulator"],
        bus_faults=[f.spec for f in faults if f.where == "proxy"],
        duration_s=20.0,
        workdir=workdir,
        seed=seed,
        record=False,
        tap=False,
        cohosted=True,
    )
    operator = _Operator(stand, command_every_s, seed, report)
    began = time.monotonic()
    with stand:
        recorder = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "hil",
                "record",
                "--rig",
                rig.name,
                "--zenoh-endpoint",
                stand.endpoint_address,
                str(path),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=child_env(),
        )  # no orphan if we die
        try:
            assert recorder.stderr is not None
            while not recorder.stderr.readline().startswith("hil record: ready"):
                if recorder.poll() is not None:
                    raise RuntimeError("hil record exited before it was ready")
            time.sleep(0.5)
            report.rss_mb_start = rss_mb()
            stand.start_run()
            operator.start()
            while time.monotonic() - began < duration_s:
                time.sleep(0.5)
                stand.clear_events()  # the recording keeps them; the stand's own list would grow
            operator.join()
            report.rss_mb_end = rss_mb()
            report.runs = stand.service.run_number
            publisher = stand.service.publisher
            report.dropped_samples = publisher.dropped if publisher is not None else 0
        finally:
            operator.join()
            time.sleep(0.5)  # the last events on their way
            recorder.send_signal(signal.SIGINT)  # it closes the file properly
            recorder.communicate(timeout=60)
    report.recording = str(path)
    recording = read_recording(path)
    report.recorded_events = len(recording.events)
    _account(report, recording.events, began)
    return report


def _account(report: SoakReport, events: list[Any], began_s: float) -> None:
    """Match every recorded safe stop to an injected fault active shortly before it."""
    windows = [(f.at_s, f.at_s + f.duration_s + EXPLAIN_S, f.spec) for f in report.faults]
    for timed in events:
        event = timed.message
        if event.get("kind") != "fault" or "stop_kind" not in event.get("data", {}):
            continue
        stamp = event["timestamp"]["sec"] + event["timestamp"]["nsec"] / 1e9 - began_s
        data = event["data"]
        causes = [spec for start, end, spec in windows if start - 0.05 <= stamp <= end]
        timing = data.get("time_to_safe") or {}
        late_us = max(timing.get("lateness_us") or 0.0, timing.get("lateness_us_recent_max") or 0.0)
        if not causes and late_us >= STALL_PERIODS * report.period_s * 1e6:
            # the loop itself stalled just before: the drives' watchdog, or a law's correction
            # of what the arm did meanwhile, stopped it; the host, not an injected fault
            causes = [f"host stall: a cycle woke {late_us / 1e3:.1f} ms late"]
            report.host_stalls += 1
        stop = {
            "t_s": round(stamp, 3),
            "stop_kind": data.get("stop_kind"),
            "reason": data.get("reason"),
            "explained_by": causes[:1],
        }
        report.safe_stops.append(stop)
        if not causes:
            report.unexplained.append(stop)


def main() -> None:  # pragma: no cover - a convenience for a shell
    import sys

    duration = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    print(json.dumps(run_soak(duration).as_dict(), indent=1, default=str))


if __name__ == "__main__":  # pragma: no cover
    main()
