"""``hil bench telemetry``: what publishing the state every cycle adds to the 1 kHz loop.

Realtime SCARA, emulator in the process (:func:`hil.loop.session.cohosted_bus`), the same
trajectory for every run, the drives disabled at its end. Runs alternate:

- **without** telemetry: a plain :class:`~hil.loop.controller_loop.ControllerLoop` (no hooks);
- **with** telemetry: a :class:`~hil.service.controller_service.ControllerService` and its
  :class:`~hil.service.endpoint.ServiceEndpoint` on a real Zenoh session (loopback), so the
  loop appends one tuple per cycle and the publisher thread encodes and puts it, with a
  subscriber in *another* process (started with ``sys.executable``) counting the samples,
  their gaps, and the ``telemetry_dropped`` of the 1 Hz stats.

The loop's busy time per cycle (:attr:`hil.loop.timing.CycleTimes.busy_ns`: wake-up to the end
of the cycle's work, the telemetry hand-off included) is compared: the median over the runs of
each run's median, without and with; the difference is the cost of telemetry to the loop
(target: at most :data:`TARGET_US` µs). Wake-up lateness p99 and deadline misses show what the
publisher thread does to the loop's timing; delivered / expected samples and gaps what reaches
the subscriber.

On a shared VM the per-run median busy time of one and the same configuration varies by tens
of µs from run to run (host noise; most of a cycle's ~150–200 µs is the co-hosted emulator's
integration), which is more than the target; so the report also gives each kind's range and
the paired differences, the resolution the cost is measured with.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import replace
from typing import IO, Any

from hil.host.ports import free_tcp_port
from hil.supervisor import Mode

#: The cost of telemetry to the loop's median busy time that is acceptable [µs].
TARGET_US = 5.0
#: Length of each run [s].
DURATION_S = 10.0
#: The rig every run uses.
RIG = "scara"
#: How long the subscriber has to say it is ready, and to report after the run [s].
SUBSCRIBER_TIMEOUT_S = 30.0
#: The subscriber stops once it got ``done`` and nothing more came for this long [s].
QUIET_S = 0.5
#: Tries per run: a run the drives' watchdog stopped (a host stall of more than 20 ms, which
#: happens on a shared VM) is repeated, and kept aside as discarded.
ATTEMPTS = 3

#: Per-run keys kept from the loop's result (hil.loop.timing.TIMING_KEYS and the stop reason).
RUN_KEYS = (
    "cycles",
    "busy_us_p50",
    "busy_us_p99",
    "busy_us_max",
    "lateness_us_p50",
    "lateness_us_p99",
    "lateness_us_max",
    "compute_us_p50",
    "latency_us_p99",
    "deadline_misses",
    "deadline_miss_fraction",
    "stop_reason",
    "encoder_misses",
)


def control_key(rig: str) -> str:
    """Where the benchmark talks to its subscriber process (``probe``, ``done``)."""
    return f"hil/{rig}/bench/control"


# -- arithmetic (pure) ---------------------------------------------------------------------------


def count_gaps(cycles: list[int]) -> tuple[int, int]:
    """Gaps in a run's received cycle indices: (number of gaps, cycles missing in them).

    Parameters
    ----------
    cycles
        The cycle indices in the order received.

    A gap is a jump of more than one between consecutive indices; a repeat or a step back
    (which loopback never produces) counts as a gap with nothing missing.
    """
    gaps = missing = 0
    for previous, cycle in zip(cycles, cycles[1:]):
        if cycle != previous + 1:
            gaps += 1
            missing += max(0, cycle - previous - 1)
    return gaps, missing


def summarise_runs(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians without and with telemetry, and the cost.

    Parameters
    ----------
    runs
        Per-run records with ``telemetry`` (bool) and :data:`RUN_KEYS`; the runs with
        telemetry also have ``expected``, ``delivered``, ``gaps``, ``missing`` and
        ``stats_dropped``.

    Returns
    -------
    ``busy_us_p50_without`` / ``_with`` (median over the runs of each run's median busy time
    [µs]), ``cost_us_p50`` (their difference), the same for the p99, lateness p99 [µs] and
    deadline misses (medians over the runs), the range of each kind's per-run median busy time,
    the paired differences (each run with telemetry minus the run without just before it),
    the subscriber's totals and ``within_target``.
    """
    without = [r for r in runs if not r["telemetry"]]
    with_ = [r for r in runs if r["telemetry"]]
    if not without or not with_:
        raise ValueError("need at least one run without and one with telemetry")

    def median(group: list[dict[str, Any]], key: str) -> float:
        return float(statistics.median(r[key] for r in group))

    summary: dict[str, Any] = {}
    for key in ("busy_us_p50", "busy_us_p99", "lateness_us_p99", "deadline_misses"):
        summary[f"{key}_without"] = median(without, key)
        summary[f"{key}_with"] = median(with_, key)
    summary["cost_us_p50"] = summary["busy_us_p50_with"] - summary["busy_us_p50_without"]
    summary["cost_us_p99"] = summary["busy_us_p99_with"] - summary["busy_us_p99_without"]
    # how far runs of one kind differ among themselves, and each with-run against the
    # without-run just before it: the resolution of the cost on this host
    for name, group in (("without", without), ("with", with_)):
        values = [float(r["busy_us_p50"]) for r in group]
        summary[f"busy_us_p50_range_{name}"] = [min(values), max(values)]
    summary["paired_cost_us_p50"] = [float(b["busy_us_p50"] - a["busy_us_p50"]) for a, b in zip(without, with_)]
    summary["expected"] = sum(r["expected"] for r in with_)
    summary["delivered"] = sum(r["delivered"] for r in with_)
    summary["delivered_fraction"] = summary["delivered"] / summary["expected"] if summary["expected"] else None
    summary["gaps"] = sum(r["gaps"] for r in with_)
    summary["missing"] = sum(r["missing"] for r in with_)
    summary["telemetry_dropped"] = sum(r["stats_dropped"] for r in with_)
    summary["target_us"] = TARGET_US
    summary["within_target"] = summary["cost_us_p50"] <= TARGET_US
    return summary


