"""The MCAP recording sink: what each Zenoh sample becomes in the file (read back by the mcap
library itself), chunking and flushing, continuity counting, and the recorder in this process
against real Zenoh peers and a python-can virtual bus."""

from __future__ import annotations

import base64
import json
import math
import threading
import time
from pathlib import Path

import can
import pytest
import zenoh
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from hil.recording.continuity import Continuity
from hil.recording.reader import read_recording
from hil.recording.recorder import Recorder, RecorderOptions
from hil.recording.synthetic import stats_message, status_message, synthetic_sample
from hil.recording.writer import (
    CHUNK_SIZE,
    RecordingExistsError,
    RecordingWriteError,
    RecordingWriter,
    metadata_values,
)
from hil.telemetry import messages, state
from hil.telemetry.keys import RigKeys
from hil.telemetry.zenoh_session import CONNECT, default_config

KEYS = RigKeys("rigw")


def _event(kind: str, stamp_ns: int, **data: object) -> bytes:
    return messages.dumps(messages.event(kind, kind, stamp_ns, **data))


def _read_all(
    path: Path,
) -> tuple[dict[str, tuple[str, str, str]], dict[str, list[tuple[int, int, int, bytes]]], dict[str, dict[str, str]]]:
    """topic → (schema name, schema encoding, message encoding); topic → messages; metadata."""
    channels: dict[str, tuple[str, str, str]] = {}
    msgs: dict[str, list[tuple[int, int, int, bytes]]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            channels.setdefault(channel.topic, (schema.name, schema.encoding, channel.message_encoding))
            msgs.setdefault(channel.topic, []).append(
                (message.log_time, message.publish_time, message.sequence, message.data)
            )
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return channels, msgs, metadata


def test_every_kind_of_sample_gets_its_channel_schema_and_times(tmp_path):
    path = tmp_path / "w.mcap"
    payloads = [synthetic_sample(3, k, 0.001, 5_000_000 + k * 1_000_000) for k in range(5)]
    with RecordingWriter(path) as writer:
        writer.write_zenoh(
            KEYS.events,
            _event(
                "run-start", 4_000_000_123, run=3, robot="scara", controller="pd", space="operational", period_s=0.001
            ),
            messages.JSON_ENCODING,
            100,
        )
        for k, payload in enumerate(payloads):
            writer.write_zenoh(KEYS.state, payload, state.BINARY_ENCODING, 1000 + k)
        writer.write_zenoh(KEYS.status, status_message("rigw", 3, 4, 77), messages.JSON_ENCODING, 2000)
        writer.write_zenoh(KEYS.stats, stats_message(1000, 88), messages.JSON_ENCODING, 2001)
        writer.write_zenoh("hil/rigw/other", b'{"a": 1}', "application/json", 2002)
        writer.add_metadata("rig", {"name": "rigw", "period_s": 0.001, "nan": math.nan})
    channels, msgs, metadata = _read_all(path)
    assert channels == {
        KEYS.events: ("foxglove.Log", "jsonschema", "json"),
        KEYS.state: ("hil.State", "jsonschema", "json"),
        KEYS.status: ("hil.Status", "jsonschema", "json"),
        KEYS.stats: ("hil.Stats", "jsonschema", "json"),
        "hil/rigw/other": ("hil.Json", "jsonschema", "json"),
    }
    states = msgs[KEYS.state]
    assert [json.loads(data) for *_, data in states] == [state.to_json_dict(state.decode(p)) for p in payloads]
    assert [(log, pub, seq) for log, pub, seq, _ in states] == [
        (1000 + k, 5_000_000 + k * 1_000_000, k) for k in range(5)
    ]
    # an event's publish time is its own timestamp; status and stats use their stamp_ns
    assert msgs[KEYS.events][0][:2] == (100, 4_000_000_123)
    assert msgs[KEYS.status][0][:2] == (2000, 77) and msgs[KEYS.stats][0][:2] == (2001, 88)
    # metadata values are all strings holding JSON, NaN as null; run-start adds run-<N>
    assert metadata["rig"] == {"name": '"rigw"', "period_s": "0.001", "nan": "null"}
    assert json.loads(metadata["run-3"]["controller"]) == "pd" and json.loads(metadata["run-3"]["run"]) == 3
    assert writer.counts == {KEYS.events: 1, KEYS.state: 5, KEYS.status: 1, KEYS.stats: 1, "hil/rigw/other": 1}
    assert writer.run_starts == [3] and writer.continuity.samples == 5 and writer.continuity.gaps == 0


def test_the_json_form_of_state_samples_is_recorded_the_same_as_the_binary(tmp_path):
    binary = synthetic_sample(1, 7, 0.001, 123)
    as_json = state.encode_json(state.decode(binary))
    with RecordingWriter(tmp_path / "j.mcap") as writer:
        writer.write_zenoh(KEYS.state, binary, state.BINARY_ENCODING, 1)
        writer.write_zenoh(KEYS.state, as_json, state.JSON_ENCODING, 2)
    _, msgs, _ = _read_all(tmp_path / "j.mcap")
    first, second = (data for *_, data in msgs[KEYS.state])
    assert first == second


def test_payloads_that_are_not_their_keys_message_go_to_a_raw_channel_of_the_same_topic(tmp_path):
    path = tmp_path / "raw.mcap"
    with RecordingWriter(path) as writer:
        writer.write_zenoh(KEYS.state, b"\x01\x02\x03", state.BINARY_ENCODING, 1)
        writer.write_zenoh(KEYS.events, b"not json", "application/json", 2)
        writer.write_zenoh(KEYS.stats, b"[1, 2]", "application/json", 3)
        writer.write_zenoh(KEYS.state, synthetic_sample(1, 0, 0.001, 0), state.BINARY_ENCODING, 4)
    assert writer.undecodable == 3
    with open(path, "rb") as fh:
        rows = [(c.topic, s.name if s else None, json.loads(m.data)) for s, c, m in make_reader(fh).iter_messages()]
    raw = [(topic, body) for topic, name, body in rows if name == "hil.Raw"]
    assert [topic for topic, _ in raw] == [KEYS.state, KEYS.events, KEYS.stats]
    assert base64.b64decode(raw[0][1]["payload"]) == b"\x01\x02\x03" and "3 bytes" in raw[0][1]["reason"]
    assert [name for topic, name, _ in rows if topic == KEYS.state] == ["hil.Raw", "hil.State"]


def test_chunks_stay_under_64_kib_and_are_zstd(tmp_path):
    path = tmp_path / "c.mcap"
    with RecordingWriter(path) as writer:
        for k in range(3000):
            writer.write_zenoh(KEYS.state, synthetic_sample(1, k, 0.001, k), state.BINARY_ENCODING, k)
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    sizes = [c.uncompressed_size for c in summary.chunk_indexes]
    assert len(sizes) > 10 and max(sizes) <= 64 * 1024 and max(sizes) > CHUNK_SIZE
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert summary.statistics is not None and summary.statistics.message_count == 3000


def test_a_flush_puts_everything_received_on_disk_before_the_file_is_closed(tmp_path):
    path = tmp_path / "f.mcap"
    writer = RecordingWriter(path, flush_interval_s=0.0)
    try:
        for k in range(10):
            writer.write_zenoh(KEYS.state, synthetic_sample(1, k, 0.001, k), state.BINARY_ENCODING, k)
        assert writer.maybe_flush(time.monotonic_ns())
        assert not writer.maybe_flush(time.monotonic_ns())  # nothing new: no empty chunk
        # another process (a copy of the file as it is now) reads all ten, unfinished
        with open(path, "rb") as fh:
            found = 0
            try:
                for record in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                    found += isinstance(record, Message)
            except Exception:  # noqa: BLE001 - the file is not finished: it ends here
                pass
        assert found == 10
        recording = read_recording(path)
        assert len(recording.state) == 10 and recording.truncated
    finally:
        writer.close()
    assert read_recording(path).closed


def test_an_output_path_that_cannot_be_created_is_one_error_naming_it(tmp_path):
    with pytest.raises(RecordingWriteError, match="cannot create .*nodir"):
        RecordingWriter(tmp_path / "nodir" / "x.mcap")


def _write_one(writer: RecordingWriter, cycle: int) -> None:
    writer.write_zenoh(KEYS.state, synthetic_sample(1, cycle, 0.001, cycle), state.BINARY_ENCODING, cycle)


def test_an_existing_file_is_refused_and_left_as_it_was(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"an earlier run")
    with pytest.raises(RecordingExistsError, match=f"{path} exists"):
        RecordingWriter(path)
    assert path.read_bytes() == b"an earlier run"


def test_overwrite_replaces_a_file_and_a_reader_of_the_old_one_keeps_it(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"an earlier run")
    with open(path, "rb") as old:
        with RecordingWriter(path, overwrite=True) as writer:
            _write_one(writer, 7)
        assert old.read() == b"an earlier run"  # unlinked, not truncated under the reader
    (run,) = read_recording(path).runs
    assert list(run.state.trajectory["cycle"]) == [7]


def test_two_writers_never_share_a_file_even_with_overwrite(tmp_path):
    """The first writer holds its file (O_EXCL, then an exclusive flock until it is closed):
    a second is refused, with or without overwrite, and the first file reads back intact."""
    path = tmp_path / "x.mcap"
    with RecordingWriter(path) as first:
        _write_one(first, 1)
        with pytest.raises(RecordingExistsError):
            RecordingWriter(path)
        with pytest.raises(RecordingWriteError, match="being written by another process"):
            RecordingWriter(path, overwrite=True)
        _write_one(first, 2)
    (run,) = read_recording(path).runs
    assert list(run.state.trajectory["cycle"]) == [1, 2]
    with RecordingWriter(path, overwrite=True) as second:  # closed: now it may be replaced
        _write_one(second, 3)
    (run,) = read_recording(path).runs
    assert list(run.state.trajectory["cycle"]) == [3]


def test_overwriting_writers_in_threads_leave_one_whole_file(tmp_path):
    """Eight writers asked to replace the same file at once: each either writes a file of its
    own or is refused, never two into one; what is left reads back whole."""
    path = tmp_path / "x.mcap"
    path.write_bytes(b"an earlier run")
    barrier = threading.Barrier(8)
    outcomes: list[str] = []

    def write(n: int) -> None:
        barrier.wait()
        try:
            with RecordingWriter(path, overwrite=True) as writer:
                for k in range(200):
                    _write_one(writer, n * 1000 + k)
            outcomes.append("written")
        except RecordingWriteError:
            outcomes.append("refused")

    threads = [threading.Thread(target=write, args=(n,)) for n in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30)
    assert len(outcomes) == 8 and "written" in outcomes
    recording = read_recording(path)
    assert recording.closed and not recording.truncated
    (run,) = recording.runs
    cycles = list(run.state.trajectory["cycle"])
    assert len(cycles) == 200 and cycles == list(range(cycles[0], cycles[0] + 200))  # one writer's, whole


def test_metadata_values_are_json_text():
    assert metadata_values({"s": "pd", "f": 0.5, "l": [1, 2], "d": {"kp": math.inf}, "n": None}) == {
        "s": '"pd"',
        "f": "0.5",
        "l": "[1,2]",
        "d": '{"kp":null}',
        "n": "null",
    }


@pytest.mark.parametrize(
    ("cycles", "phases", "expected"),
    [
        (
            [0, 1, 2, 3],
            [0, 0, 0, 1],
            dict(samples=4, gaps=0, missing=0, out_of_order=0, trajectory_samples=3, hold_samples=1),
        ),
        ([0, 1, 5, 6, 9], [0] * 5, dict(samples=5, gaps=2, missing=5, out_of_order=0, last_cycle=9)),
        ([0, 2, 1, 3], [0] * 4, dict(samples=4, gaps=1, missing=1, out_of_order=1)),
        ([0, 1, 1, 2], [0] * 4, dict(samples=4, gaps=0, missing=0, out_of_order=1)),
        ([40, 41, 42], [0] * 3, dict(first_cycle=40, gaps=0, missing=0, expected=43, started_late=True)),
    ],
)
def test_continuity_counts_gaps_missing_cycles_and_repeats(cycles, phases, expected):
    continuity = Continuity()
    for cycle, phase in zip(cycles, phases):
        continuity.add(1, cycle, phase)
    summary = continuity.summary()[0]
    assert {key: summary[key] for key in expected} == expected


def test_continuity_is_per_run():
    continuity = Continuity()
    for run in (1, 2):
        for cycle in range(3):
            continuity.add(run, cycle, 0)
    assert continuity.samples == 6 and continuity.gaps == 0 and [r["run"] for r in continuity.summary()] == [1, 2]


# -- the recorder in this process ------------------------------------------------------------


def _wait(condition, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return False


def test_recorder_records_zenoh_and_can_keeps_config_and_is_alive(tmp_path, zenoh_endpoint, hub_session):
    """Recorder.run on a thread: config answered by a queryable, liveliness token visible,
    a CAN frame sent on a virtual bus recorded with its data, state continuous."""
    hub: zenoh.Session = hub_session  # type: ignore[assignment]
    keys = RigKeys("rigc")
    answer = {
        "rig": {"name": "rigc", "period_s": 0.001},
        "robot": "scara",
        "controller": "pd",
        "gains": {"kp": [1.0, 2.0]},
        "trajectory": "circle",
    }

    def on_query(query: zenoh.Query) -> None:
        query.reply(keys.config, json.dumps(answer))

    queryable = hub.declare_queryable(keys.config, on_query)
    channel = f"hil-rec-{id(tmp_path)}"
    path = tmp_path / "rec.mcap"
    options = RecorderOptions(path=path, rig="rigc", can_spec=f"virtual:{channel}", command_line=("hil", "record"))
    recorder = Recorder(options, default_config(zenoh_endpoint, CONNECT))
    ready = threading.Event()
    out: dict[str, object] = {}
    thread = threading.Thread(target=lambda: out.update(recorder.run(on_ready=ready.set)), daemon=True)
    sender = can.Bus(interface="virtual", channel=channel)
    try:
        thread.start()
        assert ready.wait(10.0)
        pub = hub.declare_publisher(keys.state, encoding=zenoh.Encoding(state.BINARY_ENCODING))
        assert _wait(lambda: pub.matching_status.matching)
        assert _wait(
            lambda: (
                [str(r.ok.key_expr) for r in hub.liveliness().get(keys.alive_token("*"), timeout=1.0) if r.ok]
                == [keys.alive_token("recorder")]
            )
        )
        for k in range(200):
            pub.put(synthetic_sample(1, k, 0.001, k))
        sender.send(can.Message(arbitration_id=0x181, data=bytes([1, 2, 3, 4]), is_extended_id=False))
        time.sleep(0.3)  # delivery; whatever is still queued is drained before the file is closed
    finally:
        recorder.request_stop("test")
        thread.join(10.0)
        sender.shutdown()
        queryable.undeclare()
    assert not thread.is_alive()
    assert out["state_samples"] == 200 and out["state_gaps"] == 0 and out["config"] == "present"
    assert out["can"] == {"channel": f"virtual:{channel}", "topic": f"can/{channel}", "frames": 1, "dropped": 0}
    recording = read_recording(path)
    assert recording.closed and recording.config is not None
    assert recording.config["gains"] == {"kp": [1.0, 2.0]} and recording.config["robot"] == "scara"
    assert recording.metadata["rig"] == {"name": "rigc", "period_s": 0.001}
    assert recording.metadata["recording"]["command"] == ["hil", "record"]
    assert recording.metadata["recording-end"]["state_samples"] == 200
    assert recording.state["cycle"].tolist() == list(range(200))
    with open(path, "rb") as fh:
        frames = [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=[f"can/{channel}"])]
    assert len(frames) == 1 and frames[0]["id"] == 0x181 and base64.b64decode(frames[0]["data"]) == b"\x01\x02\x03\x04"
    assert frames[0]["dlc"] == 4 and frames[0]["extended"] is False and frames[0]["is_error"] is False


def test_packed_chunk_indexes_give_the_same_file_byte_for_byte(tmp_path, monkeypatch):
    """The chunk indexes kept as encoded records (flat memory) make exactly the summary the
    mcap writer's own list of ChunkIndex objects makes."""
    import hil.recording.writer as writer_module

    def record(path: Path) -> RecordingWriter:
        with RecordingWriter(path) as writer:
            for k in range(2000):
                writer.write_zenoh(KEYS.state, synthetic_sample(1, k, 0.001, k), state.BINARY_ENCODING, k)
                if k % 700 == 0:
                    writer.write_zenoh(KEYS.stats, stats_message(700, k), messages.JSON_ENCODING, k)
        return writer

    packed = record(tmp_path / "packed.mcap")
    monkeypatch.setattr(writer_module, "_pack_chunk_indexes", lambda mcap_writer: False)
    plain = record(tmp_path / "plain.mcap")
    assert packed.packed_chunk_indexes and not plain.packed_chunk_indexes
    assert (tmp_path / "packed.mcap").read_bytes() == (tmp_path / "plain.mcap").read_bytes()
    with open(tmp_path / "packed.mcap", "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and len(summary.chunk_indexes) > 10
        assert sum(1 for _ in reader.iter_messages(topics=[KEYS.state])) == 2000
