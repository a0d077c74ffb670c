"""Recordings for Foxglove without Zenoh: every raw schema passes Foxglove's parser rules,
the JSON form round-trips (and older recordings still read), topics carry no namespace,
the derived channels decode with the SDK's own schemas, and the layout file is current."""

from __future__ import annotations

import io
import json
import logging
import math
import struct
from pathlib import Path
from typing import Any

import jsonschema
import msgspec
import pytest
from foxglove_decode import decode
from helpers import example_messages
from mcap.reader import make_reader
from mcap.writer import Writer

from sim.recording.foxglove_channels import FoxgloveChannels, FoxgloveMessage, Scene
from sim.recording.jsonform import JsonForm
from sim.recording.layout import layout_json, layout_topics
from sim.recording.reader import read_recording
from sim.recording.schemas import all_schemas, foxglove_problems, message_schema, topic_of
from sim.recording.writer import RecordingWriter
from swarm_agent.protocol import (
    Belief,
    Clock,
    DropCounter,
    Keys,
    Message,
    MissionState,
    ObsBatch,
    Plan,
    Pose,
    encode,
)

DOCS = Path(__file__).resolve().parents[2] / "docs"
STAMP = 1_700_000_000_250_000_000
QUIET = logging.getLogger("test.foxglove")


def _plan(robot: int, waypoint: tuple[float, float] | None, seq: int = 1) -> Plan:
    return Plan(
        robot=robot, seq=seq, t=1.0, x=0.1 * robot, y=-0.2, yaw=0.0, waypoint=waypoint,
        activity="driving" if waypoint else "holding", algorithm="bs-r",
    )  # fmt: skip


def _belief(robot: int = 1) -> Belief:
    return Belief(
        robot=robot, seq=1, t=2.0, x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=0.5, nx=3, ny=2,
        mean_db=[60.0, 61.0, 62.0, 63.0, 64.0, 65.0], std_db=[1.0, 1.5, 2.0, 2.5, 3.0, 3.5],
        expected_source=(0.5, 0.25), samples=40, algorithm="bs-p",
    )  # fmt: skip


def _decoded(message: FoxgloveMessage) -> Any:
    _topic, schema, data = message
    assert schema.encoding == "protobuf"
    return decode(schema.name, schema.data, data)


# -- the raw channels' schemas: what Foxglove's JSON Schema parser reads ---------------------


def test_every_raw_schema_passes_the_foxglove_rules() -> None:
    for name, schema in all_schemas().items():
        assert foxglove_problems(schema) == [], name


