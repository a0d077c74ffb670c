"""``swarm-mission export --rosbag2`` on a recording of the demo mission: rosbags reads the
bag back with one ROS 2 message per recorded pose, belief, sound level and mission state,
in the standard types, and the poses are the recording's."""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from helpers import Processes, read_json, run_script, script, write_demo_mission
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from sim.recording.reader import read_recording

TYPES = {
    "pose": "geometry_msgs/msg/PoseStamped",
    "belief": "nav_msgs/msg/OccupancyGrid",
    "spl": "std_msgs/msg/Float32",
}


def _record(tmp_path: Path) -> Path:
    config = write_demo_mission(tmp_path / "mission.toml")
    out = tmp_path / "out"
    command = [sys.executable, "-m", "sim.harness.cli", "run", str(config), "--out", str(out)]
    with Processes(tmp_path / "logs") as procs:
        harness = procs.spawn("swarm-mission", command)
        code = harness.wait(timeout=180.0)
    assert code == 0, harness.describe(60)
    (result,) = read_json(out / "results.json")
    assert result["exit_codes"]["swarm-record"] == 0, result["exit_codes"]
    return Path(result["recording"])


def _samples(path: Path) -> Counter[str]:
    """Sound-level samples per obs topic, straight from the recording's JSON."""
    samples: Counter[str] = Counter()
    with path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            if channel.topic.endswith("/obs") and channel.message_encoding == "json":
                samples[channel.topic] += len(json.loads(message.data)["spl"])
    return samples


def _bag(bag: Path) -> tuple[dict[str, str], dict[str, list[Any]]]:
    types: dict[str, str] = {}
    messages: dict[str, list[Any]] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            types[connection.topic] = connection.msgtype
            message = reader.deserialize(raw, connection.msgtype)
            messages.setdefault(connection.topic, []).append(message)
    return types, messages


def test_the_demo_recording_exported_as_a_rosbag2_reads_back(tmp_path: Path) -> None:
    path = _record(tmp_path)
    bag = tmp_path / "bag"
    done = run_script(
        [script("swarm-mission"), "export", "--rosbag2", str(bag), str(path)], timeout=300.0
    )
    assert done.returncode == 0, done.stderr
    assert f"bag: {bag}" in done.stdout

    recording = read_recording(path)
    types, messages = _bag(bag)
    counts = {topic: len(items) for topic, items in messages.items()}
    expected: dict[str, int] = {"/swarm_ros/mission": recording.counts["/swarm/mission"]}
    for robot in recording.robots:
        expected[f"/swarm_ros/robot_{robot}/pose"] = len(recording.poses[robot])
        if recording.beliefs.get(robot):
            expected[f"/swarm_ros/robot_{robot}/belief"] = len(recording.beliefs[robot])
    for topic, samples in _samples(path).items():
        if samples:
            expected[
                topic.replace("/swarm/robot/", "/swarm_ros/robot_")[: -len("/obs")] + "/spl"
            ] = samples
    expected["/tf"] = sum(len(poses) for poses in recording.poses.values())
    assert counts == expected
    assert recording.robots == [0, 1, 2, 3]
    assert sum(len(b) for b in recording.beliefs.values()) > 0, "no belief recorded"
    for topic, msgtype in types.items():
        kind = topic.rsplit("/", 1)[-1]
        want = {"tf": "tf2_msgs/msg/TFMessage", "mission": "std_msgs/msg/String"}.get(kind)
        assert msgtype == (want or TYPES[kind]), topic
    # Every printed count is the bag's.
    for topic, count in counts.items():
        assert any(line.split() == [topic, str(count)] for line in done.stdout.splitlines())

    for robot, poses in recording.poses.items():
        got = messages[f"/swarm_ros/robot_{robot}/pose"]
        assert [(m.pose.position.x, m.pose.position.y) for m in got] == [(p.x, p.y) for p in poses]
        assert {m.header.frame_id for m in got} == {"world"}
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got]
        assert all(abs(s - p.t) < 1e-6 for s, p in zip(stamps, poses, strict=True))
    frames = Counter(
        transform.child_frame_id for tf in messages["/tf"] for transform in tf.transforms
    )
    assert frames == {f"robot_{r}": len(p) for r, p in recording.poses.items()}
    phases = [m.data for m in messages["/swarm_ros/mission"]]
    assert phases == [state.phase for state in recording.missions]
    for robot, beliefs in recording.beliefs.items():
        grids = messages[f"/swarm_ros/robot_{robot}/belief"]
        for grid, belief in zip(grids, beliefs, strict=True):
            assert (grid.info.width, grid.info.height) == (belief.nx, belief.ny)
            assert grid.data.min() >= -1 and grid.data.max() <= 100
        assert max(int(grid.data.max()) for grid in grids) == 100  # scaled to 0..100