def format_telemetry(results: dict[str, Any]) -> str:
    """A Markdown table of :func:`benchmark_telemetry`'s runs, then the medians and the cost."""
    lines = [
        "| run | telemetry | cycles | busy p50 / p99 / max µs | lateness p50 / p99 / max µs | deadline misses "
        "| delivered / expected | gaps (missing) | dropped (stats) | stop |",
        "|---:|---|---:|---|---|---:|---|---|---:|---|",
    ]
    for i, r in enumerate(results["runs"], 1):
        if r["telemetry"]:
            delivered = f"{r['delivered']} / {r['expected']}"
            gaps = f"{r['gaps']} ({r['missing']})"
            dropped = str(r["stats_dropped"])
        else:
            delivered = gaps = dropped = "—"
        lines.append(
            f"| {i} | {'with' if r['telemetry'] else 'without'} | {r['cycles']} | {_us(r, 'busy')} | {_us(r, 'lateness')} | "
            f"{r['deadline_misses']} | {delivered} | {gaps} | {dropped} | {r['stop_reason'] or 'completed'} |"
        )
    s = results["summary"]
    n_without = sum(1 for r in results["runs"] if not r["telemetry"])
    n_with = len(results["runs"]) - n_without
    verdict = "within" if s["within_target"] else "OVER"
    fraction = "—" if s["delivered_fraction"] is None else f"{100 * s['delivered_fraction']:.3f} %"
    lines += [
        "",
        f"| median over runs ({n_without} without, {n_with} with) | without | with | difference |",
        "|---|---:|---:|---:|",
        f"| busy p50 µs | {s['busy_us_p50_without']:.2f} | {s['busy_us_p50_with']:.2f} | {s['cost_us_p50']:+.2f} |",
        f"| busy p99 µs | {s['busy_us_p99_without']:.1f} | {s['busy_us_p99_with']:.1f} | {s['cost_us_p99']:+.1f} |",
        f"| lateness p99 µs | {s['lateness_us_p99_without']:.0f} | {s['lateness_us_p99_with']:.0f} | "
        f"{s['lateness_us_p99_with'] - s['lateness_us_p99_without']:+.0f} |",
        f"| deadline misses | {s['deadline_misses_without']:.0f} | {s['deadline_misses_with']:.0f} | "
        f"{s['deadline_misses_with'] - s['deadline_misses_without']:+.0f} |",
        "",
        f"- cost of telemetry to the loop: {s['cost_us_p50']:+.2f} µs median busy time per cycle, "
        f"{verdict} the {s['target_us']:g} µs target",
        f"- resolution: per-run median busy time {_range(s['busy_us_p50_range_without'])} µs without, "
        f"{_range(s['busy_us_p50_range_with'])} µs with; paired differences (with − the run before without) "
        + ", ".join(f"{d:+.1f}" for d in s["paired_cost_us_p50"])
        + " µs",
        f"- subscriber in another process: {s['delivered']} of {s['expected']} samples ({fraction}), "
        f"{s['gaps']} gaps ({s['missing']} missing); telemetry_dropped in stats: {s['telemetry_dropped']}",
    ]
    for r in results.get("discarded", []):
        lines.append(
            f"- discarded and repeated: a run {'with' if r['telemetry'] else 'without'} telemetry stopped "
            f"after {r['cycles']} cycles: {r['stop_reason']}"
        )
    return "\n".join(lines)


