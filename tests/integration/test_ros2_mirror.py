"""``swarm-ros-mirror`` republishes a namespace's poses, beliefs, sound levels and phase as
CDR on the keys zenoh-bridge-ros2dds routes ROS 2 topics on; rosbags decodes them."""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import zenoh
from helpers import Processes, obs_fields, observer_config, script, wait_for_text

from sim.recording.ros2 import typestore
from swarm_agent.protocol import Belief, Keys, MissionState, ObsBatch, Pose, encode

TYPES = {
    "swarm_ros/robot_1/pose": "geometry_msgs/msg/PoseStamped",
    "tf": "tf2_msgs/msg/TFMessage",
    "swarm_ros/robot_1/belief": "nav_msgs/msg/OccupancyGrid",
    "swarm_ros/robot_1/spl": "std_msgs/msg/Float32",
    "swarm_ros/mission": "std_msgs/msg/String",
}


def test_the_mirror_puts_ros2_cdr_on_the_bridge_keys(
    tmp_path: Path, namespace: str, port: int
) -> None:
    keys = Keys(namespace)
    received: dict[str, bytes] = {}
    swarm_keys: list[str] = []
    lock = threading.Lock()

    def on_ros(sample: zenoh.Sample) -> None:
        with lock:
            received[str(sample.key_expr)] = bytes(sample.payload.to_bytes())

    def on_swarm(sample: zenoh.Sample) -> None:
        with lock:
            swarm_keys.append(str(sample.key_expr))

    belief = Belief(robot=1, seq=0, t=2.0, x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=1.0,
                    nx=2, ny=2, mean_db=[40.0, 45.0, 50.0, 41.0], std_db=[1.0] * 4)  # fmt: skip
    sent = [
        (keys.pose(1), encode(Pose(t=1.25, x=0.5, y=-0.25, yaw=0.0))),
        (keys.belief(1), encode(belief)),
        (keys.obs(1), encode(ObsBatch(**obs_fields(robot=1)))),
        (keys.mission, encode(MissionState(phase="running", t=0.0))),
    ]
    argv = [
        script("swarm-ros-mirror"), "--namespace", namespace, "--listen",
        f"tcp/127.0.0.1:{port}", "--no-multicast",
    ]  # fmt: skip
    with Processes(tmp_path / "logs") as procs:
        mirror = procs.spawn("swarm-ros-mirror", argv)
        assert wait_for_text(mirror.log_path, "mirroring", 30.0), mirror.describe()
        with zenoh.open(observer_config(port)) as session:
            ros = session.declare_subscriber("swarm_ros/**", on_ros)
            tf = session.declare_subscriber("tf", on_ros)
            own = session.declare_subscriber(f"{keys.prefix}/**", on_swarm)
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                for key, payload in sent:
                    session.put(key, payload)
                time.sleep(0.2)
                with lock:
                    if set(received) >= set(TYPES):
                        break
            for subscriber in (ros, tf, own):
                subscriber.undeclare()
        mirror.signal(signal.SIGINT)
        code = mirror.wait(timeout=30.0)
    assert code == 0, mirror.describe()
    assert set(received) == set(TYPES), mirror.describe()
    store = typestore()
    decoded = {key: store.deserialize_cdr(data, TYPES[key]) for key, data in received.items()}
    pose = decoded["swarm_ros/robot_1/pose"]
    assert (pose.pose.position.x, pose.pose.position.y) == (0.5, -0.25)
    assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == (1, 250_000_000)
    assert decoded["tf"].transforms[0].child_frame_id == "robot_1"
    assert decoded["swarm_ros/robot_1/belief"].data.tolist() == [0, 50, 100, 10]
    assert decoded["swarm_ros/robot_1/spl"].data == obs_fields()["spl"][-1]
    assert decoded["swarm_ros/mission"].data == "running"
    # Nothing of the mirror's lands on the swarm's own keys: only what the test put.
    assert set(swarm_keys) <= {key for key, _ in sent}
    assert "ROS 2 messages on" in mirror.log()
