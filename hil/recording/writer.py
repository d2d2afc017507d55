"""The MCAP file of a recording: channels, schemas, metadata and what each Zenoh sample becomes.

One channel per key expression, registered on first sight, with the key expression as its
topic and JSON messages (Foxglove plots them as they are):

===================  ==============  =========================================================
topic                schema          message
===================  ==============  =========================================================
``hil/<rig>/state``  ``hil.State``   the binary sample decoded and written in its JSON form
``hil/<rig>/events`` ``foxglove.Log`` the event as published (foxglove.Log + kind + data)
``hil/<rig>/status`` ``hil.Status``  as published
``hil/<rig>/stats``  ``hil.Stats``   as published
``can/<channel>``    ``hil.CanFrame`` one frame: timestamp, id, dlc, data (base64), flags
anything else        ``hil.Json``    as published, when it is a JSON object
===================  ==============  =========================================================

A payload that cannot be read as its key's message goes, with the reason, to a second channel
of the same topic with the ``hil.Raw`` schema (base64 payload), so nothing received is lost
and the typed channel stays valid.

Times: ``log_time`` is when the recorder received the message (its CLOCK_MONOTONIC [ns]);
``publish_time`` is the publisher's stamp when the message has one (``stamp_ns`` of state,
status and stats, an event's ``timestamp``; the controller host's CLOCK_MONOTONIC), else the
receive time. A state message's ``sequence`` is its cycle index (modulo 2³², MCAP's width).

Chunks are closed at :data:`CHUNK_SIZE` bytes of uncompressed data (so they stay under
64 KiB: the threshold is exceeded by at most one message) and at least every
:data:`FLUSH_INTERVAL_S`, then written and flushed to the file: a recorder that is killed
loses at most about one chunk, and the file reads back up to its last complete chunk
(:mod:`hil.recording.reader`).

Metadata values must be strings in MCAP; every value is stored as JSON text
(:func:`metadata_values`), so ``"pd"`` is stored as ``"\\"pd\\""`` and ``0.001`` as ``"0.001"``.

One writer per file: the file is created with ``O_EXCL`` (an existing one is refused unless
the caller asks to replace it) and held under an exclusive advisory lock (``flock``) until it
is closed, so a second writer, even one asked to replace it, is refused while the first
writes (:func:`open_exclusive`).

No Zenoh here: samples arrive as (key, payload, encoding, receive time).
"""

from __future__ import annotations

import base64
import json
import math
import os
import time
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Iterator, Mapping

from mcap.data_stream import RecordBuilder
from mcap.records import ChunkIndex
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from hil import __version__
from hil.recording.continuity import Continuity
from hil.telemetry import messages, state

#: Uncompressed bytes after which a chunk is closed (64 KiB less room for the last message).
CHUNK_SIZE = 60 * 1024
#: The longest a received message waits in memory before it is in the file [s].
FLUSH_INTERVAL_S = 1.0
#: The MCAP header's ``library``.
LIBRARY = f"hil-record {__version__}"

#: JSON schema of one CAN frame on ``can/<channel>``.
CAN_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "hil.CanFrame",
    "type": "object",
    "properties": {
        "timestamp": {"type": "number", "description": "python-can's receive timestamp [s]"},
        "id": {"type": "integer", "minimum": 0, "description": "arbitration id"},
        "extended": {"type": "boolean", "description": "29-bit id"},
        "dlc": {"type": "integer", "minimum": 0},
        "data": {"type": "string", "contentEncoding": "base64"},
        "is_error": {"type": "boolean"},
        "is_remote": {"type": "boolean"},
        "is_rx": {"type": "boolean", "description": "received (true) or sent by this host"},
    },
    "required": ["timestamp", "id", "extended", "dlc", "data", "is_error", "is_remote", "is_rx"],
}

#: JSON schema of a payload that could not be read as its key's message.
RAW_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "hil.Raw",
    "type": "object",
    "properties": {
        "encoding": {"type": "string", "description": "the Zenoh encoding it came with"},
        "reason": {"type": "string", "description": "why it is not in the typed channel"},
        "payload": {"type": "string", "contentEncoding": "base64"},
    },
    "required": ["encoding", "reason", "payload"],
}

#: Any other JSON object.
GENERIC_SCHEMA: dict[str, Any] = {"title": "hil.Json", "type": "object"}

RAW = "hil.Raw"


