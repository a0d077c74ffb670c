"""A recorded mission opens in Foxglove: run twice (two namespaces), the recordings have
the same topics, every raw schema passes Foxglove's parser rules, every Foxglove channel
decodes with the schema foxglove-sdk stored, the poses are the raw poses, and every topic
the layout in docs/ names is recorded."""

from __future__ import annotations

import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from foxglove_decode import decode
from helpers import Processes, read_json, write_demo_mission
from mcap.reader import make_reader

from sim.recording.layout import layout_topics
from sim.recording.schemas import foxglove_problems

DOCS = Path(__file__).resolve().parents[2] / "docs"
SOURCE = (0.85, 0.85)


def _record(tmp_path: Path, config: Path, name: str) -> dict[str, Any]:
    out = tmp_path / name
    command = [sys.executable, "-m", "sim.harness.cli", "run", str(config), "--out", str(out)]
    with Processes(tmp_path / f"logs-{name}") as procs:
        harness = procs.spawn("swarm-mission", command)
        code = harness.wait(timeout=180.0)
    assert code == 0, harness.describe(60)
    (result,) = read_json(out / "results.json")
    assert result["outcome"] == "found", result["reason"]
    assert result["exit_codes"]["swarm-record"] == 0, result["exit_codes"]
    return dict(result)


def _read(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, Any]]], dict[str, str]]:
    """(topic -> schema name, topic -> [(log time, decoded message)], metadata)."""
    schemas: dict[str, str] = {}
    messages: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    metadata: dict[str, str] = {}
    with path.open("rb") as stream:
        reader = make_reader(stream)
        for record in reader.iter_metadata():
            metadata.update(record.metadata)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert schema is not None
            schemas[channel.topic] = schema.name
            if schema.encoding == "jsonschema":
                assert channel.message_encoding == "json"
                assert foxglove_problems(json.loads(schema.data)) == [], schema.name
                document: Any = json.loads(message.data)
            else:
                assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf")
                assert schema.name.startswith("foxglove."), schema.name
                document = decode(schema.name, schema.data, message.data)
            messages[channel.topic].append((message.log_time, document))
    return schemas, messages, metadata


def test_two_recorded_missions_have_the_same_foxglove_ready_topics(tmp_path: Path) -> None:
    config = write_demo_mission(tmp_path / "mission.toml")
    first = _record(tmp_path, config, "first")
    second = _record(tmp_path, config, "second")
    assert first["namespace"] != second["namespace"]
    schemas, messages, metadata = _read(Path(first["recording"]))
    other_schemas, _, other_metadata = _read(Path(second["recording"]))
    assert schemas == other_schemas, set(schemas) ^ set(other_schemas)
    assert (metadata["namespace"], other_metadata["namespace"]) == (
        first["namespace"], second["namespace"],
    )  # fmt: skip

    expected = {
        "/tf": "foxglove.FrameTransform",
        "/scene/arena": "foxglove.SceneUpdate",
        "/scene/robots": "foxglove.SceneUpdate",
        "/scene/plans": "foxglove.SceneUpdate",
        "/swarm/mission": "MissionState",
    }
    for robot in range(4):
        expected[f"/robot/{robot}/pose"] = "foxglove.PoseInFrame"
        expected[f"/robot/{robot}/belief"] = "foxglove.Grid"
        expected[f"/swarm/robot/{robot}/pose"] = "Pose"
    assert expected.items() <= schemas.items()

    # Every Foxglove pose is the raw pose at the same log time.
    transforms: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    for stamp, transform in messages["/tf"]:
        transforms[transform.child_frame_id].append((stamp, transform))
    for robot in range(4):
        raw = messages[f"/swarm/robot/{robot}/pose"]
        in_frame = messages[f"/robot/{robot}/pose"]
        tf = transforms[f"robot_{robot}"]
        assert len(raw) == len(in_frame) == len(tf) > 100
        for (stamp, pose), (t1, foxglove), (t2, transform) in zip(raw, in_frame, tf, strict=True):
            assert stamp == t1 == t2
            position = foxglove.pose.position
            assert (position.x, position.y) == (pose["x"], pose["y"])
            assert (transform.translation.x, transform.translation.y) == (pose["x"], pose["y"])
            q = transform.rotation
            assert math.isclose(2 * math.atan2(q.z, q.w), pose["yaw"], abs_tol=1e-9)
            assert transform.timestamp.seconds * 10**9 + transform.timestamp.nanos == stamp

    # The scene has the run's source (from its mission.json) and the arena.
    (_, arena), *more = messages["/scene/arena"]
    assert not more
    entities = {e.id: e for e in arena.entities}
    source = entities["source"].spheres[0].pose.position
    assert (source.x, source.y) == SOURCE
    assert {"arena", "success-circle"} <= set(entities)
    _, bodies = messages["/scene/robots"][-1]
    assert sorted(e.id for e in bodies.entities) == [f"robot/{r}" for r in range(4)]
    # A belief grid holds the belief's values.
    _, belief = messages["/swarm/robot/0/belief"][-1]
    _, grid = messages["/robot/0/belief"][-1]
    assert grid.column_count == belief["nx"] and len(grid.data) == 8 * belief["nx"] * belief["ny"]

    # Every topic the layout names is in the recording.
    named = layout_topics(json.loads((DOCS / "foxglove-layout.json").read_text()))
    assert named <= set(schemas), named - set(schemas)
