"""A recording's channels on foxglove-sdk channels instead of in a file (no Zenoh here).

``swarm-view`` must serve exactly what a recording holds, so it does not convert messages
itself: ``LiveWriter`` is a ``RecordingWriter`` (the same decoding, JSON form, schemas,
topic names and Foxglove channels), and everything that writer would hand its MCAP writer
(a schema, a channel, a message) goes to ``ChannelSink`` instead, which makes a channel of
a foxglove-sdk ``Context`` for each and logs the messages on it. A server started on that
context (``foxglove.start_server``) serves them; without one the SDK drops them cheaply.

A live client may connect at any time, but some topics are published once or seldom
(``/scene/arena`` once, ``/scene/robots`` per new robot, a belief every few seconds), so
``ChannelSink`` keeps each channel's latest message and ``LatestOnSubscribe`` logs it again
when a client subscribes: a late Foxglove shows the arena, the bodies and the last belief
at once. Every scene update holds every entity of its topic, so that one is complete.
"""

from __future__ import annotations

import io
import logging
import threading

from foxglove import Channel, Context, Schema
from foxglove.websocket import ChannelView, Client, ServerListener
from mcap.writer import CompressionType, Writer

from sim.recording.foxglove_channels import Scene
from sim.recording.writer import RecordingWriter
from swarm_agent.protocol import DropCounter

log = logging.getLogger("view")


class ChannelSink(Writer):
    """The part of ``mcap.writer.Writer`` a ``RecordingWriter`` calls, onto SDK channels.

    A subclass, so ``RecordingWriter`` keeps its types; the file writer underneath is never
    started and gets nothing. Called from the recorder's writer thread; ``resend`` from
    the server's, hence the lock (it also keeps a re-sent message from overtaking a newer
    one on the same channel).
    """

    def __init__(self, context: Context) -> None:
        super().__init__(io.BytesIO(), compression=CompressionType.NONE)
        self._context = context
        self._schemas: list[Schema] = []
        self._channels: dict[int, Channel] = {}
        self._latest: dict[int, tuple[bytes, int]] = {}  # channel id -> (data, log time)
        self._lock = threading.Lock()
        self.messages = 0
        self.resent = 0

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        self._schemas.append(Schema(name=name, encoding=encoding, data=data))
        return len(self._schemas)

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
    ) -> int:
        schema = self._schemas[schema_id - 1]
        channel = Channel(
            topic, schema=schema, message_encoding=message_encoding, context=self._context
        )
        with self._lock:
            self._channels[channel.id()] = channel
        log.debug("channel %d: %s (%s, %s)", channel.id(), topic, schema.name, message_encoding)
        return channel.id()

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        with self._lock:
            self._channels[channel_id].log(data, log_time=log_time)
            self._latest[channel_id] = (data, log_time)
            self.messages += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Nothing: a live view has no file to hold metadata (the namespace is logged)."""

    def finish(self) -> None:
        """Unadvertise every channel (connected clients see the topics go)."""
        with self._lock:
            for channel in self._channels.values():
                channel.close()
            self._channels.clear()
            self._latest.clear()

    def resend(self, channel_id: int) -> bool:
        """Log the channel's latest message again, with its own log time; False if none."""
        with self._lock:
            channel = self._channels.get(channel_id)
            latest = self._latest.get(channel_id)
            if channel is None or latest is None:
                return False
            data, log_time = latest
            channel.log(data, log_time=log_time)
            self.resent += 1
            return True

    @property
    def topics(self) -> dict[int, str]:
        """Channel id -> topic, of every channel made so far."""
        with self._lock:
            return {cid: channel.topic() for cid, channel in self._channels.items()}


class LatestOnSubscribe(ServerListener):
    """A client that subscribes gets the channel's latest message at once (see above).

    The SDK logs to every subscriber of the channel (it cannot address one client), so
    the others get that message twice; for a scene or a grid that changes nothing.
    """

    def __init__(self, sink: ChannelSink) -> None:
        self.sink = sink

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        resent = self.sink.resend(channel.id)
        log.info("client %d subscribed to %s%s", client.id, channel.topic,
                 " (its latest message sent)" if resent else "")  # fmt: skip

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        log.debug("client %d unsubscribed from %s", client.id, channel.topic)


class LiveWriter(RecordingWriter):
    """A ``RecordingWriter`` whose output is ``sink`` (and so a server), not a file."""

    def __init__(
        self,
        sink: ChannelSink,
        *,
        namespace: str,
        drops: DropCounter | None = None,
        scene: Scene | None = None,
    ) -> None:
        super().__init__(
            io.BytesIO(), drops=drops, metadata={"namespace": namespace},
            compression=CompressionType.NONE, scene=scene,
        )  # fmt: skip
        self._writer = sink  # from here on every schema, channel and message goes there
