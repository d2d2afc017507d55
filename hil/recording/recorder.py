"""The recorder process: everything a rig publishes on Zenoh (and optionally its CAN bus) into
one MCAP file, as a passive sink.

It subscribes to ``hil/<rig>/**`` with a FIFO channel handler (no Python callbacks: they
would run on a Zenoh thread and keep the process from exiting) and drains it on the calling
thread, writing each sample as it comes (:class:`hil.recording.writer.RecordingWriter`); CAN
frames come from a thread of their own (:class:`hil.recording.can_tap.CanTap`). Memory holds
counters, not messages: the file is written as it grows.

At the start it asks the controller service for its configuration (``hil/<rig>/config``) and
keeps the answer as metadata (``rig``, ``controller``, ``gains``); each ``run-start`` event
adds a ``run-<N>`` record; ``recording`` says how, when and by what command the file was
made, ``recording-end`` (written when the file is closed) what it holds.

:meth:`Recorder.request_stop` only sets a flag, so it is safe from a signal handler; the
recorder then drains what it has received, closes the file properly (summary and index) and
closes the session.
"""

from __future__ import annotations

import json
import socket
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import zenoh

from drivers.transport import open_bus, parse_can_spec
from hil.host.machine import rss_mb
from hil.recording.can_tap import CanTap, frame_json
from hil.recording.writer import LIBRARY, RecordingWriter
from hil.telemetry.keys import RigKeys, check_rig_name
from hil.telemetry.zenoh_session import open_session

#: Capacity of the subscriber's FIFO [samples]: a minute of 1 kHz state samples.
FIFO_SAMPLES = 65536
#: How long to wait for the controller's answer on ``hil/<rig>/config`` [s].
CONFIG_TIMEOUT_S = 1.0
#: ``until_run_end``: how long to keep recording after the run-end event [s].
GRACE_S = 0.5
#: Samples taken from the FIFO before looking at CAN, the flush timer and the stop conditions.
BATCH = 256
#: Sleep when there was nothing to do [s].
IDLE_S = 0.002


@dataclass(frozen=True)
class RecorderOptions:
    """What to record and when to stop.

    Attributes
    ----------
    path
        The MCAP file to write (created: an existing one is refused unless :attr:`overwrite`).
    rig
        The rig whose ``hil/<rig>/**`` is recorded.
    duration_s
        Stop this long after becoming ready [s]; None: until asked to stop.
    until_run_end
        Stop :attr:`grace_s` after the first ``run-end`` event.
    grace_s
        See :attr:`until_run_end` [s].
    can_spec
        ``INTERFACE:CHANNEL`` of a CAN bus to record passively too, or None.
    command_line
        The command that started the recorder, for the ``recording`` metadata.
    config_timeout_s
        How long to wait for the answer on ``hil/<rig>/config`` [s].
    overwrite
        Replace an existing file at :attr:`path` (never one another writer holds).
    """

    path: Path
    rig: str = "scara"
    duration_s: float | None = None
    until_run_end: bool = False
    grace_s: float = GRACE_S
    can_spec: str | None = None
    command_line: tuple[str, ...] = field(default_factory=tuple)
    config_timeout_s: float = CONFIG_TIMEOUT_S
    overwrite: bool = False


def query_config(session: zenoh.Session, key: str, timeout_s: float) -> tuple[dict[str, Any] | None, str]:
    """The controller service's answer on ``key`` (a JSON object), or None and why not."""
    note = f"no answer on {key} within {timeout_s:g} s"
    try:
        for reply in session.get(key, timeout=timeout_s):
            if reply.ok is None:
                reason = reply.err.payload.to_string() if reply.err is not None else "?"
                note = f"{key} answered with an error: {reason}"
                continue
            try:
                answer = json.loads(reply.ok.payload.to_bytes())
            except (json.JSONDecodeError, UnicodeDecodeError):
                note = f"{key} answered with something that is not JSON"
                continue
            if isinstance(answer, dict):
                return answer, f"answered on {reply.ok.key_expr}"
            note = f"{key} answered with JSON that is not an object"
    except zenoh.ZError as error:
        note = f"query on {key} failed: {error}"
    return None, note


