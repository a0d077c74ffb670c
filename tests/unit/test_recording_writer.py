"""Recordings without Zenoh: JSON Schemas of every message type, the MCAP writer, the
recorder's queue and the reader, and how fast a recording is converted and written."""

from __future__ import annotations

import io
import json
import logging
import math
from pathlib import Path
from typing import Any

import jsonschema
import msgspec
import pytest
from helpers import example_messages, lockstep_payloads
from mcap.reader import make_reader

from sim.recording.figures import pick_beliefs
from sim.recording.jsonform import JsonForm
from sim.recording.reader import read_recording
from sim.recording.recorder import Recorder
from sim.recording.schemas import LIVELINESS_SCHEMA, all_schemas, message_schema, topic_of
from sim.recording.writer import RecordingWriter
from swarm_agent.protocol import (
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    Belief,
    Clock,
    DropCounter,
    Keys,
    Message,
    MissionState,
    Pose,
    encode,
)


def _as_json(message: Message) -> Any:
    """The message as a recording holds it (``jsonform``)."""
    return json.loads(JsonForm().encode(message))


def test_every_message_type_has_a_valid_json_schema_its_messages_validate_against() -> None:
    for message_type in MESSAGE_TYPES.values():
        schema = message_schema(message_type)
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema["title"] == message_type.__name__
        assert "$ref" not in schema, "the message's own definition is inlined"
        examples = [m for m in example_messages() if isinstance(m, message_type)]
        assert examples, f"no example {message_type.__name__}"
        for message in examples:
            jsonschema.validate(_as_json(message), schema)
    jsonschema.Draft202012Validator.check_schema(LIVELINESS_SCHEMA)
    assert set(all_schemas()) == {t.__name__ for t in MESSAGE_TYPES.values()} | {"Liveliness"}


def test_the_schemas_reject_what_the_types_reject() -> None:
    invalid = [
        ("pose", {"t": 1.0, "x": 0.0, "y": 0.0}),  # yaw missing
        ("mic", {"t": 1.0, "amplitudes": [1, 2, 3, 4096]}),  # out of range
        ("mic", {"t": 1.0, "amplitudes": [1, 2, 3]}),  # three microphones
        ("mission", {"phase": "lost", "t": 1.0}),  # unknown phase
        (
            "plan",
            {
                "robot": 0,
                "seq": 0,
                "t": 0.0,
                "x": 0.0,
                "y": 0.0,
                "yaw": 0.0,
                "activity": "dancing",
                "algorithm": "x",
            },
        ),
    ]
    for leaf, document in invalid:
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(document, message_schema(MESSAGE_TYPES[leaf]))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"kind": "maybe"}, LIVELINESS_SCHEMA)


