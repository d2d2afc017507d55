"""A recording read back: state samples as arrays per run, events, stats, metadata, and what
is missing.

A file closed properly is read with the seeking reader (its summary and index). When that
fails, for whatever reason (a recorder that was killed leaves no summary, a copy cut short
has no footer), the file is streamed record by record instead and everything up to the last
complete chunk is kept; the :class:`Recording` then says that it was not closed and where
reading stopped. A file that is not MCAP at all, or is empty, is a :class:`RecordingError`.

The run-start and run-end events of the controller service, its config answer and the
recorder's own metadata are all optional: when one is absent, the run's or the recording's
``missing`` list says so and what it costs (no robot or controller name, no result to check
against, …).
"""

from __future__ import annotations

import json
import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, NamedTuple

import numpy as np
from mcap.exceptions import InvalidMagic
from mcap.reader import SeekingReader
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from hil.recording.continuity import Continuity, RunContinuity
from hil.telemetry.messages import EventKind
from hil.telemetry.state import PHASE_TRAJECTORY

MCAP_MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))

#: State fields kept as int64 columns (N,).
INT_FIELDS = ("run", "cycle", "phase", "stamp_ns", "lateness_ns", "compute_ns", "latency_ns")
#: State fields kept as float64 columns (N,).
FLOAT_FIELDS = ("t_s",)
#: State fields kept as float64 columns (N, 2).
PAIR_FIELDS = ("q_rad", "dq_rad_s", "q_d_rad", "x_m", "x_d_m", "error", "tau_nm", "current_a")
#: State fields kept as bool columns (N, 2).
BOOL_PAIR_FIELDS = ("saturated",)


class RecordingError(Exception):
    """A file that cannot be read as a recording at all; the message starts with its path."""


class TimedMessage(NamedTuple):
    """A JSON message with the time the recorder received it.

    Attributes
    ----------
    log_time_ns
        The recorder's CLOCK_MONOTONIC at receipt [ns].
    message
        The decoded JSON object.
    """

    log_time_ns: int
    message: dict[str, Any]


@dataclass(frozen=True)
class StateSeries:
    """State samples as columns, one row per sample in the order they were recorded.

    Attributes
    ----------
    columns
        Field name (:data:`hil.telemetry.state.NAMES`) → array: (N,) int64 for
        :data:`INT_FIELDS`, (N,) float64 for ``t_s``, (N, 2) float64 for the pairs (NaN where
        the sample had null), (N, 2) bool for ``saturated``. Units as in the field table.
    log_time_ns
        (N,) int64: when the recorder received each sample [ns].
    """

    columns: dict[str, np.ndarray]
    log_time_ns: np.ndarray

    def __len__(self) -> int:
        return int(self.log_time_ns.shape[0])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def select(self, mask: np.ndarray) -> "StateSeries":
        """The rows where ``mask`` (N,) is true."""
        return StateSeries({k: v[mask] for k, v in self.columns.items()}, self.log_time_ns[mask])

    @property
    def trajectory(self) -> "StateSeries":
        """The samples of the trajectory phase (``phase`` 0), without the hold after it."""
        return self.select(self.columns["phase"] == PHASE_TRAJECTORY)


class _StateColumns:
    """Growing flat arrays of state fields (8 bytes per number, not a Python object per sample)."""

    def __init__(self) -> None:
        self.ints = array("q")
        self.floats = array("d")
        self.bools = array("b")
        self.log_ns = array("q")

    def add(self, data: bytes, log_time_ns: int) -> bool:
        """Append one JSON state message; False (and nothing appended) if it is not one."""
        nan = math.nan
        try:
            sample = json.loads(data)
            ints = [int(sample[name]) for name in INT_FIELDS]
            t = sample["t_s"]
            floats = [nan if t is None else float(t)]
            for name in PAIR_FIELDS:
                a, b = sample[name]
                floats.append(nan if a is None else float(a))
                floats.append(nan if b is None else float(b))
            s0, s1 = sample["saturated"]
            bools = [bool(s0), bool(s1)]
        except (ValueError, TypeError, KeyError, OverflowError):
            return False
        self.ints.extend(ints)
        self.floats.extend(floats)
        self.bools.extend(bools)
        self.log_ns.append(log_time_ns)
        return True

    def series(self) -> StateSeries:
        n = len(self.log_ns)
        ints = (
            np.frombuffer(self.ints, dtype=np.int64).reshape(n, len(INT_FIELDS))
            if n
            else np.zeros((0, len(INT_FIELDS)), np.int64)
        )
        width = len(FLOAT_FIELDS) + 2 * len(PAIR_FIELDS)
        floats = np.frombuffer(self.floats, dtype=np.float64).reshape(n, width) if n else np.zeros((0, width))
        bools = np.frombuffer(self.bools, dtype=np.int8).reshape(n, 2) if n else np.zeros((0, 2), np.int8)
        columns: dict[str, np.ndarray] = {}
        for i, name in enumerate(INT_FIELDS):
            columns[name] = ints[:, i].copy()
        columns["t_s"] = floats[:, 0].copy()
        for i, name in enumerate(PAIR_FIELDS):
            columns[name] = floats[:, 1 + 2 * i : 3 + 2 * i].copy()
        columns["saturated"] = bools.astype(bool)
        log_ns = np.frombuffer(self.log_ns, dtype=np.int64).copy() if n else np.zeros(0, np.int64)
        return StateSeries(columns, log_ns)


