"""The flight log: one MCAP file per run, written and read here only.

Layout of ``log.mcap``:

- one channel per key expression (topic = the key, e.g. ``scaffold/lab/mocap/h1``),
  message encoding ``json``, schema ``scaffold.<Type>`` (``jsonschema``);
- ``log_time`` = the recorder's receive time, ``publish_time`` = the message's
  own time (``t``, or ``made_at`` for a Plan) where it has one, else the receive
  time; ``sequence`` = the message's ``seq`` where it has one;
- liveliness changes on the token's key (``scaffold/<fleet>/alive/robot/<id>``,
  schema ``scaffold.Liveliness``);
- the recorder's running totals, rejected-message counts among them, on
  ``recorder/stats`` (schema ``scaffold.RecorderStats``), about once a second
  and once more at the end;
- the fleet file as an attachment ``fleet.toml`` and a ``scaffold.run``
  metadata record;
- beside these, Foxglove's standard schemas (``foxglove.SceneUpdate`` on ``/scene``,
  ``foxglove.FrameTransforms`` on ``/tf``, ``foxglove.Log`` on ``/planner``), protobuf-encoded by
  foxglove-sdk, so that Foxglove opens the log in 3D (record/foxglove_log.py writes them).

Chunks are zstd-compressed and closed at least every ``flush_period_s``
(the recorder's choice), so a recorder killed with SIGKILL loses at most the
last chunk: :func:`read_log` reads a file without footer or summary as far as
its last complete record and says that it was truncated.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Callable, Iterable, Iterator, Protocol

import foxglove
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from scaffold_agents.errors import UserError
from scaffold_agents.record import schemas
from scaffold_agents.runtime import keys, wire

LOG_NAME = "log.mcap"
STATS_TOPIC = "recorder/stats"
LIVELINESS_SCHEMA_NAME = schemas.SCHEMA_PREFIX + "Liveliness"
STATS_SCHEMA_NAME = schemas.SCHEMA_PREFIX + "RecorderStats"
FOXGLOVE_SCHEMA_PREFIX = "foxglove."
PROFILE = ""  # no MCAP profile: JSON channels, and protobuf ones in Foxglove's schemas
LIBRARY = "scaffold-agents recorder"


class FoxgloveMessage(Protocol):
    """A foxglove-sdk message (foxglove.messages.*): it knows its schema and encodes itself."""

    @staticmethod
    def get_schema() -> "foxglove.Schema": ...

    def encode(self) -> bytes: ...


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


class LogWriter:
    """Writes one run's MCAP file. Not thread-safe: one thread writes.

    ``flush()`` closes the current chunk and pushes it to the OS, so everything
    written so far survives the process being killed.
    """

    def __init__(self, path: str | Path, *, chunk_size: int = 1 << 20,
                 compression: CompressionType = CompressionType.ZSTD) -> None:
        self.path = Path(path)
        self._file: IO[bytes] = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self.messages_written = 0
        self._closed = False

    @property
    def channel_count(self) -> int:
        return len(self._channel_ids)

    def _schema(self, name: str, encoding: str, data: Callable[[], bytes]) -> int:
        schema_id = self._schema_ids.get(name)
        if schema_id is None:
            schema_id = self._writer.register_schema(name=name, encoding=encoding, data=data())
            self._schema_ids[name] = schema_id
        return schema_id

    def _channel(self, topic: str, schema_name: str, schema: dict) -> int:
        """A JSON channel in one of the fleet's JSON schemas."""
        return self._registered(topic, "json", lambda: self._schema(schema_name, "jsonschema",
                                                                     lambda: schemas.plain_json(schema)))

    def _registered(self, topic: str, message_encoding: str, schema_id: Callable[[], int]) -> int:
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            channel_id = self._writer.register_channel(topic=topic, message_encoding=message_encoding,
                                                       schema_id=schema_id())
            self._channel_ids[topic] = channel_id
        return channel_id

    def write_message(self, key: str, message: wire.Message, received_at: float) -> None:
        """Log one valid wire message received on ``key`` at ``received_at`` (Unix s)."""
        cls = type(message)
        channel_id = self._channel(key, schemas.schema_name(cls), schemas.message_schema(cls))
        own_time = schemas.publish_time(message)
        self._writer.add_message(
            channel_id=channel_id,
            log_time=_ns(received_at),
            publish_time=_ns(own_time if own_time is not None else received_at),
            data=schemas.message_json(message),
            sequence=schemas.sequence(message),
        )
        self.messages_written += 1

    def write_foxglove(self, topic: str, message: FoxgloveMessage, t: float) -> None:
        """Log one foxglove-sdk message (its own protobuf schema and encoding) on ``topic`` at ``t`` (Unix s)."""
        schema = message.get_schema()
        channel_id = self._registered(topic, schema.encoding,
                                      lambda: self._schema(schema.name, schema.encoding, lambda: bytes(schema.data)))
        self._writer.add_message(channel_id=channel_id, log_time=_ns(t), publish_time=_ns(t), data=message.encode())

    def write_liveliness(self, key: str, alive: bool, received_at: float) -> None:
        robot_id = keys.parse(key).name
        channel_id = self._channel(key, LIVELINESS_SCHEMA_NAME, schemas.LIVELINESS_SCHEMA)
        body = {"t": received_at, "key": key, "robot_id": robot_id, "alive": alive}
        self._writer.add_message(channel_id=channel_id, log_time=_ns(received_at),
                                 publish_time=_ns(received_at), data=schemas.plain_json(body))

    def write_stats(self, t: float, *, received: int, written: int, dropped: int,
                    rejected: dict[str, int], cpu_s: float) -> None:
        channel_id = self._channel(STATS_TOPIC, STATS_SCHEMA_NAME, schemas.RECORDER_STATS_SCHEMA)
        body = {"t": t, "received": received, "written": written, "dropped": dropped,
                "rejected": dict(rejected), "cpu_s": cpu_s}
        self._writer.add_message(channel_id=channel_id, log_time=_ns(t), publish_time=_ns(t),
                                 data=schemas.plain_json(body))

    def attach(self, name: str, data: bytes, t: float, media_type: str = "application/toml") -> None:
        self._writer.add_attachment(create_time=_ns(t), log_time=_ns(t), name=name,
                                    media_type=media_type, data=data)

    def metadata(self, name: str, values: dict[str, object]) -> None:
        self._writer.add_metadata(name, {k: str(v) for k, v in values.items()})

    def flush(self, sync: bool = False) -> None:
        """Close the open chunk and hand it to the OS (``sync``: and to the disk)."""
        self._writer.flush()
        if sync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        """Write the summary and footer; the file is then a complete, indexed MCAP."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class LogRecord:
    topic: str
    schema_name: str
    log_time: float  # receive time, Unix s
    publish_time: float  # the message's own time, Unix s
    sequence: int
    data: bytes  # the JSON body


@dataclass
class LogContents:
    """What :func:`read_log` found besides messages."""

    truncated: bool = False
    problem: str = ""
    attachments: dict[str, bytes] | None = None
    metadata: dict[str, dict[str, str]] | None = None


def read_log(path: str | Path, topics: Iterable[str] | None = None,
             contents: LogContents | None = None) -> Iterator[LogRecord]:
    """Every message record of the log in file order (receive order), optionally only ``topics``.

    Tolerates a file cut short (a killed recorder): reading stops at the last
    complete record and ``contents.truncated`` is set. Attachments and metadata
    are collected into ``contents`` when given.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    contents = contents if contents is not None else LogContents()
    contents.attachments = {}
    contents.metadata = {}
    schema_names: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise UserError(f"cannot open the log {path}: {exc}") from None
    with stream:
        reader = StreamReader(stream, record_size_limit=1 << 30)
        records = reader.records
        saw_footer = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except (McapError, EOFError, ValueError, OSError) as exc:
                contents.truncated, contents.problem = True, f"{type(exc).__name__}: {exc}"
                break
            except Exception as exc:  # zstd/struct errors on a half-written chunk
                contents.truncated, contents.problem = True, f"{type(exc).__name__}: {exc}"
                break
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    continue
                topic, schema_name = channel
                if wanted is not None and topic not in wanted:
                    continue
                yield LogRecord(topic, schema_name, record.log_time * 1e-9, record.publish_time * 1e-9,
                                record.sequence, record.data)
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schema_names.get(record.schema_id, ""))
            elif isinstance(record, Schema):
                schema_names[record.id] = record.name
            elif isinstance(record, Attachment):
                contents.attachments[record.name] = record.data
            elif isinstance(record, Metadata):
                contents.metadata[record.name] = dict(record.metadata)
            elif type(record).__name__ == "Footer":
                saw_footer = True
        if not saw_footer and not contents.truncated:
            contents.truncated, contents.problem = True, "no footer (the recorder did not finish the file)"


def topics_in(path: str | Path) -> dict[str, str]:
    """Topic -> schema name of every channel in the log (reads the whole file)."""
    found: dict[str, str] = {}
    for record in read_log(path):
        found.setdefault(record.topic, record.schema_name)
    return found