def config_records(answer: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The metadata records ``rig``, ``controller`` and ``gains`` of a config answer.

    ``rig`` is the answer's rig object, ``gains`` its gains, ``controller`` every other key
    (robot, controller, trajectory, …)."""
    rig = answer.get("rig")
    gains = answer.get("gains")
    return {
        "rig": rig if isinstance(rig, dict) else {"name": rig},
        "controller": {k: v for k, v in answer.items() if k not in ("rig", "gains")},
        "gains": gains if isinstance(gains, dict) else {},
    }


class Recorder:
    """One recording session.

    Parameters
    ----------
    options
        What to record and when to stop.
    zenoh_config
        The session's configuration (:func:`hil.telemetry.zenoh_session.config_from_args`).

    Raises
    ------
    ValueError
        From the constructor, when the rig name cannot be a key chunk or ``can_spec`` is not
        ``INTERFACE:CHANNEL`` of a python-can interface.
    """

    def __init__(self, options: RecorderOptions, zenoh_config: zenoh.Config) -> None:
        self.options = options
        self.keys = RigKeys(check_rig_name(options.rig))
        self.can = parse_can_spec(options.can_spec) if options.can_spec else None
        self.zenoh_config = zenoh_config
        self.stop_reason: str | None = None
        self.config_present = False
        self.config_note = ""

    def request_stop(self, reason: str = "signal") -> None:
        """Ask the recorder to finish (safe from a signal handler or another thread)."""
        if self.stop_reason is None:
            self.stop_reason = reason

    def run(self, on_ready: Callable[[], None] | None = None) -> dict[str, Any]:
        """Record until a stop condition; returns the summary (see :meth:`summary`).

        Parameters
        ----------
        on_ready
            Called once subscribed, with the file started and its metadata written.

        Raises
        ------
        ZenohSetupError, BusOpenError, RecordingWriteError
            When the session, the bus or the file cannot be opened (the file is then not
            created, or closed properly if it was).
        """
        options, keys = self.options, self.keys
        rss_start = float("nan")
        bus = open_bus(*self.can) if self.can else None
        tap: CanTap | None = None
        writer: RecordingWriter | None = None
        config_note = "not asked"
        started_ns = time.monotonic_ns()
        try:
            session = open_session(self.zenoh_config, "recorder")
            try:
                subscriber = session.declare_subscriber(keys.all, zenoh.handlers.FifoChannel(FIFO_SAMPLES))
                # held until the session closes: others see the recorder while it records
                token = session.liveliness().declare_token(keys.alive_token("recorder"))  # noqa: F841
                answer, config_note = query_config(session, keys.config, options.config_timeout_s)
                writer = RecordingWriter(options.path, overwrite=options.overwrite)
                self._write_start_metadata(writer, answer, config_note)
                self.config_present = answer is not None
                if bus is not None:
                    tap = CanTap(bus)
                    tap.start()
                writer.flush()
                started_ns = time.monotonic_ns()
                rss_start = rss_mb()  # session, subscriber and file open: what stays flat from here
                if on_ready is not None:
                    on_ready()
                self._loop(session, subscriber, writer, tap, started_ns)
            finally:
                try:
                    if writer is not None and not writer.closed:
                        self._drain(subscriber, writer, tap, limit=FIFO_SAMPLES + BATCH)
                finally:
                    session.close()  # type: ignore[no-untyped-call]  # zenoh 1.10's stub leaves close() unannotated
        finally:
            if tap is not None:
                tap.stop()
            if writer is not None and not writer.closed:
                try:
                    if tap is not None:
                        self._drain_can(writer, tap)
                    writer.add_metadata("recording-end", self._end_record(writer, tap, started_ns))
                finally:
                    writer.close()
            if bus is not None:
                bus.shutdown()
        return self.summary(writer, tap, started_ns, rss_start, self.config_note or config_note)

    # -- the loop --------------------------------------------------------------------------

    def _loop(
        self, session: zenoh.Session, subscriber: Any, writer: RecordingWriter, tap: CanTap | None, started_ns: int
    ) -> None:
        options = self.options
        clock = time.monotonic_ns
        end_ns = None if options.duration_s is None else started_ns + int(options.duration_s * 1e9)
        run_end_ns: int | None = None
        while self.stop_reason is None:
            busy = self._drain(subscriber, writer, tap, limit=BATCH)
            now = clock()
            writer.maybe_flush(now)
            if end_ns is not None and now >= end_ns:
                self.request_stop("duration")
            if options.until_run_end and run_end_ns is None and writer.run_ends:
                run_end_ns = now + int(options.grace_s * 1e9)
            if run_end_ns is not None and now >= run_end_ns:
                self.request_stop("run-end")
            if tap is not None and tap.error is not None:
                self.request_stop(tap.error)
            if not self.config_present and writer.run_starts:
                self._ask_config_again(session, writer)
            if not busy:
                time.sleep(IDLE_S)

    def _drain(self, subscriber: Any, writer: RecordingWriter, tap: CanTap | None, limit: int) -> int:
        """Write up to ``limit`` Zenoh samples waiting in the FIFO, then every CAN frame
        waiting; returns how many messages were written."""
        clock = time.monotonic_ns
        done = 0
        while done < limit:
            sample = subscriber.try_recv()
            if sample is None:
                break
            writer.write_zenoh(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), clock())
            done += 1
        if tap is not None:
            done += self._drain_can(writer, tap)
        return done

    def _drain_can(self, writer: RecordingWriter, tap: CanTap) -> int:
        assert self.can is not None
        topic = f"can/{self.can[1]}"
        queue = tap.queue
        done = 0
        while queue:
            receive_ns, message = queue.popleft()
            writer.write_can(topic, frame_json(message), receive_ns)
            done += 1
        return done

    def _ask_config_again(self, session: zenoh.Session, writer: RecordingWriter) -> None:
        """The config was absent at the start but a run has started, so the service is up:
        ask once more (samples wait in the FIFO meanwhile) and keep the answer if one comes."""
        self.config_present = True  # asked at most twice
        answer, note = query_config(session, self.keys.config, self.options.config_timeout_s)
        if answer is None:
            return
        for name, values in config_records(answer).items():
            writer.add_metadata(name, values)
        writer.add_metadata(
            "recording-config",
            {
                "config": f"present: asked again at the start of run {writer.run_starts[0]}, {note}",
            },
        )
        self.config_note = note

    # -- metadata and summary --------------------------------------------------------------

    def _write_start_metadata(self, writer: RecordingWriter, answer: dict[str, Any] | None, note: str) -> None:
        options = self.options
        now = datetime.now(timezone.utc)
        writer.add_metadata(
            "recording",
            {
                "command": list(options.command_line),
                "rig": options.rig,
                "subscribed": self.keys.all,
                "can": options.can_spec,
                "started_utc": now.isoformat(timespec="milliseconds"),
                "started_unix_ns": time.time_ns(),
                "started_monotonic_ns": time.monotonic_ns(),
                "host": socket.gethostname(),
                "library": LIBRARY,
                "config": "present" if answer is not None else f"absent: {note}",
                "log_time": "recorder CLOCK_MONOTONIC at receipt [ns]",
                "publish_time": "the publisher's stamp (state/status/stats stamp_ns, event timestamp) [ns]",
            },
        )
        if answer is not None:
            for name, values in config_records(answer).items():
                writer.add_metadata(name, values)

    def _end_record(self, writer: RecordingWriter, tap: CanTap | None, started_ns: int) -> dict[str, Any]:
        continuity = writer.continuity
        return {
            "stopped_by": self.stop_reason or "error",
            "duration_s": (time.monotonic_ns() - started_ns) / 1e9,
            "messages": dict(writer.counts),
            "state_samples": continuity.samples,
            "state_gaps": continuity.gaps,
            "state_missing": continuity.missing,
            "runs": continuity.summary(),
            "undecodable": writer.undecodable,
            "can_dropped": tap.dropped if tap is not None else None,
        }

    def summary(
        self, writer: RecordingWriter | None, tap: CanTap | None, started_ns: int, rss_start: float, config_note: str
    ) -> dict[str, Any]:
        """What the recording holds: the JSON of ``hil record --json``."""
        path = self.options.path
        counts = dict(writer.counts) if writer is not None else {}
        continuity = writer.continuity if writer is not None else None
        runs = continuity.summary() if continuity is not None else []
        for entry in runs:
            entry["run_start"] = writer is not None and entry["run"] in writer.run_starts
            entry["run_end"] = writer is not None and entry["run"] in writer.run_ends
        return {
            "path": str(path),
            "rig": self.options.rig,
            "bytes": path.stat().st_size if path.exists() else 0,
            "messages": counts,
            "state_samples": continuity.samples if continuity is not None else 0,
            "state_gaps": continuity.gaps if continuity is not None else 0,
            "state_missing": continuity.missing if continuity is not None else 0,
            "runs": runs,
            "run_starts": list(writer.run_starts) if writer is not None else [],
            "run_ends": list(writer.run_ends) if writer is not None else [],
            "undecodable": writer.undecodable if writer is not None else 0,
            "config": "present" if config_note.startswith("answered") else f"absent: {config_note}",
            "can": None
            if self.can is None
            else {
                "channel": f"{self.can[0]}:{self.can[1]}",
                "topic": f"can/{self.can[1]}",
                "frames": counts.get(f"can/{self.can[1]}", 0),
                "dropped": tap.dropped if tap is not None else 0,
            },
            "stopped_by": self.stop_reason,
            "duration_s": (time.monotonic_ns() - started_ns) / 1e9,
            "rss_mb_start": rss_start,
            "rss_mb_end": rss_mb(),
        }