@dataclass
class RunRecording:
    """One run of the controller as recorded.

    Attributes
    ----------
    run
        The run number.
    state
        Its state samples (trajectory and hold phase; :attr:`StateSeries.trajectory` for the former).
    start
        The data of its ``run-start`` event (robot, controller, space, trajectory, period_s,
        timing, gains, rig, …), from the event or the ``run-<N>`` metadata; None if neither
        was recorded.
    end
        The data of its ``run-end`` event (``result``: the controller's own result dict), or None.
    events
        The events of the run: those naming it in ``data.run`` and those received between
        its first and last sample.
    continuity
        Cycle-index continuity of its samples.
    expected_trajectory_samples
        Cycles of the trajectory phase according to the controller's result (its ``cycles``,
        else duration / period), or None without a run-end event.
    missing
        What a complete run would have that this one lacks, one sentence each.
    """

    run: int
    state: StateSeries
    start: dict[str, Any] | None
    end: dict[str, Any] | None
    events: list[TimedMessage]
    continuity: RunContinuity | None
    expected_trajectory_samples: int | None
    missing: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Started, ended, and every cycle of the trajectory phase is in the recording."""
        return not self.missing

    @property
    def result(self) -> dict[str, Any] | None:
        """The controller's own result dict from the run-end event, or None."""
        result = self.end.get("result") if self.end else None
        return result if isinstance(result, dict) else None


@dataclass
class Recording:
    """A recording file read back.

    Attributes
    ----------
    path
        The file.
    closed
        Whether the file was finished properly (summary and footer readable).
    data_end
        Whether the end of its data section was reached (False: cut inside the data).
    problem
        Where and why reading stopped early, or None.
    library
        The MCAP header's ``library`` (``hil-record …`` for the recorder's files).
    metadata
        Metadata record name → its values, each decoded from JSON text where it is JSON.
    message_counts
        Messages read per topic.
    state
        Every state sample read.
    runs
        Per run, by run number.
    events, stats, status
        The events, stats and status messages read, in file order.
    undecodable
        Messages that could not be read as their channel's message (and ``hil.Raw`` ones).
    missing
        What the recording as a whole lacks, one sentence each.
    """

    path: Path
    closed: bool
    data_end: bool
    problem: str | None
    library: str | None
    metadata: dict[str, dict[str, Any]]
    message_counts: dict[str, int]
    state: StateSeries
    runs: list[RunRecording]
    events: list[TimedMessage]
    stats: list[TimedMessage]
    status: list[TimedMessage]
    undecodable: int
    missing: list[str] = field(default_factory=list)

    @property
    def truncated(self) -> bool:
        """Not closed properly: read by streaming, up to its last complete chunk."""
        return not self.closed

    @property
    def config(self) -> dict[str, Any] | None:
        """The controller service's config answer as recorded (``rig``, ``gains`` and the
        ``controller`` record's keys), or None when it was absent."""
        if "controller" not in self.metadata and "rig" not in self.metadata:
            return None
        answer = dict(self.metadata.get("controller", {}))
        answer["rig"] = self.metadata.get("rig", {})
        answer["gains"] = self.metadata.get("gains", {})
        return answer

    def run(self, number: int) -> RunRecording:
        """The run numbered ``number``; KeyError if it is not in the recording."""
        for run in self.runs:
            if run.run == number:
                return run
        raise KeyError(f"{self.path}: no run {number} (runs: {[r.run for r in self.runs]})")


# -- reading ------------------------------------------------------------------------------