def _range(values: list[float]) -> str:
    return f"{values[0]:.1f}–{values[1]:.1f}"


def _us(r: dict[str, Any], name: str) -> str:
    return f"{r[f'{name}_us_p50']:.1f} / {r[f'{name}_us_p99']:.1f} / {r[f'{name}_us_max']:.0f}"


# -- the runs ------------------------------------------------------------------------------------


def _rig(realtime: bool = True) -> Any:
    from hil.loop.session import resolve_rig

    rig = resolve_rig(RIG, realtime=realtime)
    return replace(rig, service=replace(rig.service, end_of_run="disable"))  # both kinds end alike


def run_without(duration_s: float) -> dict[str, Any]:
    """One realtime run of a plain loop (no hooks): the loop's timing."""
    from hil.loop.session import plan_run, run_in_process

    plan = plan_run(_rig(), None, None, duration_s)
    result, _, _ = run_in_process(plan)
    return {"telemetry": False, **{key: result.get(key) for key in RUN_KEYS}}


def run_with(duration_s: float) -> dict[str, Any]:
    """One realtime run of the controller service publishing on Zenoh, watched by a subscriber
    process: the loop's timing and what the subscriber got."""
    from hil.loop.session import cohosted_bus
    from hil.service.controller_service import ControllerService
    from hil.service.endpoint import ServiceEndpoint
    from hil.telemetry.zenoh_session import LISTEN, close_session, default_config, open_session
    from hil.trajectories import load_trajectory
    from hil_common.robots import load_robot

    rig = _rig()
    robot = load_robot(rig.robot)
    trajectory = load_trajectory(robot.trajectory, duration_s)
    rig, bus, emulator_bus = cohosted_bus(rig, robot, trajectory, robot.start)
    endpoint_address = f"tcp/127.0.0.1:{free_tcp_port()}"
    try:
        service = ControllerService(rig, bus, None, trajectory, start=robot.start)
        session = open_session(default_config(endpoint_address, LISTEN), "bench")
        subscriber = _Subscriber(endpoint_address, rig.name)
        try:
            subscriber.wait_ready(session)
            endpoint = ServiceEndpoint(service, session)
            endpoint.start()
            shutdown = threading.Event()
            started: dict[str, Any] = {}

            def start_then_wait() -> None:
                started.update(service.handle("start", b""))
                while not (service.results and service.mode in (Mode.IDLE, Mode.FAULT, Mode.ESTOP)):
                    time.sleep(0.01)
                shutdown.set()

            threading.Thread(target=start_then_wait, name="bench-start", daemon=True).start()
            try:
                service.serve(shutdown)  # the loop runs in this thread, as in `hil serve`
            finally:
                endpoint.close()
            if not started.get("ok"):
                raise RuntimeError(f"the service did not start: {started.get('reason')}")
            published, dropped = endpoint.publisher.published, endpoint.publisher.dropped
            report = subscriber.finish(session)
        finally:
            subscriber.kill()
            close_session(session)
    finally:
        bus.shutdown()
        emulator_bus.shutdown()
    result = service.results[-1]
    record = {"telemetry": True, **{key: result.get(key) for key in RUN_KEYS}}
    record.update(
        expected=result["cycles"],
        delivered=report["received"],
        gaps=report["gaps"],
        missing=report["missing"],
        stats_dropped=report["stats_dropped"],
        stats_messages=report["stats_messages"],
        publisher_published=published,
        publisher_dropped=dropped,
    )
    return record


def benchmark_telemetry(repeats: int = 3, duration_s: float = DURATION_S) -> dict[str, Any]:
    """``repeats`` runs without and ``repeats`` with telemetry, alternating (without first);
    a run that stopped early is repeated up to :data:`ATTEMPTS` times in all (the last try is
    kept either way, the others are listed under ``discarded``)."""
    runs: list[dict[str, Any]] = []
    discarded: list[dict[str, Any]] = []
    for _ in range(repeats):
        for run in (run_without, run_with):
            for attempt in range(ATTEMPTS):
                record = run(duration_s)
                if record["stop_reason"] is None or attempt == ATTEMPTS - 1:
                    runs.append(record)
                    break
                discarded.append(record)
    return {
        "rig": RIG,
        "duration_s": duration_s,
        "period_s": _rig().period_s,
        "repeats": repeats,
        "runs": runs,
        "discarded": discarded,
        "summary": summarise_runs(runs),
    }


