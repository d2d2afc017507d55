"""``hil monitor`` as a subprocess against a test publisher in the hub session streaming encoded
state samples at 1 kHz (a stand-in for the controller service): ``--json`` loses nothing, the
live view refreshes at 5 Hz or more and shows a liveliness token going away."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
import zenoh

from hil.cli import main
from hil.telemetry import messages, state
from hil.telemetry.keys import RigKeys

RIG = "monrig"
PERIOD_S = 0.001
STATUS = {
    "rig": RIG,
    "mode": "running",
    "controller": "pd",
    "space": "joint",
    "trajectory": "kelly-joint",
    "drives": [],
    "bad_frames": {},
    "stamp_ns": 0,
}


def encoded(run: int, cycle: int) -> bytes:
    t = cycle * PERIOD_S
    return state.encode(
        run,
        cycle,
        0,
        t,
        time.monotonic_ns(),
        20_000,
        15_000,
        120_000,
        (math.sin(t), math.cos(t)),
        (0.1, 0.2),
        (math.nan, math.nan),
        (0.3, 0.2),
        (0.3, 0.2),
        (0.001 * math.sin(5 * t), -0.0005),
        (1.5, -0.2),
        (0.3, -0.05),
        (False, cycle % 100 == 0),
    )


class Streamer:
    """Publishes state samples on ``hil/<rig>/state`` from the hub session (BLOCK: the test
    publisher itself drops nothing, so every loss would be the monitor's)."""

    def __init__(self, session: Any, rig: str = RIG) -> None:
        self.keys = RigKeys(rig)
        self.session = session
        self.publisher = session.declare_publisher(
            self.keys.state,
            encoding=zenoh.Encoding(state.BINARY_ENCODING),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def warm_up(self, received: Callable[[], bool], timeout_s: float = 10.0) -> None:
        """Status messages every 10 ms until the monitor shows one, then 50 ms more.

        A subscriber declared in another process starts getting data ~0.3 s after its
        declaration, although the publisher's matching status is true at once, and one sample
        can be lost as the data starts to flow. So the stream starts once the monitor has
        shown data on a key it subscribed to together with the state (not on the state itself,
        whose counts the test checks).
        """
        deadline = time.monotonic() + timeout_s
        while not received():
            assert time.monotonic() < deadline, "the monitor never showed a warm-up status"
            self.session.put(self.keys.status, messages.dumps(STATUS))
            time.sleep(0.01)
        time.sleep(0.05)

    def stream(self, run: int, n: int, stop: threading.Event | None = None) -> float:
        """``n`` samples of run ``run`` at 1 kHz (sleep, then spin to the tick); returns the
        time it took [s]."""
        start = next_s = time.perf_counter()
        for cycle in range(n):
            if stop is not None and stop.is_set():
                break
            self.publisher.put(encoded(run, cycle))
            next_s += PERIOD_S
            if (wait := next_s - time.perf_counter()) > 0.0003:
                time.sleep(wait - 0.0003)
            while time.perf_counter() < next_s:
                pass
        return time.perf_counter() - start


class Output:
    """Collects a pipe's bytes on a thread; the test polls it."""

    def __init__(self, pipe: Any) -> None:
        self._chunks: list[bytes] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe: Any) -> None:
        while chunk := os.read(pipe.fileno(), 65536):
            with self._lock:
                self._chunks.append(chunk)

    def text(self) -> str:
        with self._lock:
            return b"".join(self._chunks).decode(errors="replace")

    def wait_for(self, predicate: Callable[[str], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self.text()):
                return True
            time.sleep(0.01)
        return predicate(self.text())

    def close(self) -> None:
        self._thread.join(timeout=5)


def spawn(endpoint: str, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "hil", "monitor", *args, "--zenoh-endpoint", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, **(env or {})},
    )


def finish(proc: subprocess.Popen[bytes], out: Output, timeout_s: float = 15.0) -> tuple[int, str, str]:
    try:
        rc = proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out.close()
    assert proc.stderr is not None
    return rc, out.text(), proc.stderr.read().decode(errors="replace")


SUMMARY = re.compile(r"(\d+) samples, (\d+) gaps \((\d+) missing, (\d+) backwards\), (\d+) undecodable")


def test_json_mode_gets_every_sample_of_a_1khz_stream_and_ends_at_sigint(hub_session, zenoh_endpoint):
    token = hub_session.liveliness().declare_token(RigKeys(RIG).alive_token("controller"))
    streamer = Streamer(hub_session)
    proc = spawn(zenoh_endpoint, "--rig", RIG, "--json")
    out = Output(proc.stdout)
    try:
        streamer.warm_up(lambda: f'"key": "hil/{RIG}/status"' in out.text())
        took_s = streamer.stream(run=1, n=3000)
        hub_session.put(streamer.keys.state, b"\x01\x02\x03")  # undecodable
        hub_session.put(streamer.keys.status, messages.dumps({"rig": RIG, "mode": "idle"}))
        assert out.wait_for(lambda text: '"mode": "idle"' in text, timeout_s=5)
    finally:
        proc.send_signal(signal.SIGINT)
        rc, stdout, stderr = finish(proc, out)
    token.undeclare()
    assert rc == 0, stderr
    assert 2.9 < took_s < 4.0  # it really was a 1 kHz stream
    lines = [json.loads(line) for line in stdout.splitlines()]
    assert {"key": f"hil/{RIG}/alive/controller", "alive": True} in lines
    cycles = [line["sample"]["cycle"] for line in lines if "sample" in line]
    assert cycles == list(range(3000))  # every sample, in order
    one = next(line for line in lines if "sample" in line)
    assert one["key"] == f"hil/{RIG}/state" and set(one["sample"]) == set(state.NAMES)
    assert one["sample"]["q_d_rad"] == [None, None] and one["sample"]["saturated"] == [False, True]
    assert {"key": f"hil/{RIG}/state", "error": f"state sample of 3 bytes, expected {state.SIZE}"} in lines
    assert {"key": f"hil/{RIG}/status", "message": {"rig": RIG, "mode": "idle"}} in lines
    received, gaps, missing, backwards, undecodable = map(int, SUMMARY.search(stderr).groups())  # type: ignore[union-attr]
    assert (gaps, missing, backwards, undecodable) == (0, 0, 0, 1)
    assert received == 3000


TERMINAL = {"TTY_COMPATIBLE": "1", "TERM": "xterm", "NO_COLOR": "1", "COLUMNS": "120", "LINES": "80"}
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
FRAMES = re.compile(r"(\d+) frames in ([\d.]+) s \(([\d.]+) Hz; interval median ([\d.]+) ms, max ([\d.]+) ms\)")


def test_view_refreshes_at_5_hz_and_shows_a_token_going_away(hub_session, zenoh_endpoint):
    keys = RigKeys(RIG)
    controller = hub_session.liveliness().declare_token(keys.alive_token("controller"))
    emulator = hub_session.liveliness().declare_token(keys.alive_token("emulator"))
    streamer = Streamer(hub_session)
    stop = threading.Event()
    proc = spawn(zenoh_endpoint, "--rig", RIG, "--duration", "2.5", env=TERMINAL)
    out = Output(proc.stdout)
    thread = threading.Thread(target=streamer.stream, args=(1, 60_000, stop), daemon=True)
    try:
        streamer.warm_up(lambda: "RUNNING" in ANSI.sub("", out.text()))
        thread.start()
        assert out.wait_for(lambda text: "emulator alive" in ANSI.sub("", text), timeout_s=10)
        seen = len(ANSI.sub("", out.text()))
        emulator.undeclare()
        t0 = time.monotonic()
        assert out.wait_for(lambda text: "emulator DEAD" in ANSI.sub("", text)[seen:], timeout_s=2)
        dead_after_s = time.monotonic() - t0
    finally:
        rc, stdout, stderr = finish(proc, out)
        stop.set()
        if thread.is_alive():
            thread.join()
        controller.undeclare()
    assert rc == 0, stderr
    assert dead_after_s < 1.0  # at the next refresh (200 ms apart), with room for a loaded machine
    frames, elapsed_s, _, median_ms, _ = map(float, FRAMES.search(stderr).groups())  # type: ignore[union-attr]
    assert 2.0 <= elapsed_s <= 3.5, stderr
    # 5 Hz: refreshes 200 ms apart (the median, so that one stall of a busy machine does not count)
    assert frames >= 10 and median_ms <= 205.0, stderr
    plain = ANSI.sub("", stdout)
    assert plain.count(f"hil monitor  rig {RIG}") >= frames  # each refresh redrew the view
    assert "controller alive" in plain and "controller pd (joint)" in plain
    received, gaps, missing, backwards, undecodable = map(int, SUMMARY.search(stderr).groups())  # type: ignore[union-attr]
    assert received >= 1000 and (gaps, missing, backwards, undecodable) == (0, 0, 0, 0)


def test_without_rig_it_watches_the_rig_whose_controller_is_alive(hub_session, zenoh_endpoint):
    token = hub_session.liveliness().declare_token("hil/found-rig/alive/controller")
    proc = spawn(zenoh_endpoint, "--json", "--duration", "0.5")
    rc, stdout, stderr = finish(proc, Output(proc.stdout))
    token.undeclare()
    assert rc == 0, stderr
    assert json.loads(stdout.splitlines()[0]) == {"key": "hil/found-rig/alive/controller", "alive": True}
    assert stderr.startswith("hil monitor: rig found-rig, ")


def test_without_rig_several_alive_controllers_exit_2(hub_session, zenoh_endpoint):
    tokens = [hub_session.liveliness().declare_token(f"hil/{rig}/alive/controller") for rig in ("rig-a", "rig-b")]
    proc = spawn(zenoh_endpoint, "--json", "--duration", "0.5")
    rc, stdout, stderr = finish(proc, Output(proc.stdout))
    for token in tokens:
        token.undeclare()
    assert rc == 2 and stdout == ""
    assert "rig-a, rig-b" in stderr and "--rig" in stderr and stderr.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--rate", "0"], "--rate"),
        (["--rate", "500"], "--rate"),
        (["--duration", "-1"], "--duration"),
        (["--ring", "4"], "--ring"),
        (["--rig", "a*"], "rig name"),
        (["--zenoh-endpoint", "nowhere"], "PROTOCOL/HOST:PORT"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, words, capsys):
    assert main(["monitor", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hil monitor: error: ") and words in err and err.count("\n") == 1


def test_view_ends_cleanly_at_sigint(hub_session, zenoh_endpoint):
    proc = spawn(zenoh_endpoint, "--rig", RIG, env=TERMINAL)
    out = Output(proc.stdout)
    try:
        assert out.wait_for(lambda text: "view: frame 2," in ANSI.sub("", text), timeout_s=10)
    finally:
        proc.send_signal(signal.SIGINT)
        rc, stdout, stderr = finish(proc, out)
    assert rc == 0, stderr
    assert FRAMES.search(stderr) and "received 0 samples" in ANSI.sub("", stdout)


def test_summary_line_gives_frames_interval_and_counts():
    from hil.cli.monitor import Summary
    from hil.monitor.model import CycleCounter

    counter = CycleCounter()
    for cycle in (0, 1, 2, 5):
        counter.add(1, cycle)
    summary = Summary(
        counter,
        elapsed_s=0.6,
        undecodable=1,
        frame_at_s=[0.0, 0.2, 0.4, 0.6],
        refresh_ms=[1.0, 2.0, 9.0, 3.0],
        drain_ms=[0.5] * 4,
        cpu_ms=[1.0] * 4,
    )
    line = summary.line()
    assert line.startswith(
        "4 frames in 0.60 s (5.00 Hz; interval median 200.0 ms, max 200.0 ms); "
        "4 samples, 1 gaps (2 missing, 0 backwards), 1 undecodable; drain+render median 2.50 ms, max 9.00 ms"
    )
    assert FRAMES.search(line) and SUMMARY.search(line)
