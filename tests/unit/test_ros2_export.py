"""A recording as a ROS 2 bag (``swarm-mission export --rosbag2``), read back with rosbags;
the command without the ``ros`` extra; the live mirror's handler without Zenoh."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from helpers import obs_fields
from rosbags.highlevel import AnyReader

import sim.recording
from sim.harness.cli import main as mission_main
from sim.recording.reader import RecordingError
from sim.recording.ros2 import typestore
from sim.recording.ros2_mirror import Mirror
from sim.recording.ros2_mirror import main as mirror_main
from sim.recording.ros2bag import export_rosbag2
from sim.recording.writer import RecordingWriter
from swarm_agent.protocol import (
    Belief,
    Clock,
    Cmd,
    Keys,
    MicPacket,
    MissionState,
    ObsBatch,
    Pose,
    encode,
)

ROOT = Path(__file__).resolve().parents[2]
KEYS = Keys("unit")
START_NS = 1_700_000_000_000_000_000


def _belief(robot: int, t: float) -> Belief:
    return Belief(robot=robot, seq=0, t=t, x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=1.0,
                  nx=3, ny=3, mean_db=[40.0 + i for i in range(9)], std_db=[1.0] * 9)  # fmt: skip


def _record(path: Path) -> dict[int, list[Pose]]:
    """A small recording of 2 robots; their poses."""
    poses: dict[int, list[Pose]] = {0: [], 1: []}
    with path.open("wb") as stream:
        writer = RecordingWriter(stream, metadata={"namespace": KEYS.namespace})
        stamp = START_NS
        writer.write(KEYS.mission, stamp, encode(MissionState(phase="running", t=0.0)))
        for tick in range(10):
            stamp += 20_000_000
            writer.write(KEYS.clock, stamp, encode(Clock(t=tick * 0.02, tick=tick, lockstep=True)))
            for robot in (0, 1):
                pose = Pose(t=tick * 0.02, x=0.1 * tick, y=-0.05 * robot, yaw=0.3 * tick - 1.0)
                poses[robot].append(pose)
                writer.write(KEYS.pose(robot), stamp, encode(pose))
                mic = MicPacket(t=0.0, amplitudes=(1, 2, 3, 4))
                writer.write(KEYS.mic(robot), stamp, encode(mic))
                writer.write(KEYS.cmd(robot), stamp, encode(Cmd(t=0.0, v=0.1, omega=0.0)))
        writer.write(KEYS.obs(1), stamp, encode(ObsBatch(**obs_fields(robot=1))))
        writer.write(KEYS.belief(0), stamp, encode(_belief(0, 0.2)))
        writer.write(KEYS.mission, stamp + 1, encode(MissionState(phase="found", t=0.2, who=0)))
        writer.finish()
    return poses


def _read_bag(bag: Path) -> tuple[Counter[str], dict[str, str], dict[str, list[tuple[int, Any]]]]:
    counts: Counter[str] = Counter()
    types: dict[str, str] = {}
    messages: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([bag]) as reader:
        for connection, stamp, raw in reader.messages():
            counts[connection.topic] += 1
            types[connection.topic] = connection.msgtype
            message = reader.deserialize(raw, connection.msgtype)
            messages.setdefault(connection.topic, []).append((stamp, message))
    return counts, types, messages


def test_a_recording_becomes_a_bag_rosbags_reads_back(tmp_path: Path) -> None:
    poses = _record(tmp_path / "recording.mcap")
    bag = tmp_path / "bag"
    counts = export_rosbag2(tmp_path / "recording.mcap", bag)
    read, types, messages = _read_bag(bag)
    expected = {
        "/swarm_ros/robot_0/pose": 10,
        "/swarm_ros/robot_1/pose": 10,
        "/tf": 20,
        "/swarm_ros/robot_1/spl": 3,
        "/swarm_ros/robot_0/belief": 1,
        "/swarm_ros/mission": 2,
    }
    assert read == counts == expected
    assert types["/swarm_ros/robot_0/pose"] == "geometry_msgs/msg/PoseStamped"
    assert types["/tf"] == "tf2_msgs/msg/TFMessage"
    assert types["/swarm_ros/robot_0/belief"] == "nav_msgs/msg/OccupancyGrid"
    assert types["/swarm_ros/robot_1/spl"] == "std_msgs/msg/Float32"
    assert types["/swarm_ros/mission"] == "std_msgs/msg/String"
    for robot in (0, 1):
        got = messages[f"/swarm_ros/robot_{robot}/pose"]
        assert [(m.pose.position.x, m.pose.position.y) for _, m in got] == [
            (p.x, p.y) for p in poses[robot]
        ]
        # Bag time is the recording's log time; the header has the mission time.
        assert [stamp for stamp, _ in got] == [START_NS + 20_000_000 * (i + 1) for i in range(10)]
        assert [m.header.stamp.sec + m.header.stamp.nanosec / 1e9 for _, m in got] == pytest.approx(
            [p.t for p in poses[robot]]
        )
    assert [m.data for _, m in messages["/swarm_ros/mission"]] == ["running", "found"]
    assert [m.data for _, m in messages["/swarm_ros/robot_1/spl"]] == pytest.approx(
        obs_fields()["spl"]
    )
    assert (bag / "metadata.yaml").is_file()


def test_a_bag_is_never_overwritten_and_a_broken_recording_leaves_none(tmp_path: Path) -> None:
    _record(tmp_path / "recording.mcap")
    (tmp_path / "bag").mkdir()
    with pytest.raises(FileExistsError):
        export_rosbag2(tmp_path / "recording.mcap", tmp_path / "bag")
    broken = tmp_path / "broken.mcap"
    broken.write_bytes((tmp_path / "recording.mcap").read_bytes()[:3000])
    with pytest.raises(RecordingError):
        export_rosbag2(broken, tmp_path / "broken-bag")
    assert not (tmp_path / "broken-bag").exists()


def test_export_of_a_folder_writes_one_bag_per_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for run in ("a", "b"):
        (tmp_path / "campaign" / "runs" / run).mkdir(parents=True)
        _record(tmp_path / "campaign" / "runs" / run / "recording.mcap")
    out = tmp_path / "bags"
    assert mission_main(["export", "--rosbag2", str(out), str(tmp_path / "campaign")]) == 0
    printed = capsys.readouterr().out
    for run in ("a", "b"):
        assert f"bag: {out / 'runs' / run}" in printed
        assert _read_bag(out / "runs" / run)[0]["/tf"] == 20
    assert "/swarm_ros/robot_0/pose    10" in printed
    # Again: every bag exists, nothing is written.
    assert mission_main(["export", "--rosbag2", str(out), str(tmp_path / "campaign")]) == 2
    assert "exists already" in capsys.readouterr().err


def test_export_names_a_bad_namespace_and_a_folder_without_recordings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _record(tmp_path / "recording.mcap")
    argv = ["export", "--rosbag2", str(tmp_path / "bag"), str(tmp_path / "recording.mcap")]
    assert mission_main([*argv, "--ros-namespace", "swarm"]) == 2
    assert "--ros-namespace" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert mission_main(["export", "--rosbag2", str(tmp_path / "x"), str(tmp_path / "empty")]) == 2
    assert "no recording.mcap" in capsys.readouterr().err


def test_without_the_extra_export_names_it_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("sim.recording.ros2", "sim.recording.ros2bag"):
        monkeypatch.delitem(sys.modules, name)
    for name in ("ros2", "ros2bag"):
        monkeypatch.delattr(sim.recording, name)
    for name in [n for n in sys.modules if n == "rosbags" or n.startswith("rosbags.")]:
        monkeypatch.setitem(sys.modules, name, None)  # as if not installed
    argv = ["export", "--rosbag2", str(tmp_path / "bag"), str(tmp_path / "recording.mcap")]
    assert mission_main(argv) == 2
    assert capsys.readouterr().err == (
        "swarm-mission: error: --rosbag2: needs the ros extra: pip install 'swarm-search[ros]'\n"
    )


class _Publisher:
    def __init__(self, key: str, sent: list[tuple[str, bytes]]) -> None:
        self.key = key
        self.sent = sent

    def put(self, data: bytes) -> None:
        self.sent.append((self.key, data))

    def undeclare(self) -> None:
        pass


class _Session:
    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []

    def declare_publisher(self, key: str, **_options: Any) -> _Publisher:
        return _Publisher(key, self.sent)


def test_the_mirror_puts_cdr_on_the_bridge_keys_and_nothing_else() -> None:
    session = _Session()
    mirror = Mirror(KEYS, session, "swarm_ros")
    mirror.handle(KEYS.pose(2), encode(Pose(t=1.5, x=0.25, y=0.5, yaw=0.0)))
    mirror.handle(KEYS.mission, encode(MissionState(phase="running", t=0.0)))
    mirror.handle(KEYS.obs(1), encode(ObsBatch(**obs_fields(robot=1))))
    mirror.handle(KEYS.belief(0), encode(_belief(0, 1.0)))
    # Not mirrored: other kinds, history replies, a batch on another robot's key, garbage.
    mirror.handle(KEYS.cmd(2), encode(Cmd(t=0.0, v=0.0, omega=0.0)))
    mirror.handle(KEYS.history(1, "obs"), encode(ObsBatch(**obs_fields(robot=1))))
    mirror.handle(KEYS.obs(3), encode(ObsBatch(**obs_fields(robot=1))))
    mirror.handle(KEYS.pose(2), b"\xc1")
    mirror.handle("swarm/other/robot/0/pose", encode(Pose(t=0.0, x=0.0, y=0.0, yaw=0.0)))
    keys = [key for key, _ in session.sent]
    assert keys == [
        "swarm_ros/robot_2/pose", "tf", "swarm_ros/mission",
        *["swarm_ros/robot_1/spl"] * 3, "swarm_ros/robot_0/belief",
    ]  # fmt: skip
    assert mirror.drops.total == 2
    store = typestore()
    pose = store.deserialize_cdr(session.sent[0][1], "geometry_msgs/msg/PoseStamped")
    assert (pose.pose.position.x, pose.pose.position.y) == (0.25, 0.5)
    assert store.deserialize_cdr(session.sent[2][1], "std_msgs/msg/String").data == "running"
    grid = store.deserialize_cdr(session.sent[-1][1], "nav_msgs/msg/OccupancyGrid")
    assert grid.data.tolist()[0] == 0 and grid.data.tolist()[-1] == 100
    assert not any(key.startswith("swarm/") for key in keys)


def test_without_the_extra_the_mirror_names_it_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delitem(sys.modules, "sim.recording.ros2")
    monkeypatch.delattr(sim.recording, "ros2")
    for name in [n for n in sys.modules if n == "rosbags" or n.startswith("rosbags.")]:
        monkeypatch.setitem(sys.modules, name, None)
    assert mirror_main(["--namespace", "unit", "--no-multicast"]) == 2
    assert capsys.readouterr().err == (
        "swarm-ros-mirror: error: rosbags: needs the ros extra: pip install 'swarm-search[ros]'\n"
    )


def test_only_the_ros_commands_import_rosbags() -> None:
    """swarm-mission and the mirror's module load without it: it is imported on use."""
    code = (
        "import sys\n"
        "import sim.harness.cli, sim.recording.ros2_mirror, sim.recording.cli\n"
        "print('rosbags' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout  # fmt: skip
    assert out.strip() == "False"