class _Subscriber:
    """The subscriber process (``python -m hil.benchmarks.telemetry ENDPOINT RIG``), its stdout
    read line by line."""

    def __init__(self, endpoint: str, rig: str) -> None:
        self.rig = rig
        self.process = subprocess.Popen(
            [sys.executable, "-m", "hil.benchmarks.telemetry", endpoint, rig], stdout=subprocess.PIPE, text=True
        )
        self.lines: list[str] = []
        assert self.process.stdout is not None
        self._reader = threading.Thread(target=self._read, args=(self.process.stdout,), daemon=True)
        self._reader.start()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            self.lines.append(line.strip())

    def _await(self, what: str, session: Any, put: bytes | None) -> str:
        deadline = time.monotonic() + SUBSCRIBER_TIMEOUT_S
        while time.monotonic() < deadline:
            if put is not None:
                session.put(control_key(self.rig), put)
            for line in self.lines:
                if line.startswith(what):
                    return line
            if self.process.poll() is not None:
                self._reader.join(1.0)
                if not any(line.startswith(what) for line in self.lines):
                    raise RuntimeError(f"the subscriber process exited ({self.process.returncode}): {self.lines}")
            time.sleep(0.02)
        raise RuntimeError(f"the subscriber process did not say {what!r} within {SUBSCRIBER_TIMEOUT_S:g} s")

    def wait_ready(self, session: Any) -> None:
        """Probe until the subscriber got a probe: from then on its subscriptions are known."""
        self._await("probe", session, b"probe")

    def finish(self, session: Any) -> dict[str, Any]:
        """Tell it the run is over; its report."""
        session.put(control_key(self.rig), b"done")
        line = self._await("{", session, None)
        self.process.wait(SUBSCRIBER_TIMEOUT_S)
        report: dict[str, Any] = json.loads(line)
        return report

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10.0)


# -- the subscriber process ------------------------------------------------------------------------


def subscriber_main(argv: list[str]) -> int:
    """``python -m hil.benchmarks.telemetry ENDPOINT RIG``: count the state samples of the rig
    until told ``done`` on :func:`control_key` (and nothing came for :data:`QUIET_S`), then
    print one JSON line: ``received``, ``gaps``, ``missing`` (over all runs), ``runs``,
    ``stats_dropped`` (the sum of the stats' ``telemetry_dropped``), ``stats_messages``."""
    import zenoh

    from hil.telemetry import state
    from hil.telemetry.keys import RigKeys
    from hil.telemetry.zenoh_session import CONNECT, close_session, default_config, open_session

    endpoint, rig = argv
    keys = RigKeys(rig)
    session = open_session(default_config(endpoint, CONNECT), "bench subscriber")
    try:
        states = session.declare_subscriber(keys.state, zenoh.handlers.FifoChannel(1 << 16))
        stats = session.declare_subscriber(keys.stats, zenoh.handlers.FifoChannel(256))
        control = session.declare_subscriber(control_key(rig), zenoh.handlers.FifoChannel(256))
        cycles: dict[int, list[int]] = {}
        stats_dropped = stats_messages = 0
        done_at: float | None = None
        last_sample = time.monotonic()
        while True:
            while (sample := states.try_recv()) is not None:
                decoded = state.decode(sample.payload.to_bytes())
                cycles.setdefault(decoded["run"], []).append(decoded["cycle"])
                last_sample = time.monotonic()
            while (message := stats.try_recv()) is not None:
                stats_dropped += int(json.loads(message.payload.to_bytes())["telemetry_dropped"])
                stats_messages += 1
            while (command := control.try_recv()) is not None:
                word = command.payload.to_bytes()
                if word == b"probe":
                    print("probe", flush=True)
                elif word == b"done" and done_at is None:
                    done_at = time.monotonic()
            now = time.monotonic()
            if done_at is not None and now - max(done_at, last_sample) > QUIET_S:
                break
            time.sleep(0.005)
        gaps = missing = 0
        for run_cycles in cycles.values():
            g, m = count_gaps(run_cycles)
            gaps, missing = gaps + g, missing + m
        print(
            json.dumps(
                {
                    "received": sum(len(c) for c in cycles.values()),
                    "gaps": gaps,
                    "missing": missing,
                    "runs": sorted(cycles),
                    "stats_dropped": stats_dropped,
                    "stats_messages": stats_messages,
                }
            ),
            flush=True,
        )
    finally:
        close_session(session)
    return 0


if __name__ == "__main__":
    raise SystemExit(subscriber_main(sys.argv[1:]))