class PackedChunkIndexes:
    """The MCAP writer's list of chunk indexes, kept as their encoded records.

    ``mcap.writer.Writer`` keeps one ``ChunkIndex`` object per chunk until ``finish()`` writes
    them into the summary: about 0.9 kB of Python objects per chunk, i.e. ~20 MB an hour at
    1 kHz, the only thing in a recorder that grows with the recording. The writer only
    appends to that list and, at the end, iterates it calling ``write(builder)`` on each
    item; this class encodes each index on ``append`` (~80 B) and replays the bytes at the
    end, so the summary is byte for byte the same.
    """

    def __init__(self) -> None:
        self._records = bytearray()
        self._count = 0

    def append(self, index: ChunkIndex) -> None:
        """Encode one chunk index now."""
        builder = RecordBuilder()
        index.write(builder)
        self._records += builder.end()  # type: ignore[no-untyped-call]  # mcap 1.6 leaves it unannotated
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator["PackedChunkIndexes"]:
        yield self  # one item whose write() puts every record

    def write(self, builder: RecordBuilder) -> None:
        """Append every encoded chunk index record to ``builder``."""
        builder.write(bytes(self._records))


def _pack_chunk_indexes(writer: Writer) -> bool:
    """Replace ``writer``'s list of chunk indexes by a :class:`PackedChunkIndexes`; False
    (and nothing changed) if this mcap version keeps them some other way."""
    name = "_Writer__chunk_indices"  # mcap 1.x: Writer.__chunk_indices
    current = getattr(writer, name, None)
    if not isinstance(current, list) or current:
        return False
    setattr(writer, name, PackedChunkIndexes())
    return True


class RecordingWriteError(RuntimeError):
    """The recording file cannot be created or written; names the file."""


class RecordingExistsError(RecordingWriteError):
    """The recording file exists and replacing it was not asked for."""


