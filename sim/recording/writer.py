"""Writing a recording: (key, log time, msgpack payload) in, an MCAP file out.

No Zenoh here, so tests (and any other source of messages) can write recordings. Each key
expression is one raw channel, its topic the key without the namespace (``topic_of``),
its schema the JSON Schema of the message type named by the key's last chunk (``pose``,
``mission``, ...). A payload is decoded with that msgspec type, exactly as a receiver on
the wire would (``EdgeDecoder``), and written as its JSON form (``jsonform``), so every
message is what its type says. A payload that does not decode is counted and skipped,
like a malformed message anywhere else. Liveliness tokens get a channel of their own per
key with the schema ``Liveliness`` ({"kind": "put"}). From the decoded messages
``FoxgloveChannels`` derives the channels in Foxglove's own schemas (protobuf), written
next to the raw ones with the same log time; ``counts`` and ``messages`` are the raw ones.
The namespace goes into the metadata record.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from typing import IO, Any

import msgspec
from mcap.writer import CompressionType, Writer

from sim.recording.foxglove_channels import FoxgloveChannels, FoxgloveMessage, Scene
from sim.recording.jsonform import JsonForm
from sim.recording.schemas import (
    LIVELINESS_SCHEMA,
    LIVELINESS_SCHEMA_NAME,
    message_schema,
    message_type_of,
    schema_bytes,
    topic_of,
)
from swarm_agent import __version__
from swarm_agent.protocol import KEY_ROOT, Belief, DropCounter, EdgeDecoder, Message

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
    topic: str
    sequence: int = 0


class RecordingWriter:
    """Writes one MCAP file of one namespace; not thread-safe (one writer thread calls it).

    ``foxglove=False`` leaves out the Foxglove channels; ``scene`` gives them the arena,
    source and success radius, which no message holds.
    """

    def __init__(
        self,
        stream: IO[bytes],
        *,
        drops: DropCounter | None = None,
        metadata: dict[str, str] | None = None,
        compression: CompressionType = CompressionType.ZSTD,
        scene: Scene | None = None,
        foxglove: bool = True,
    ) -> None:
        self.drops = drops or DropCounter(log)
        self._writer = Writer(stream, compression=compression)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._metadata = dict(metadata or {})
        if self._metadata:
            self._writer.add_metadata(METADATA_NAME, self._metadata)
        self.namespace: str | None = self._metadata.get("namespace")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._decoders: dict[type[Message], EdgeDecoder[Any]] = {}
        self._json = JsonForm()
        self._foxglove = FoxgloveChannels(scene or Scene()) if foxglove else None
        self._foxglove_channels: dict[str, _Channel] = {}
        self.counts: Counter[str] = Counter()  # raw messages per topic
        self.foxglove_counts: Counter[str] = Counter()
        self.finished = False

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    @property
    def channels(self) -> int:
        return len(self._channels)

    @property
    def foxglove_messages(self) -> int:
        return sum(self.foxglove_counts.values())

    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = self._schemas.get(name)
        if schema_id is None:
            schema_id = self._writer.register_schema(name, encoding, data)
            self._schemas[name] = schema_id
        return schema_id

    def _channel(self, key: str, schema_name: str, schema: dict[str, Any]) -> _Channel:
        channel = self._channels.get(key)
        if channel is None:
            schema_id = self._schema_id(schema_name, SCHEMA_ENCODING, schema_bytes(schema))
            channel_id = self._writer.register_channel(topic_of(key), MESSAGE_ENCODING, schema_id)
            channel = self._channels[key] = _Channel(channel_id, topic_of(key))
        return channel

    def _add(self, channel: _Channel, log_time_ns: int, data: bytes) -> None:
        self._writer.add_message(
            channel.id, log_time=log_time_ns, data=data, publish_time=log_time_ns,
            sequence=channel.sequence,
        )  # fmt: skip
        channel.sequence += 1

    def _ours(self, key: str) -> bool:
        """Whether ``key`` is of this recording's namespace (the first one seen, unless the
        metadata names it): topics drop it, so two namespaces would share channels."""
        parts = key.split("/", 2)
        if len(parts) < 3 or parts[0] != KEY_ROOT:
            self.drops.drop(key, "not a key of this protocol")
            return False
        if self.namespace is None:
            self.namespace = parts[1]
        if parts[1] != self.namespace:
            self.drops.drop(key, f"not of namespace {self.namespace}, which this file records")
            return False
        return True

    def write(self, key: str, log_time_ns: int, payload: bytes) -> bool:
        """Convert one msgpack payload to JSON and write it (and the Foxglove messages it
        makes); False if it was skipped."""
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
        if not self._ours(key):
            return False
        channel = self._channel(key, message_type.__name__, message_schema(message_type))
        self._add(channel, log_time_ns, self._json.encode(message))
        self.counts[channel.topic] += 1
        if self._foxglove is not None:
            for derived in self._foxglove.convert(key, log_time_ns, message):
                self._add_foxglove(derived, log_time_ns)
        return True

    def _add_foxglove(self, derived: FoxgloveMessage, log_time_ns: int) -> None:
        topic, schema, data = derived
        channel = self._foxglove_channels.get(topic)
        if channel is None:
            schema_id = self._schema_id(schema.name, schema.encoding, schema.data)
            channel_id = self._writer.register_channel(topic, schema.encoding, schema_id)
            channel = self._foxglove_channels[topic] = _Channel(channel_id, topic)
        self._add(channel, log_time_ns, data)
        self.foxglove_counts[topic] += 1

    def write_liveliness(self, key: str, log_time_ns: int, kind: str) -> None:
        """A liveliness token on ``key`` appeared (``put``) or vanished (``delete``)."""
        if kind not in LIVELINESS_KINDS:
            raise ValueError(f"liveliness kind must be put or delete, not {kind!r}")
        if not self._ours(key):
            return
        channel = self._channel(key, LIVELINESS_SCHEMA_NAME, LIVELINESS_SCHEMA)
        self._add(channel, log_time_ns, msgspec.json.encode({"kind": kind}))
        self.counts[channel.topic] += 1

    def finish(self) -> None:
        """Write the summary and indexes; the file is complete (and readable) after this."""
        if not self.finished:
            if "namespace" not in self._metadata and self.namespace is not None:
                self._writer.add_metadata(METADATA_NAME, {"namespace": self.namespace})
            self._writer.finish()
            self.finished = True


def _json_safe(message: Message) -> bool:
    """False for a belief whose grid holds NaN or an infinity, which the edge lets through:
    JSON would write null, against the schema, and the file would no longer read back."""
    if isinstance(message, Belief):
        return all(math.isfinite(v) for v in (*message.mean_db, *message.std_db))
    return True