def test_the_writer_round_trips_through_the_mcap_reader() -> None:
    keys = Keys("unit")
    stream = io.BytesIO()
    drops = DropCounter(logging.getLogger("test"))
    writer = RecordingWriter(stream, drops=drops, metadata={"namespace": "unit"})
    sent: dict[str, list[Any]] = {}
    stamp = 1_700_000_000_000_000_000
    for i in range(5):
        for robot in (0, 1):
            pose = Pose(t=i * 0.02, x=0.01 * i, y=-0.01 * i, yaw=0.1 * robot)
            assert writer.write(keys.pose(robot), stamp + i, encode(pose))
            sent.setdefault(topic_of(keys.pose(robot)), []).append(_as_json(pose))
    mission = MissionState(phase="running", t=0.0)
    assert writer.write(keys.mission, stamp + 10, encode(mission))
    sent[topic_of(keys.mission)] = [
        {"version": PROTOCOL_VERSION, "phase": "running", "t": 0.0, "reason": ""}
    ]
    writer.write_liveliness(keys.alive(0), stamp + 11, "put")
    writer.write_liveliness(keys.alive(0), stamp + 12, "delete")
    sent[topic_of(keys.alive(0))] = [{"kind": "put"}, {"kind": "delete"}]
    # Skipped and counted: not msgpack, the wrong type, a foreign version, an unknown topic.
    assert not writer.write(keys.pose(0), stamp + 13, b"\xc1 not msgpack")
    assert not writer.write(keys.clock, stamp + 14, encode(mission))
    foreign = Pose(version=PROTOCOL_VERSION + 1, t=0, x=0, y=0, yaw=0)
    assert not writer.write(keys.pose(1), stamp + 15, encode(foreign))
    assert not writer.write(f"{keys.prefix}/robot/0/mystery", stamp + 16, encode(mission))
    writer.finish()
    assert drops.total == 4
    assert writer.messages == 13 and writer.channels == 4

    reader = make_reader(io.BytesIO(stream.getvalue()))
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    raw = {c.topic: c for c in summary.channels.values() if c.message_encoding == "json"}
    assert set(raw) == set(sent) == {
        "/swarm/robot/0/pose", "/swarm/robot/1/pose", "/swarm/mission", "/swarm/robot/0/alive"
    }, "the topics have no namespace"  # fmt: skip
    schema_names = {topic: summary.schemas[c.schema_id].name for topic, c in raw.items()}
    assert schema_names == {
        topic_of(keys.pose(0)): "Pose", topic_of(keys.pose(1)): "Pose",
        topic_of(keys.mission): "MissionState", topic_of(keys.alive(0)): "Liveliness",
    }  # fmt: skip
    raw_schemas = {s.name: s for s in summary.schemas.values() if s.encoding == "jsonschema"}
    assert len(raw_schemas) == 3, "one schema per message type, shared by channels"
    for schema in raw_schemas.values():
        jsonschema.Draft202012Validator.check_schema(json.loads(schema.data))
    # The poses made Foxglove channels too; the raw counts are the writer's counts.
    derived = {c.topic for c in summary.channels.values() if c.message_encoding == "protobuf"}
    assert derived == {"/tf", "/robot/0/pose", "/robot/1/pose", "/scene/robots"}
    assert writer.foxglove_counts["/tf"] == 10
    counts = {summary.channels[cid].topic: n
              for cid, n in summary.statistics.channel_message_counts.items()}  # fmt: skip
    assert {t: n for t, n in counts.items() if t in raw} == {t: len(m) for t, m in sent.items()}
    received: dict[str, list[Any]] = {}
    for schema, channel, message in reader.iter_messages():
        if channel.message_encoding == "protobuf":
            continue
        assert channel.message_encoding == "json"
        document = json.loads(message.data)
        jsonschema.validate(document, json.loads(schema.data))
        received.setdefault(channel.topic, []).append(document)
    assert received == sent
    assert dict(reader.iter_metadata().__next__().metadata) == {"namespace": "unit"}


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_belief_json_cannot_hold_is_skipped_and_the_file_still_reads(
    tmp_path: Path, bad: float
) -> None:
    """Found by fuzzing: the edge lets NaN through in a belief grid, JSON wrote it as null,
    and read_recording then failed on the whole file."""
    keys = Keys("unit")
    belief = Belief(
        robot=0, seq=1, t=1.0, x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=1.0, nx=2, ny=2,
        mean_db=[1.0, 2.0, 3.0, 4.0], std_db=[0.1, bad, 0.1, 0.1],
    )  # fmt: skip
    path = tmp_path / "recording.mcap"
    drops = DropCounter(logging.getLogger("test"))
    with path.open("wb") as stream:
        writer = RecordingWriter(stream, drops=drops)
        assert not writer.write(keys.belief(0), 1, encode(belief))
        assert writer.write(
            keys.belief(0), 2, encode(msgspec.structs.replace(belief, seq=2, std_db=[0.1] * 4))
        )
        writer.finish()
    assert drops.counts == {keys.belief(0): 1}
    recording = read_recording(path)
    assert [b.seq for b in recording.beliefs[0]] == [2]


