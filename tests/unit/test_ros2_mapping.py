"""The swarm's messages as standard ROS 2 messages (``sim.recording.ros2``): types, values,
the occupancy scaling, CDR that decodes with rosbags, and the ROS namespace rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import example_messages, obs_fields

from sim.recording.ros2 import (
    FLOAT32,
    OCCUPANCY_GRID,
    POSE_STAMPED,
    STRING,
    TF_MESSAGE,
    Ros2Mapper,
    check_ros_namespace,
    occupancy,
    serialize,
    zenoh_key,
)
from swarm_agent.protocol import Belief, MissionState, ObsBatch, Pose


def _belief(**overrides: object) -> Belief:
    fields: dict[str, object] = {
        "robot": 1,
        "seq": 0,
        "t": 6.25,
        "x_min": -1.0,
        "x_max": 1.0,
        "y_min": -1.0,
        "y_max": 1.0,
        "nx": 3,
        "ny": 3,
        "mean_db": [40.0, 41.0, 42.0, 43.0, 44.0, 45.0, 46.0, 47.0, 50.0],
        "std_db": [1.0] * 9,
    }
    fields.update(overrides)
    return Belief(**fields)  # type: ignore[arg-type]


def test_a_pose_is_a_pose_stamped_in_world_and_a_transform_to_its_robot() -> None:
    mapper = Ros2Mapper()
    pose = Pose(t=12.75, x=0.31, y=-0.22, yaw=2.0)
    stamped, tf = mapper.map("/swarm/robot/3/pose", pose)
    assert (stamped.topic, stamped.msgtype) == ("/swarm_ros/robot_3/pose", POSE_STAMPED)
    assert (tf.topic, tf.msgtype) == ("/tf", TF_MESSAGE)
    header = stamped.message.header
    assert (header.frame_id, header.stamp.sec, header.stamp.nanosec) == ("world", 12, 750_000_000)
    position, orientation = stamped.message.pose.position, stamped.message.pose.orientation
    assert (position.x, position.y, position.z) == (0.31, -0.22, 0.0)
    assert 2 * math.atan2(orientation.z, orientation.w) == pytest.approx(2.0)
    (transform,) = tf.message.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ("world", "robot_3")
    assert (transform.transform.translation.x, transform.transform.translation.y) == (0.31, -0.22)
    assert transform.transform.rotation == orientation


@pytest.mark.parametrize("topic", ["/swarm/robot/3/pose", "swarm/lab/robot/3/pose"])
def test_topics_of_either_recording_form_and_live_keys_map_alike(topic: str) -> None:
    (stamped, _) = Ros2Mapper("lab_ros").map(topic, Pose(t=0.0, x=0.0, y=0.0, yaw=0.0))
    assert stamped.topic == "/lab_ros/robot_3/pose"


def test_every_message_serializes_to_cdr_that_rosbags_decodes() -> None:
    mapper = Ros2Mapper()
    topics = {Pose: "/swarm/robot/2/pose", ObsBatch: "/swarm/robot/2/obs"}
    mapped = []
    for message in example_messages():
        topic = topics.get(type(message), "/swarm/mission")
        if isinstance(message, Belief):
            topic = "/swarm/robot/1/belief"
        mapped += mapper.map(topic, message)
    kinds = {POSE_STAMPED, TF_MESSAGE, OCCUPANCY_GRID, FLOAT32, STRING}
    assert {m.msgtype for m in mapped} == kinds
    for ros in mapped:
        data = serialize(mapper.store, ros)
        assert data[:4] == b"\x00\x01\x00\x00"  # CDR little-endian encapsulation header
        back = mapper.store.deserialize_cdr(data, ros.msgtype)
        assert back.__msgtype__ == ros.msgtype


def test_a_belief_is_an_occupancy_grid_of_its_mean_scaled_to_0_100() -> None:
    belief = _belief()
    grid = Ros2Mapper().map("/swarm/robot/1/belief", belief)[0]
    assert (grid.topic, grid.msgtype) == ("/swarm_ros/robot_1/belief", OCCUPANCY_GRID)
    info = grid.message.info
    assert (info.width, info.height, info.resolution) == (3, 3, 1.0)
    # Cells are centred on the grid points: the first cell's corner half a cell lower.
    assert (info.origin.position.x, info.origin.position.y) == (-1.5, -1.5)
    assert grid.message.header.frame_id == "world"
    # min 40 -> 0, max 50 -> 100, row-major with x fastest, as the belief's own layout.
    assert grid.message.data.tolist() == [0, 10, 20, 30, 40, 50, 60, 70, 100]
    assert grid.message.data.dtype == np.int8


def test_nan_is_unknown_and_a_flat_belief_is_all_zero() -> None:
    _, _, _, data = occupancy(_belief(mean_db=[math.nan, 40.0, 45.0, 50.0] + [40.0] * 5))
    assert data.tolist()[:4] == [-1, 0, 50, 100]
    _, _, _, flat = occupancy(_belief(mean_db=[42.0] * 9))
    assert flat.tolist() == [0] * 9


def test_a_grid_of_oblong_cells_is_resampled_onto_square_ones() -> None:
    # 2 x 3 points over 2 m x 2 m: 2 m apart in x, 1 m in y -> 1 m cells, 3 x 3 of them,
    # each with its nearest point's value.
    belief = _belief(nx=2, ny=3, mean_db=[40.0, 50.0, 42.0, 48.0, 44.0, 46.0], std_db=[1.0] * 6)
    resolution, width, height, data = occupancy(belief)
    assert (resolution, width, height) == (1.0, 3, 3)
    values = data.reshape(height, width)
    assert values[:, 0].tolist() == [0, 20, 40]  # x = -1: the points of column 0
    assert values[:, 2].tolist() == [100, 80, 60]  # x = +1: the points of column 1


def test_an_obs_batch_is_one_float32_per_sample_and_a_phase_one_string() -> None:
    mapper = Ros2Mapper()
    batch = ObsBatch(**obs_fields(robot=2))
    spl = mapper.map("/swarm/robot/2/obs", batch)
    assert [(m.topic, m.msgtype) for m in spl] == [("/swarm_ros/robot_2/spl", FLOAT32)] * 3
    assert [m.message.data for m in spl] == batch.spl
    assert mapper.map("/swarm/robot/2/obs", ObsBatch(**obs_fields(t=[], x=[], y=[], spl=[]))) == []
    (phase,) = mapper.map("/swarm/mission", MissionState(phase="found", t=3.0, who=1))
    assert (phase.topic, phase.msgtype) == ("/swarm_ros/mission", STRING)
    assert phase.message.data == "found"


def test_other_kinds_have_no_ros_message() -> None:
    mapper = Ros2Mapper()
    mapped = {
        type(m).__name__
        for m in example_messages()
        if mapper.map("/swarm/robot/0/cmd", m) or mapper.map("/swarm/clock", m)
    }
    assert mapped == set()


def test_the_ros_namespace_is_ros_tokens_and_never_swarm() -> None:
    assert check_ros_namespace("/lab_ros/") == "lab_ros"
    assert check_ros_namespace("lab/run_1") == "lab/run_1"
    for bad in ("swarm", "/swarm/x", "1lab", "lab-ros", "", "a//b"):
        with pytest.raises(ValueError):
            check_ros_namespace(bad)
    with pytest.raises(ValueError, match="zenoh-bridge-ros2dds"):
        Ros2Mapper("swarm")


def test_the_bridge_routes_a_ros_topic_on_its_name_without_the_slash() -> None:
    assert zenoh_key("/swarm_ros/robot_0/pose") == "swarm_ros/robot_0/pose"
    assert zenoh_key("/tf") == "tf"
