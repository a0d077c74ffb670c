"""Writing a recording: (key, log time, msgpack payload) in, an MCAP file with JSON out.

No Zenoh here, so tests (and any other source of messages) can write recordings. Each key
expression is one channel whose topic is the key; its schema is the JSON Schema of the
message type named by the key's last chunk (``pose``, ``mission``, ...). A payload is
decoded with that msgspec type, exactly as a receiver on the wire would (``EdgeDecoder``),
and re-encoded as JSON, so every message is what its type says. A payload that does not
decode is counted and skipped, like a malformed message anywhere else. Liveliness tokens
get a channel of their own per key with the schema ``Liveliness`` ({"kind": "put"}).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from typing import IO, Any

import msgspec
from mcap.writer import CompressionType, Writer

from sim.recording.schemas import (
    LIVELINESS_SCHEMA,
    LIVELINESS_SCHEMA_NAME,
    message_schema,
    message_type_of,
    schema_bytes,
)
from swarm_agent import __version__
from swarm_agent.protocol import Belief, DropCounter, EdgeDecoder, Message

log = logging.getLogger("recording")

PROFILE = ""  # no well-known MCAP profile fits (those are ROS's)
LIBRARY = f"swarm-search {__version__}"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
METADATA_NAME = "swarm-search"
LIVELINESS_KINDS = ("put", "delete")


@dataclass
class _Channel:
    id: int
    sequence: int = 0


class RecordingWriter:
    """Writes one MCAP file; not thread-safe (one writer thread calls it)."""

    def __init__(
        self,
        stream: IO[bytes],
        *,
        drops: DropCounter | None = None,
        metadata: dict[str, str] | None = None,
        compression: CompressionType = CompressionType.ZSTD,
    ) -> None:
        self.drops = drops or DropCounter(log)
        self._writer = Writer(stream, compression=compression)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        if metadata:
            self._writer.add_metadata(METADATA_NAME, dict(metadata))
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._decoders: dict[type[Message], EdgeDecoder[Any]] = {}
        self._json = msgspec.json.Encoder()
        self.counts: Counter[str] = Counter()
        self.finished = False

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    @property
    def channels(self) -> int:
        return len(self._channels)

    def _schema_id(self, name: str, schema: dict[str, Any]) -> int:
        schema_id = self._schemas.get(name)
        if schema_id is None:
            schema_id = self._writer.register_schema(name, SCHEMA_ENCODING, schema_bytes(schema))
            self._schemas[name] = schema_id
        return schema_id

    def _channel(self, key: str, schema_name: str, schema: dict[str, Any]) -> _Channel:
        channel = self._channels.get(key)
        if channel is None:
            schema_id = self._schema_id(schema_name, schema)
            channel_id = self._writer.register_channel(key, MESSAGE_ENCODING, schema_id)
            channel = self._channels[key] = _Channel(channel_id)
        return channel

    def _add(self, channel: _Channel, key: str, log_time_ns: int, data: bytes) -> None:
        self._writer.add_message(
            channel.id, log_time=log_time_ns, data=data, publish_time=log_time_ns,
            sequence=channel.sequence,
        )  # fmt: skip
        channel.sequence += 1
        self.counts[key] += 1

    def write(self, key: str, log_time_ns: int, payload: bytes) -> bool:
        """Convert one msgpack payload to JSON and write it; False if it was skipped."""
        message_type = message_type_of(key)
        if message_type is None:
            self.drops.drop(key, "no message type for this key")
            return False
        decoder = self._decoders.get(message_type)
        if decoder is None:
            decoder = self._decoders[message_type] = EdgeDecoder(message_type, self.drops)
        message = decoder.decode(key, payload)
        if message is None:
            return False
        if not _json_safe(message):
            self.drops.drop(key, "Belief: a NaN or infinite grid value has no JSON form")
            return False
        channel = self._channel(key, message_type.__name__, message_schema(message_type))
        self._add(channel, key, log_time_ns, self._json.encode(message))
        return True

    def write_liveliness(self, key: str, log_time_ns: int, kind: str) -> None:
        """A liveliness token on ``key`` appeared (``put``) or vanished (``delete``)."""
        if kind not in LIVELINESS_KINDS:
            raise ValueError(f"liveliness kind must be put or delete, not {kind!r}")
        channel = self._channel(key, LIVELINESS_SCHEMA_NAME, LIVELINESS_SCHEMA)
        self._add(channel, key, log_time_ns, self._json.encode({"kind": kind}))

    def finish(self) -> None:
        """Write the summary and indexes; the file is complete (and readable) after this."""
        if not self.finished:
            self._writer.finish()
            self.finished = True


def _json_safe(message: Message) -> bool:
    """False for a belief whose grid holds NaN or an infinity, which the edge lets through:
    JSON would write null, against the schema, and the file would no longer read back."""
    if isinstance(message, Belief):
        return all(math.isfinite(v) for v in (*message.mean_db, *message.std_db))
    return True
