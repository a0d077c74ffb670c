"""The live view's channels are a recording's, without a server or Zenoh: the same
messages written by a ``RecordingWriter`` into a file and by a ``LiveWriter`` onto
foxglove-sdk channels (caught here by the SDK's own MCAP sink on the same context) make
the same topics, encodings, schemas and message bytes at the same log times; a subscriber
gets a channel's latest message again; the end unadvertises every channel."""

from __future__ import annotations

import io
from collections import defaultdict
from pathlib import Path
from typing import IO, Any

import foxglove
from foxglove import Context
from mcap.reader import make_reader

from sim.recording.foxglove_channels import ARENA_TOPIC, Scene
from sim.recording.live_sink import ChannelSink, LatestOnSubscribe, LiveWriter
from sim.recording.writer import RecordingWriter
from swarm_agent.protocol import Belief, Keys, MissionState, Plan, Pose, encode

NAMESPACE = "tlive"
STAMP = 1_700_000_000_000_000_000
SCENE = Scene(arena=(-1.0, 1.0, -1.0, 1.0), source=(0.85, 0.85), success_radius_m=0.2)

Channels = dict[str, tuple[str, str, str, bytes]]  # topic -> encodings, schema name, data
Messages = dict[str, list[tuple[int, bytes]]]


class _Stub:
    """What the SDK hands a listener (a client, a channel view): only ``id``, ``topic``."""

    def __init__(self, id: int, topic: str = "") -> None:
        self.id = id
        self.topic = topic


def _mission(keys: Keys) -> list[tuple[str, int, bytes | str]]:
    """(key, log time, payload or liveliness kind) of a small mission of two robots."""
    items: list[tuple[str, int, bytes | str]] = [(keys.alive(0), STAMP, "put")]
    items.append((keys.mission, STAMP + 1, encode(MissionState(phase="running", t=0.0))))
    for tick in range(3):
        for robot in range(2):
            pose = Pose(t=0.1 * tick, x=0.1 * robot, y=0.05 * tick, yaw=0.3)
            items.append((keys.pose(robot), STAMP + 10 * tick + robot + 2, encode(pose)))
    plan = Plan(
        robot=1, seq=1, t=0.2, x=0.1, y=0.1, yaw=0.0, waypoint=(0.5, 0.5),
        activity="driving", algorithm="bs-r",
    )  # fmt: skip
    belief = Belief(
        robot=0, seq=1, t=0.3, x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=1.0, nx=3, ny=2,
        mean_db=[60.0, 61.0, 62.0, 63.0, 64.0, 65.0], std_db=[1.0] * 6, samples=4,
        algorithm="bs-r",
    )  # fmt: skip
    items += [
        (keys.plan(1), STAMP + 40, encode(plan)),
        (keys.belief(0), STAMP + 41, encode(belief)),
    ]
    return items


def _feed(writer: RecordingWriter, items: list[tuple[str, int, bytes | str]]) -> None:
    for key, stamp, data in items:
        if isinstance(data, str):
            writer.write_liveliness(key, stamp, data)
        else:
            assert writer.write(key, stamp, data), key


def _read(stream: IO[bytes]) -> tuple[Channels, Messages]:
    channels: Channels = {}
    messages: Messages = defaultdict(list)
    for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
        assert schema is not None
        channels[channel.topic] = (
            channel.message_encoding, schema.encoding, schema.name, schema.data,
        )  # fmt: skip
        messages[channel.topic].append((message.log_time, message.data))
    return channels, dict(messages)


def _live(tmp_path: Path, items: list[tuple[str, int, bytes | str]], **kw: Any) -> Path:
    """Feed ``items`` to a LiveWriter whose context the SDK's MCAP sink records."""
    context = Context()
    path = tmp_path / "live.mcap"
    with foxglove.open_mcap(path, context=context):
        sink = ChannelSink(context)
        writer = LiveWriter(sink, namespace=NAMESPACE, scene=SCENE)
        _feed(writer, items)
        if kw.get("subscribe"):
            topics = {topic: cid for cid, topic in sink.topics.items()}
            listener = LatestOnSubscribe(sink)
            listener.on_subscribe(_Stub(1), _Stub(topics[ARENA_TOPIC], ARENA_TOPIC))  # type: ignore[arg-type]
            assert not sink.resend(10_000)  # no such channel: nothing to send
            assert sink.resent == 1
        writer.finish()
        assert sink.topics == {}  # every channel closed
    return path


def test_the_live_view_has_a_recordings_channels_and_messages(tmp_path: Path) -> None:
    items = _mission(Keys(NAMESPACE))
    recorded = io.BytesIO()
    recording = RecordingWriter(recorded, metadata={"namespace": NAMESPACE}, scene=SCENE)
    _feed(recording, items)
    recording.finish()
    recorded.seek(0)
    file_channels, file_messages = _read(recorded)
    with _live(tmp_path, items).open("rb") as stream:
        live_channels, live_messages = _read(stream)

    assert live_channels == file_channels
    assert live_messages == file_messages
    # The ones a Foxglove panel needs, and the raw JSON ones, are among them.
    assert {"/tf", "/robot/0/pose", "/robot/0/belief", ARENA_TOPIC, "/scene/robots"} <= set(
        live_channels
    )
    assert live_channels["/swarm/robot/0/pose"][:3] == ("json", "jsonschema", "Pose")
    assert live_channels["/robot/0/belief"][:3] == ("protobuf", "protobuf", "foxglove.Grid")
    assert live_channels["/swarm/robot/0/alive"][2] == "Liveliness"


def test_a_subscriber_gets_the_latest_message_of_its_channel_again(tmp_path: Path) -> None:
    with _live(tmp_path, _mission(Keys(NAMESPACE)), subscribe=True).open("rb") as stream:
        _, messages = _read(stream)
    # The arena went out once at the first message; a subscriber got it again, same bytes
    # and log time.
    first, again = messages[ARENA_TOPIC]
    assert first == again
    assert len(messages["/tf"]) == 6  # nothing else was sent twice