def _try_lock(file: IO[bytes]) -> bool:
    """An exclusive advisory lock on ``file`` without waiting; False when another holds one
    (True where the OS has no ``flock``: then ``O_EXCL`` alone keeps writers apart)."""
    try:
        import fcntl
    except ImportError:  # not a POSIX system
        return True
    try:
        fcntl.flock(file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def _names(path: Path, file: IO[bytes]) -> bool:
    """Whether ``path`` still names the file open as ``file``."""
    try:
        return os.path.samestat(os.stat(path), os.fstat(file.fileno()))
    except FileNotFoundError:
        return False


def _unlink_unless_held(path: Path) -> None:
    """Remove ``path`` unless a writer holds it; a reader of the old file keeps it.

    Raises
    ------
    RecordingWriteError
        When another writer holds it.
    """
    try:
        old = open(path, "rb")
    except FileNotFoundError:
        return  # gone meanwhile
    with old:  # the lock is held until the old file is unlinked, then released with it
        if not _try_lock(old):
            raise RecordingWriteError(f"{path} is being written by another process: not replaced")
        if _names(path, old):  # (else it was replaced meanwhile: look again)
            os.unlink(path)


def open_exclusive(path: Path, overwrite: bool = False) -> IO[bytes]:
    """``path`` created for writing by this process alone, and locked until it is closed.

    Parameters
    ----------
    path
        The file to create.
    overwrite
        Replace an existing file (unlinked first, so a reader of it keeps the old one) unless
        another writer holds it.

    Raises
    ------
    RecordingExistsError
        When ``path`` exists and ``overwrite`` is false.
    RecordingWriteError
        When another writer holds ``path``, or it cannot be created (names the file and why).
    """
    for _ in range(5):  # each turn loses only to another writer that changed the file meanwhile
        try:
            file = open(path, "xb")
        except FileExistsError:
            if not overwrite:
                raise RecordingExistsError(f"{path} exists") from None
            _unlink_unless_held(path)
            continue
        except OSError as error:
            raise RecordingWriteError(f"cannot create {path}: {error.strerror or error}") from None
        if _try_lock(file) and _names(path, file):
            return file
        file.close()  # another writer replaced it between its creation and its lock
        break
    raise RecordingWriteError(f"{path} is being written by another process")


def schema_for(topic: str) -> tuple[str, dict[str, Any]]:
    """The schema name and JSON schema of a topic's messages."""
    if topic.startswith("can/"):
        return "hil.CanFrame", CAN_SCHEMA
    leaf = topic.rsplit("/", 1)[-1]
    if topic.startswith("hil/"):
        if leaf == "state":
            return "hil.State", state.json_schema()
        if leaf == "events":
            return "foxglove.Log", messages.EVENT_SCHEMA
        if leaf == "status":
            return "hil.Status", messages.STATUS_SCHEMA
        if leaf == "stats":
            return "hil.Stats", messages.STATS_SCHEMA
    return "hil.Json", GENERIC_SCHEMA


def metadata_values(values: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata (string → string) from any JSON-ready mapping: every value as JSON text."""
    return {str(key): json.dumps(_finite(value), separators=(",", ":")) for key, value in values.items()}


def _finite(value: Any) -> Any:
    """``value`` with NaN and ±inf replaced by None (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _event_stamp_ns(event: Mapping[str, Any]) -> int | None:
    stamp = event.get("timestamp")
    if isinstance(stamp, dict):
        sec, nsec = stamp.get("sec"), stamp.get("nsec")
        if isinstance(sec, int) and isinstance(nsec, int):
            return sec * 1_000_000_000 + nsec
    return None


class RecordingWriter:
    """An MCAP recording being written.

    Parameters
    ----------
    path
        The file to create (:func:`open_exclusive`).
    overwrite
        Replace an existing file (never one another writer holds).
    library
        The MCAP header's ``library`` string.
    chunk_size
        Uncompressed bytes after which a chunk is closed.
    flush_interval_s
        :meth:`maybe_flush` closes the open chunk when it is older than this [s].
    compression
        Chunk compression (zstd by default).

    Raises
    ------
    RecordingExistsError
        When the file exists and ``overwrite`` is false.
    RecordingWriteError
        When the file cannot be created, or another writer holds it.

    Attributes
    ----------
    counts
        Messages written per topic.
    continuity
        Cycle continuity of the state samples, per run.
    run_starts, run_ends
        Run numbers of the ``run-start`` and ``run-end`` events seen, in order.
    undecodable
        Payloads written to a ``hil.Raw`` channel instead of their typed one.
    """

    def __init__(
        self,
        path: str | Path,
        library: str = LIBRARY,
        chunk_size: int = CHUNK_SIZE,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        compression: CompressionType = CompressionType.ZSTD,
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        self._file: IO[bytes] = open_exclusive(self.path, overwrite)
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=compression)
        self.packed_chunk_indexes = _pack_chunk_indexes(self._mcap)
        self._mcap.start(profile="", library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence: dict[int, int] = {}
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        self._last_flush_ns = time.monotonic_ns()
        self._pending = False
        self._closed = False
        self.counts: dict[str, int] = {}
        self.continuity = Continuity()
        self.run_starts: list[int] = []
        self.run_ends: list[int] = []
        self.undecodable = 0

    # -- channels ------------------------------------------------------------------------

    def _schema_id(self, name: str, schema: dict[str, Any]) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            data = json.dumps(schema, separators=(",", ":")).encode()
            sid = self._schemas[name] = self._mcap.register_schema(name, SchemaEncoding.JSONSchema, data)
        return sid

    def channel(self, topic: str, schema_name: str | None = None, metadata: Mapping[str, str] | None = None) -> int:
        """The id of the channel of ``topic`` (with ``schema_name``, default the topic's own),
        registered now if it is new."""
        if schema_name == RAW:
            name, schema = RAW, RAW_SCHEMA
        else:
            name, schema = schema_for(topic)
        cid = self._channels.get((topic, name))
        if cid is None:
            sid = self._schema_id(name, schema)
            meta = {"key_expr": topic} if not topic.startswith("can/") else {}
            meta.update(metadata or {})
            cid = self._channels[(topic, name)] = self._mcap.register_channel(
                topic, MessageEncoding.JSON, sid, dict(meta)
            )
        return cid

    # -- messages ------------------------------------------------------------------------

    def _add(
        self, cid: int, topic: str, data: bytes, log_ns: int, publish_ns: int | None, sequence: int | None = None
    ) -> None:
        if sequence is None:
            sequence = self._sequence.get(cid, 0)
            self._sequence[cid] = sequence + 1
        publish = log_ns if publish_ns is None else max(publish_ns, 0)
        self._mcap.add_message(
            cid, log_time=max(log_ns, 0), data=data, publish_time=publish, sequence=sequence & 0xFFFFFFFF
        )
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._pending = True

    def write_raw(self, topic: str, payload: bytes, encoding: str, reason: str, receive_ns: int) -> None:
        """A payload that is not its topic's message, with the reason, on the topic's
        ``hil.Raw`` channel."""
        cid = self.channel(topic, RAW)
        body = {"encoding": encoding, "reason": reason, "payload": base64.b64encode(payload).decode()}
        self._add(cid, topic, json.dumps(body).encode(), receive_ns, None)
        self.undecodable += 1

    def write_state(self, topic: str, sample: Mapping[str, Any], receive_ns: int) -> None:
        """A decoded state sample (:func:`hil.telemetry.state.decode`), in its JSON form."""
        cid = self.channel(topic)
        data = state.encode_json(dict(sample))
        self._add(cid, topic, data, receive_ns, int(sample["stamp_ns"]), int(sample["cycle"]))
        self.continuity.add(int(sample["run"]), int(sample["cycle"]), int(sample["phase"]))

    def write_json(self, topic: str, payload: bytes, message: Mapping[str, Any], receive_ns: int) -> None:
        """A JSON message (``payload``, already parsed as ``message``) as published."""
        cid = self.channel(topic)
        if topic.endswith("/events"):
            publish_ns = _event_stamp_ns(message)
        else:
            stamp = message.get("stamp_ns")
            publish_ns = stamp if isinstance(stamp, int) and not isinstance(stamp, bool) else None
        self._add(cid, topic, payload, receive_ns, publish_ns)

    def write_zenoh(self, key: str, payload: bytes, encoding: str, receive_ns: int) -> None:
        """One Zenoh sample, as its key's message (see the module's table).

        Parameters
        ----------
        key
            The sample's key expression (the topic).
        payload
            Its bytes.
        encoding
            Its Zenoh encoding string (chooses the state sample's binary or JSON form).
        receive_ns
            When the recorder received it (CLOCK_MONOTONIC) [ns].
        """
        if key.startswith("hil/") and key.endswith("/state"):
            try:
                sample = state.decode_payload(payload, encoding)
            except state.StateDecodeError as error:
                self.write_raw(key, payload, encoding, str(error), receive_ns)
                return
            self.write_state(key, sample, receive_ns)
            return
        try:
            message = json.loads(payload)
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            self.write_raw(key, payload, encoding, f"not JSON: {error}", receive_ns)
            return
        if not isinstance(message, dict):
            self.write_raw(key, payload, encoding, f"not a JSON object but {type(message).__name__}", receive_ns)
            return
        self.write_json(key, payload, message, receive_ns)
        if key.endswith("/events"):
            self._note_event(message)

    def _note_event(self, event: Mapping[str, Any]) -> None:
        kind, data = event.get("kind"), event.get("data")
        if kind not in (messages.EventKind.RUN_START, messages.EventKind.RUN_END) or not isinstance(data, dict):
            return
        run = data.get("run")
        if not isinstance(run, int) or isinstance(run, bool):
            return
        if kind == messages.EventKind.RUN_START:
            self.run_starts.append(run)
            self.add_metadata(f"run-{run}", data)
        else:
            self.run_ends.append(run)

    def write_can(self, topic: str, frame: Mapping[str, Any], receive_ns: int) -> None:
        """One CAN frame as its JSON message (:func:`hil.recording.can_tap.frame_json`)."""
        cid = self.channel(topic)
        self._add(cid, topic, json.dumps(frame, separators=(",", ":")).encode(), receive_ns, None)

    # -- metadata, flushing, closing -----------------------------------------------------

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """A metadata record; every value is stored as JSON text (:func:`metadata_values`)."""
        self._mcap.add_metadata(name, metadata_values(values))
        self._pending = True

    def flush(self) -> None:
        """Close the open chunk (if it has messages) and flush the file."""
        self._mcap.flush()  # type: ignore[no-untyped-call]  # mcap 1.6 leaves it unannotated
        self._file.flush()
        self._pending = False
        self._last_flush_ns = time.monotonic_ns()

    def maybe_flush(self, now_ns: int) -> bool:
        """:meth:`flush` when something is waiting and the last flush is older than the
        flush interval; returns whether it flushed."""
        if self._pending and now_ns - self._last_flush_ns >= self._flush_interval_ns:
            self.flush()
            return True
        return False

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def close(self) -> None:
        """Write the summary and footer and close the file; a second call does nothing."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()  # type: ignore[no-untyped-call]  # mcap 1.6 leaves it unannotated
        finally:
            self._file.close()

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.close()