class _Collector:
    """What the records of a file add up to (filled by either way of reading)."""

    def __init__(self) -> None:
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.state = _StateColumns()
        self.events: list[TimedMessage] = []
        self.stats: list[TimedMessage] = []
        self.status: list[TimedMessage] = []
        self.metadata: dict[str, dict[str, Any]] = {}
        self.counts: dict[str, int] = {}
        self.undecodable = 0
        self.library: str | None = None
        self.data_end = False
        self.footer = False

    def header(self, record: Header) -> None:
        self.library = record.library

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        self.metadata[name] = {key: _json_or_text(value) for key, value in values.items()}

    def message(self, schema: Schema | None, channel: Channel, message: Message) -> None:
        topic = channel.topic
        self.counts[topic] = self.counts.get(topic, 0) + 1
        kind = schema.name if schema is not None else ""
        if kind == "hil.State":
            if not self.state.add(message.data, message.log_time):
                self.undecodable += 1
            return
        if kind in ("foxglove.Log", "hil.Stats", "hil.Status"):
            try:
                body = json.loads(message.data)
            except (ValueError, UnicodeDecodeError):
                body = None
            if not isinstance(body, dict):
                self.undecodable += 1
                return
            target = {"foxglove.Log": self.events, "hil.Stats": self.stats, "hil.Status": self.status}[kind]
            target.append(TimedMessage(message.log_time, body))
        elif kind == "hil.Raw":
            self.undecodable += 1


def _json_or_text(value: str) -> Any:
    try:
        return json.loads(value)
    except ValueError:
        return value


def _read_seeking(path: Path) -> _Collector:
    collector = _Collector()
    with open(path, "rb") as fh:
        reader = SeekingReader(fh)
        collector.header(reader.get_header())
        summary = reader.get_summary()
        if summary is None:
            raise ValueError("no summary section")
        for record in reader.iter_metadata():
            collector.add_metadata(record.name, record.metadata)
        for schema, channel, message in reader.iter_messages():
            collector.message(schema, channel, message)
    collector.data_end = collector.footer = True
    return collector


def _read_streaming(path: Path) -> tuple[_Collector, str | None]:
    collector = _Collector()
    problem: str | None = None
    with open(path, "rb") as fh:
        records: Iterator[Any] = StreamReader(fh, skip_magic=False, emit_chunks=False).records
        try:
            for record in records:
                if isinstance(record, Message):
                    channel = collector.channels.get(record.channel_id)
                    if channel is not None:
                        collector.message(collector.schemas.get(channel.schema_id), channel, record)
                elif isinstance(record, Channel):
                    collector.channels[record.id] = record
                elif isinstance(record, Schema):
                    collector.schemas[record.id] = record
                elif isinstance(record, Metadata):
                    collector.add_metadata(record.name, record.metadata)
                elif isinstance(record, Header):
                    collector.header(record)
                elif isinstance(record, DataEnd):
                    collector.data_end = True
                elif isinstance(record, Footer):
                    collector.footer = True
        except InvalidMagic as error:
            if collector.footer:  # the closing magic is wrong or cut
                problem = "the file ends inside its closing magic"
            else:
                raise RecordingError(f"{path}: not an MCAP file ({error})") from None
        except Exception as error:  # noqa: BLE001 - EndOfFile, struct.error, zstd, CRC: all mean "cut here"
            problem = _describe(error, fh.tell())
    return collector, problem


def _describe(error: BaseException, offset: int) -> str:
    name = type(error).__name__
    text = str(error).strip()
    if name == "EndOfFile" or (name == "error" and "unpack requires" in text):
        return f"the file ends in the middle of a record (near byte {offset})"
    return f"unreadable record near byte {offset}: {name}: {text[:120]}"