def test_the_recorder_queues_on_zenohs_thread_and_writes_everything_at_close(
    tmp_path: Path,
) -> None:
    keys = Keys("queue")
    finals: list[str] = []
    path = tmp_path / "queue.mcap"
    with path.open("wb") as stream:
        writer = RecordingWriter(stream, metadata={"namespace": "queue"})
        recorder = Recorder(keys, writer, on_final=finals.append)
        recorder.start()
        recorder.on_join(keys.alive(3))
        for tick in range(2000):
            recorder.on_payload(keys.clock, encode(Clock(t=tick * 0.02, tick=tick, lockstep=True)))
        recorder.on_payload(keys.mission, encode(MissionState(phase="running", t=0.0)))
        assert finals == []
        recorder.on_payload(keys.mission, encode(MissionState(phase="timeout", t=40.0)))
        recorder.on_leave(keys.alive(3))
        recorder.close()
    assert finals == ["timeout"]
    recording = read_recording(path)
    assert recording.namespace == "queue"
    assert recording.counts[topic_of(keys.clock)] == 2000
    assert recording.counts[topic_of(keys.mission)] == 2
    assert [kind for _, _, kind in recording.liveliness] == ["put", "delete"]
    assert recording.final == MissionState(phase="timeout", t=40.0)
    assert recording.decoded == 2004


def test_a_deeply_nested_mission_payload_does_not_escape_the_recorder_callback(
    tmp_path: Path,
) -> None:
    """msgspec raises RecursionError (not DecodeError) for arrays nested deeper than the
    interpreter's C recursion limit (about 1,000 on 3.11, 1,500 on 3.12, 8,000 on 3.13,
    where 1,000 deep decodes); on Zenoh's thread that escaped Recorder.on_payload."""
    keys = Keys("nested")
    payload = msgspec.msgpack.encode({"phase": "found", "t": 1.0, "z": None})[:-1]
    payload += b"\x91" * 100_000 + b"\xc0"  # deeper than that limit on every Python we support
    with (tmp_path / "nested.mcap").open("wb") as stream:
        writer = RecordingWriter(stream)
        recorder = Recorder(keys, writer)
        recorder.on_payload(keys.mission, payload)
        assert recorder.final_phase is None
        recorder.start()
        recorder.close()
    assert writer.drops.counts == {keys.mission: 1}


def test_the_recorder_writes_every_message_of_a_lockstep_burst(tmp_path: Path) -> None:
    """Every message handed to the callback is in the file (how fast: tests/bench,
    ``test_recorder_speed``)."""
    payloads = lockstep_payloads(500)
    path = tmp_path / "burst.mcap"
    with path.open("wb") as stream:
        recorder = Recorder(Keys("speed"), RecordingWriter(stream))
        for key, payload in payloads:
            recorder.on_payload(key, payload)
        recorder.start()
        recorder.close()
    assert recorder.writer.messages == len(payloads)
    with path.open("rb") as stream:
        raw = [
            c.topic
            for _, c, _ in make_reader(stream).iter_messages()
            if c.topic.startswith("/swarm/")
        ]
    assert len(raw) == len(payloads)


def test_belief_panels_show_the_belief_in_force_at_each_chosen_time() -> None:
    def belief(seq: int, t: float) -> Belief:
        return Belief(robot=0, seq=seq, t=t, x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=1.0,
                      nx=2, ny=2, mean_db=[0.0] * 4, std_db=[0.0] * 4)  # fmt: skip

    beliefs = [belief(seq, t) for seq, t in enumerate((1.0, 3.0, 5.0, 7.0, 9.0))]
    picked = pick_beliefs(beliefs, [0.5, 3.0, 6.9, 100.0])
    assert [b.seq for b in picked] == [0, 1, 2, 4]
    assert [b.seq for b in pick_beliefs(beliefs, None)] == [0, 2, 4]
    assert [b.seq for b in pick_beliefs(beliefs[:2], None)] == [0, 1]
    assert pick_beliefs([], [1.0]) == []