def test_the_rule_check_rejects_what_foxglove_rejects() -> None:
    """msgspec's own schemas, which recordings held before, fail on exactly the issue's
    features: MissionState's untyped enum and nullable robot, tuples, arrays of tuples."""
    raw_mission = msgspec.json.schema(MissionState)["$defs"]["MissionState"]
    problems = foxglove_problems(raw_mission)
    assert any("phase: type None" in p for p in problems), problems
    assert any("who: 'anyOf'" in p for p in problems), problems
    raw_clock = msgspec.json.schema(Clock)["$defs"]["Clock"]
    assert any("sent[]: array items of type 'array'" in p for p in foxglove_problems(raw_clock))
    raw_plan = msgspec.json.schema(Plan)["$defs"]["Plan"]
    assert any("waypoint: 'anyOf'" in p for p in foxglove_problems(raw_plan))

    def field(prop: dict[str, Any]) -> list[str]:
        return foxglove_problems({"type": "object", "properties": {"f": prop}}, "S")

    assert field({"type": "number"}) == []
    assert field({"type": "string", "enum": ["a"]}) == []
    assert field({"type": "array", "items": {"type": "object", "properties": {}}}) == []
    assert field({"type": "string", "contentEncoding": "base64"}) == []
    for bad in (
        {"enum": ["a", "b"]},  # an enum without a type
        {"type": ["string", "null"]},
        {"type": "null"},
        {"anyOf": [{"type": "number"}, {"type": "null"}]},
        {"oneOf": [{"type": "number"}]},
        {"$ref": "#/$defs/X"},
        {"type": "array", "prefixItems": [{"type": "number"}], "items": False},
        {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
        {"type": "array"},  # no items
        {"type": "object"},  # no properties
        {"type": "string", "contentEncoding": "base16"},
    ):
        assert field(bad), bad
    assert foxglove_problems({"type": "array", "items": {}}) != []  # not an object at the root


# -- the JSON form of the raw messages ---------------------------------------------------------


@pytest.mark.parametrize("message", example_messages(), ids=lambda m: type(m).__name__)
def test_the_json_form_validates_and_round_trips(message: Message) -> None:
    form = JsonForm()
    data = form.encode(message)
    document = json.loads(data)
    jsonschema.validate(document, message_schema(type(message)))
    assert None not in document.values(), "None is left out, not null"
    assert form.decode(data, type(message)) == message
    # A recording made before the JSON form (msgspec's JSON: tuples, null) reads the same.
    assert form.decode(msgspec.json.encode(message), type(message)) == message


def test_points_and_barriers_are_objects_in_the_json_form() -> None:
    form = JsonForm()
    plan = json.loads(form.encode(_plan(2, (0.5, -0.25))))
    assert plan["waypoint"] == {"x": 0.5, "y": -0.25} and "expected_source" not in plan
    assert "waypoint" not in json.loads(form.encode(_plan(2, None)))
    clock = json.loads(form.encode(Clock(t=1.0, tick=50, lockstep=True, sent=[(3, 7, 9)])))
    assert clock["sent"] == [{"robot": 3, "obs_sent": 7, "plans_sent": 9}]
    assert "phase" not in clock
    mission = json.loads(form.encode(MissionState(phase="found", t=9.5, who=2)))
    assert (mission["phase"], mission["who"]) == ("found", 2)
    with pytest.raises(msgspec.ValidationError):
        form.decode(b'{"phase": "found", "t": 1.0, "who": "two"}', MissionState)
    with pytest.raises(msgspec.ValidationError):
        form.decode(json.dumps({**plan, "waypoint": {"x": 1.0}}).encode(), Plan)


# -- topics and metadata -----------------------------------------------------------------------


def _topics(namespace: str) -> tuple[set[str], dict[str, str]]:
    keys = Keys(namespace)
    stream = io.BytesIO()
    writer = RecordingWriter(stream, drops=DropCounter(QUIET))
    for robot in range(2):
        assert writer.write(keys.pose(robot), STAMP, encode(Pose(t=0.0, x=0.0, y=0.0, yaw=0.0)))
        assert writer.write(keys.plan(robot), STAMP, encode(_plan(robot, (0.3, 0.3))))
        assert writer.write(keys.belief(robot), STAMP, encode(_belief(robot)))
        writer.write_liveliness(keys.alive(robot), STAMP, "put")
    assert writer.write(keys.mission, STAMP, encode(MissionState(phase="running", t=0.0)))
    # Another namespace's key would share a topic: it is dropped.
    assert not writer.write(Keys("other").mission, STAMP, encode(MissionState(phase="found", t=0)))
    writer.finish()
    reader = make_reader(io.BytesIO(stream.getvalue()))
    summary = reader.get_summary()
    assert summary is not None
    metadata: dict[str, str] = {}
    for record in reader.iter_metadata():
        metadata.update(record.metadata)
    return {c.topic for c in summary.channels.values()}, metadata


def test_topic_names_do_not_depend_on_the_namespace() -> None:
    first, first_metadata = _topics("m-C1-0-5161-6ab90c")
    second, second_metadata = _topics("m-C1-0-7777-0f00ba")
    assert first == second
    assert not any("m-C1" in topic for topic in first)
    assert {"/swarm/mission", "/swarm/robot/0/pose", "/tf", "/robot/1/belief"} <= first
    assert first_metadata == {"namespace": "m-C1-0-5161-6ab90c"}
    assert second_metadata == {"namespace": "m-C1-0-7777-0f00ba"}
    assert topic_of("swarm/lab/robot/12/alive") == "/swarm/robot/12/alive"


def test_an_older_recording_with_namespaced_topics_reads_as_before(tmp_path: Path) -> None:
    """Written as swarm-record did before: topics swarm/NS/..., msgspec's JSON, no Foxglove."""
    keys = Keys("old")
    path = tmp_path / "old.mcap"
    messages: list[tuple[str, Message]] = [
        (keys.pose(2), Pose(t=0.5, x=0.1, y=0.2, yaw=0.3)),
        (keys.plan(2), _plan(2, None)),
        (keys.belief(2), _belief(2)),
        (keys.clock, Clock(t=0.5, tick=25, lockstep=True, sent=[(2, 1, 1)])),
        (keys.mission, MissionState(phase="found", t=0.5, who=2)),
    ]
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        writer.add_metadata("swarm-search", {"namespace": "old"})
        for i, (key, message) in enumerate(messages):
            schema = writer.register_schema(type(message).__name__, "jsonschema", b"{}")
            channel = writer.register_channel(key, "json", schema)
            data = msgspec.json.encode(message)
            writer.add_message(channel, log_time=STAMP + i, data=data, publish_time=STAMP + i)
        writer.finish()
    recording = read_recording(path)
    assert recording.namespace == "old" and recording.robots == [2]
    assert recording.poses[2] == [messages[0][1]]
    assert recording.beliefs[2] == [messages[2][1]]
    assert recording.final == MissionState(phase="found", t=0.5, who=2)
    assert recording.decoded == len(messages) and not recording.foxglove


def test_a_new_recording_reads_back_with_its_foxglove_channels_counted_apart(
    tmp_path: Path,
) -> None:
    keys = Keys("new")
    path = tmp_path / "new.mcap"
    pose = Pose(t=0.5, x=0.1, y=0.2, yaw=0.3)
    with path.open("wb") as stream:
        writer = RecordingWriter(stream, metadata={"namespace": "new"})
        writer.write(keys.pose(3), STAMP, encode(pose))
        writer.write(keys.belief(3), STAMP + 1, encode(_belief(3)))
        writer.write(keys.mission, STAMP + 2, encode(MissionState(phase="timeout", t=300.0)))
        writer.finish()
    recording = read_recording(path)
    assert recording.namespace == "new" and recording.robots == [3]
    assert recording.poses[3] == [pose] and recording.beliefs[3] == [_belief(3)]
    assert recording.final == MissionState(phase="timeout", t=300.0)
    assert recording.decoded == writer.messages == 3
    assert recording.counts == writer.counts
    assert recording.foxglove == writer.foxglove_counts
    assert set(recording.foxglove) == {
        "/tf", "/robot/3/pose", "/scene/robots", "/scene/arena", "/robot/3/belief"
    }  # fmt: skip


# -- the Foxglove channels, decoded with the SDK's schemas -----------------------------------


def test_a_pose_makes_a_transform_and_a_pose_in_the_world_frame() -> None:
    channels = FoxgloveChannels()
    out = channels.convert("swarm/ns/robot/2/pose", STAMP, Pose(t=4.0, x=0.3, y=-0.4, yaw=2.0))
    assert [(topic, schema.name) for topic, schema, _ in out] == [
        ("/tf", "foxglove.FrameTransform"),
        ("/robot/2/pose", "foxglove.PoseInFrame"),
        ("/scene/robots", "foxglove.SceneUpdate"),  # the first pose of robot 2: its body
    ]
    transform, in_frame, bodies = map(_decoded, out)
    assert (transform.parent_frame_id, transform.child_frame_id) == ("world", "robot_2")
    assert (transform.translation.x, transform.translation.y) == (0.3, -0.4)
    assert math.isclose(2 * math.atan2(transform.rotation.z, transform.rotation.w), 2.0)
    assert (transform.timestamp.seconds, transform.timestamp.nanos) == (1_700_000_000, 250_000_000)
    assert in_frame.frame_id == "world"
    assert (in_frame.pose.position.x, in_frame.pose.position.y) == (0.3, -0.4)
    orientation, rotation = in_frame.pose.orientation, transform.rotation
    assert (orientation.z, orientation.w) == (rotation.z, rotation.w)
    (body,) = bodies.entities
    assert (body.id, body.frame_id, body.frame_locked) == ("robot/2", "robot_2", True)
    assert (body.cylinders[0].size.x, body.cylinders[0].size.y) == (0.075, 0.075)
    # The next pose moves the frame only; a second robot's body joins the first one's.
    again = channels.convert("swarm/ns/robot/2/pose", STAMP, Pose(t=4.02, x=0.3, y=-0.4, yaw=2))
    assert [topic for topic, _, _ in again] == ["/tf", "/robot/2/pose"]
    other = channels.convert("swarm/ns/robot/0/pose", STAMP, Pose(t=4.0, x=0, y=0, yaw=0))
    assert [e.id for e in _decoded(other[-1]).entities] == ["robot/2", "robot/0"]


def test_a_belief_is_a_grid_of_cells_centred_on_its_points() -> None:
    belief = _belief()
    out = FoxgloveChannels(Scene(arena=(-1.0, 1.0, -1.0, 1.0))).convert(
        "swarm/ns/robot/1/belief", STAMP, belief
    )
    grid = _decoded(next(m for m in out if m[0] == "/robot/1/belief"))
    assert grid.frame_id == "world" and grid.column_count == 3
    assert (grid.cell_size.x, grid.cell_size.y) == (1.0, 1.5)
    assert (grid.pose.position.x, grid.pose.position.y) == (-1.5, -1.75)
    assert (grid.cell_stride, grid.row_stride) == (8, 24)
    assert [(f.name, f.offset) for f in grid.fields] == [("mean_db", 0), ("std_db", 4)]
    cells = struct.unpack(f"<{len(grid.data) // 4}f", grid.data)  # little-endian float32
    assert list(cells[0::2]) == belief.mean_db and list(cells[1::2]) == belief.std_db


def test_the_scene_has_the_arena_the_source_and_its_success_circle() -> None:
    scene = Scene(arena=(-1.0, 1.0, -1.0, 1.0), source=(0.85, 0.85), success_radius_m=0.2)
    channels = FoxgloveChannels(scene)
    first = channels.convert("swarm/ns/mission", STAMP, MissionState(phase="waiting", t=0.0))
    assert [topic for topic, _, _ in first] == ["/scene/arena"]
    entities = {e.id: e for e in _decoded(first[0]).entities}
    assert set(entities) == {"arena", "source", "success-circle"}
    corners = [(p.x, p.y) for p in entities["arena"].lines[0].points]
    assert corners == [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
    source = entities["source"].spheres[0].pose.position
    assert (source.x, source.y) == (0.85, 0.85)
    ring = entities["success-circle"].lines[0].points
    assert all(math.isclose(math.hypot(p.x - 0.85, p.y - 0.85), 0.2) for p in ring)
    # Once only; without a mission the first belief's bounds are the arena.
    assert channels.convert("swarm/ns/mission", STAMP, MissionState(phase="running", t=0)) == []
    bare = FoxgloveChannels().convert("swarm/ns/robot/1/belief", STAMP, _belief())
    (arena,) = _decoded(next(m for m in bare if m[0] == "/scene/arena")).entities
    assert [(p.x, p.y) for p in arena.lines[0].points][2] == (1.0, 0.5)


def test_plans_show_every_robots_waypoint_and_drop_one_that_has_none() -> None:
    channels = FoxgloveChannels()
    channels.convert("swarm/ns/robot/0/plan", STAMP, _plan(0, (0.5, 0.5)))
    (both,) = channels.convert("swarm/ns/robot/1/plan", STAMP, _plan(1, (-0.5, 0.25)))
    update = _decoded(both)
    assert both[0] == "/scene/plans" and [e.id for e in update.entities] == ["plan/0", "plan/1"]
    leg = update.entities[1].lines[0].points
    assert [(p.x, p.y) for p in leg] == [(0.1, -0.2), (-0.5, 0.25)]
    (dropped,) = channels.convert("swarm/ns/robot/1/plan", STAMP, _plan(1, None, seq=2))
    update = _decoded(dropped)
    assert [e.id for e in update.entities] == ["plan/0"]
    assert [d.id for d in update.deletions] == ["plan/1"]
    # A plan whose robot is not its key's is no robot's waypoint.
    assert channels.convert("swarm/ns/robot/3/plan", STAMP, _plan(1, (0.0, 0.0))) == []
    obs = ObsBatch(robot=0, seq=0, stamp=1.0, t=[1.0], x=[0.0], y=[0.0], spl=[60.0])
    assert channels.convert("swarm/ns/robot/0/obs", STAMP, obs) == []


# -- the layout --------------------------------------------------------------------------------


def test_the_layout_file_is_the_one_the_code_makes_and_names_recorded_topics() -> None:
    text = (DOCS / "foxglove-layout.json").read_text()
    assert text == layout_json(), "run: python -m sim.recording.layout > docs/foxglove-layout.json"
    keys = Keys("layout")
    stream = io.BytesIO()
    writer = RecordingWriter(stream, drops=DropCounter(QUIET))
    for robot in range(4):
        writer.write(keys.pose(robot), STAMP, encode(Pose(t=0.0, x=0.0, y=0.0, yaw=0.0)))
        writer.write(keys.plan(robot), STAMP, encode(_plan(robot, (0.3, 0.3))))
        writer.write(keys.belief(robot), STAMP, encode(_belief(robot)))
        obs = ObsBatch(robot=robot, seq=0, stamp=1.0, t=[1.0], x=[0.0], y=[0.0], spl=[60.0])
        writer.write(keys.obs(robot), STAMP, encode(obs))
    writer.write(keys.mission, STAMP, encode(MissionState(phase="running", t=0.0)))
    writer.finish()
    summary = make_reader(io.BytesIO(stream.getvalue())).get_summary()
    assert summary is not None
    recorded = {c.topic for c in summary.channels.values()}
    named = layout_topics(json.loads(text))
    assert "/swarm/mission" in named and "/robot/3/belief" in named
    assert named <= recorded, named - recorded