def read_recording(path: str | Path) -> Recording:
    """Read a recording, finished or cut short.

    Parameters
    ----------
    path
        An MCAP file, normally from ``hil record``.

    Raises
    ------
    RecordingError
        When the file does not exist, is empty, or is not MCAP (``FILE: not an MCAP file (...)``).
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a file")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(len(MCAP_MAGIC))
    except OSError as error:
        raise RecordingError(f"{path}: cannot read: {error.strerror or error}") from None
    if not magic:
        raise RecordingError(f"{path}: empty file, not an MCAP recording")
    if magic != MCAP_MAGIC:
        raise RecordingError(f"{path}: not an MCAP file (it starts with {magic!r}, not the MCAP magic)")
    try:
        collector = _read_seeking(path)
        problem = None
        closed = True
    except Exception:  # noqa: BLE001 - any failure of the seeking reader: stream instead
        collector, problem = _read_streaming(path)
        closed = collector.footer and problem is None
    return _assemble(path, collector, closed, problem)


# -- putting it together ------------------------------------------------------------------


def _event_run(event: Mapping[str, Any]) -> int | None:
    data = event.get("data")
    run = data.get("run") if isinstance(data, dict) else None
    return run if isinstance(run, int) and not isinstance(run, bool) else None


def _expected_cycles(end: dict[str, Any] | None, start: dict[str, Any] | None) -> int | None:
    result = end.get("result") if end else None
    if not isinstance(result, dict):
        return None
    cycles = result.get("cycles")
    if isinstance(cycles, int) and not isinstance(cycles, bool):
        return cycles
    duration, period = result.get("duration_s"), result.get("period_s") or (start or {}).get("period_s")
    if isinstance(duration, (int, float)) and isinstance(period, (int, float)) and period > 0:
        return int(round(duration / period))
    return None


def _assemble(path: Path, c: _Collector, closed: bool, problem: str | None) -> Recording:
    state = c.state.series()
    starts: dict[int, dict[str, Any]] = {}
    ends: dict[int, dict[str, Any]] = {}
    for timed in c.events:
        kind, named = timed.message.get("kind"), _event_run(timed.message)
        if named is None:
            continue
        if kind == EventKind.RUN_START:
            starts[named] = dict(timed.message["data"])
        elif kind == EventKind.RUN_END:
            ends[named] = dict(timed.message["data"])
    for name, values in c.metadata.items():  # run-<N> records survive a lost chunk
        if name.startswith("run-") and name[4:].isdigit():
            starts.setdefault(int(name[4:]), dict(values))

    continuity = Continuity()
    for run_number, cycle, phase in zip(state["run"].tolist(), state["cycle"].tolist(), state["phase"].tolist()):
        continuity.add(run_number, cycle, phase)

    numbers = sorted(set(continuity.runs) | set(starts) | set(ends))
    runs = []
    for number in numbers:
        series = state.select(state["run"] == number)
        start, end = starts.get(number), ends.get(number)
        track = continuity.runs.get(number)
        if len(series):
            first, last = int(series.log_time_ns[0]), int(series.log_time_ns[-1])
            events = [e for e in c.events if _event_run(e.message) == number or first <= e.log_time_ns <= last]
        else:
            events = [e for e in c.events if _event_run(e.message) == number]
        expected = _expected_cycles(end, start)
        run = RunRecording(number, series, start, end, events, track, expected)
        run.missing = _run_missing(run, closed)
        runs.append(run)

    recording = Recording(
        path=path,
        closed=closed,
        data_end=c.data_end,
        problem=problem,
        library=c.library,
        metadata=c.metadata,
        message_counts=c.counts,
        state=state,
        runs=runs,
        events=c.events,
        stats=c.stats,
        status=c.status,
        undecodable=c.undecodable,
    )
    recording.missing = _recording_missing(recording)
    return recording


def _run_missing(run: RunRecording, closed: bool) -> list[str]:
    missing = []
    if run.start is None:
        missing.append("no run-start event: the robot, controller and period of the run are not recorded")
    if run.end is None:
        why = "the file was cut before it" if not closed else "the run had not ended when the recording stopped"
        missing.append(f"no run-end event ({why}): no result of the controller's to check against")
    elif run.result is None:
        missing.append("the run-end event carries no result")
    track = run.continuity
    if track is None:
        missing.append("no state samples")
        return missing
    if track.started_late:
        missing.append(
            f"the recording begins at cycle {track.first_cycle}: cycles 0–{track.first_cycle - 1} are not in it"
        )
    if track.gaps:
        missing.append(f"{track.missing} cycles missing in {track.gaps} gaps")
    if track.out_of_order:
        missing.append(f"{track.out_of_order} samples repeated or out of order")
    expected = run.expected_trajectory_samples
    if expected is not None and track.trajectory_samples != expected:
        missing.append(
            f"trajectory phase: {track.trajectory_samples} samples of the {expected} cycles the controller ran"
        )
    return missing


def _recording_missing(recording: Recording) -> list[str]:
    missing = []
    if not recording.closed:
        where = "cut inside its data" if not recording.data_end else "cut after its data (summary missing)"
        missing.append(
            f"the file was not closed properly ({where}): read up to its last complete chunk"
            + (f"; {recording.problem}" if recording.problem else "")
        )
    meta = recording.metadata
    if recording.config is None and "recording" not in meta:
        missing.append("no config metadata (rig, controller, gains)")
    if "recording" not in meta:
        missing.append("no 'recording' metadata: not written by hil record")
    else:
        note = meta["recording"].get("config")
        if recording.config is None and isinstance(note, str) and note.startswith("absent"):
            missing.append(f"the controller's config answer is {note}")
        if "recording-end" not in meta:
            missing.append("no 'recording-end' metadata: the recorder did not finish")
    if not len(recording.state):
        missing.append("no state samples")
    return missing
