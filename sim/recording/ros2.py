"""The swarm's messages as standard ROS 2 messages: what a bag export and a live mirror send.

Sans-IO: ``Ros2Mapper.map(topic, message)`` takes one decoded protocol message and the
topic (or key) it came on and returns the ROS 2 messages it becomes, as
``(ros topic, ros type, message)`` with the message a ``rosbags`` typestore object, so
``serialize`` turns it into CDR bytes that any ROS 2 node reads. Needs the ``ros`` extra
(``rosbags``); nothing else of ROS.

| swarm message | ROS 2 topic | ROS 2 type |
|---|---|---|
| ``robot/N/pose`` | ``/NS/robot_N/pose`` | ``geometry_msgs/msg/PoseStamped`` in ``world`` |
| ``robot/N/pose`` | ``/tf`` | ``tf2_msgs/msg/TFMessage``, ``world`` -> ``robot_N`` |
| ``robot/N/belief`` | ``/NS/robot_N/belief`` | ``nav_msgs/msg/OccupancyGrid``, mean dB as 0..100 |
| ``robot/N/obs`` | ``/NS/robot_N/spl`` | ``std_msgs/msg/Float32``, one per sample (dB) |
| ``mission`` | ``/NS/mission`` | ``std_msgs/msg/String``, the phase |

Header stamps are the message's own mission time ``t`` (so a lab run on the wall clock
has real epoch stamps, a simulated one stamps from 0); ``Float32`` and ``String`` have
no header.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from sim.recording.schemas import leaf_of, robot_of
from swarm_agent.protocol import Belief, Message, MissionState, ObsBatch, Pose

DEFAULT_ROS_NAMESPACE = "swarm_ros"
WORLD_FRAME = "world"
TF_TOPIC = "/tf"
STORE = Stores.ROS2_HUMBLE

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
FLOAT32 = "std_msgs/msg/Float32"
STRING = "std_msgs/msg/String"

OCCUPANCY_UNKNOWN = -1  # a NaN mean: ROS's "unknown" cell
OCCUPANCY_MAX = 100

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
# zenoh-bridge-ros2dds routes ROS topic /a/b on Zenoh key a/b: a ROS namespace "swarm"
# would put the mirror's CDR messages on our own keys (swarm/NS/...).
RESERVED_FIRST_TOKEN = "swarm"


@dataclass(frozen=True)
class RosMessage:
    """One ROS 2 message to write or publish."""

    topic: str
    msgtype: str
    message: Any


def check_ros_namespace(namespace: str) -> str:
    """``namespace`` as ROS name tokens (``a`` or ``a/b``, no leading or trailing ``/``);
    raises ``ValueError`` with the reason when it is not one, or starts with ``swarm``."""
    tokens = namespace.strip("/").split("/")
    if not all(_NAME.fullmatch(token) for token in tokens):
        raise ValueError(
            f"{namespace!r} is not a ROS namespace (tokens of letters, digits and _, "
            "not starting with a digit, separated by /)"
        )
    if tokens[0] == RESERVED_FIRST_TOKEN:
        raise ValueError(
            f"{namespace!r}: zenoh-bridge-ros2dds maps ROS topic /swarm/... onto Zenoh key "
            "swarm/..., the swarm's own keys; choose another (default swarm_ros)"
        )
    return "/".join(tokens)


def zenoh_key(ros_topic: str) -> str:
    """The Zenoh key zenoh-bridge-ros2dds (without a namespace of its own) routes a ROS 2
    topic on: the topic without its leading ``/``."""
    return ros_topic.lstrip("/")


def typestore() -> Typestore:
    """The ROS 2 message definitions the export and mirror use (Humble's)."""
    return get_typestore(STORE)


def serialize(store: Typestore, ros_message: RosMessage) -> bytes:
    """CDR bytes, the 4-byte encapsulation header first, as ROS 2 and the bridge carry them."""
    return bytes(store.serialize_cdr(ros_message.message, ros_message.msgtype))


class Ros2Mapper:
    """Turns decoded swarm messages into ROS 2 messages (``map``), one topic layout."""

    def __init__(self, namespace: str = DEFAULT_ROS_NAMESPACE, store: Typestore | None = None):
        self.namespace = check_ros_namespace(namespace)
        self.store = store or typestore()
        self._types = self.store.types

    def topic(self, name: str, robot: int | None = None) -> str:
        """``/NS/robot_N/name``, or ``/NS/name`` without a robot."""
        middle = f"/robot_{robot}" if robot is not None else ""
        return f"/{self.namespace}{middle}/{name}"

    def map(self, topic: str, message: Message) -> list[RosMessage]:
        """The ROS 2 messages of one swarm message; ``[]`` for a kind that has none."""
        leaf = leaf_of(topic)
        robot = robot_of(topic)
        if isinstance(message, Pose) and leaf == "pose" and robot is not None:
            return self.pose(robot, message)
        if isinstance(message, Belief) and leaf == "belief":
            return [self.belief(message)]
        if isinstance(message, ObsBatch) and leaf == "obs":
            return self.spl(message)
        if isinstance(message, MissionState) and leaf == "mission":
            return [self.phase(message)]
        return []

    # -- the message kinds -------------------------------------------------------------

    def _header(self, t: float) -> Any:
        sec = math.floor(t)
        nanosec = min(round((t - sec) * 1e9), 999_999_999)
        stamp = self._types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
        return self._types["std_msgs/msg/Header"](stamp=stamp, frame_id=WORLD_FRAME)

    def _quaternion(self, yaw: float) -> Any:
        return self._types["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )

    def pose(self, robot: int, pose: Pose) -> list[RosMessage]:
        """A ``PoseStamped`` in ``world`` and the ``/tf`` transform ``world`` -> ``robot_N``."""
        t = self._types
        header = self._header(pose.t)
        stamped = t[POSE_STAMPED](
            header=header,
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=pose.x, y=pose.y, z=0.0),
                orientation=self._quaternion(pose.yaw),
            ),
        )
        transform = t["geometry_msgs/msg/TransformStamped"](
            header=header,
            child_frame_id=f"robot_{robot}",
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=pose.x, y=pose.y, z=0.0),
                rotation=self._quaternion(pose.yaw),
            ),
        )
        return [
            RosMessage(self.topic("pose", robot), POSE_STAMPED, stamped),
            RosMessage(TF_TOPIC, TF_MESSAGE, t[TF_MESSAGE](transforms=[transform])),
        ]

    def belief(self, belief: Belief) -> RosMessage:
        """An ``OccupancyGrid``: one square cell centred on each grid point (see
        ``occupancy``), the posterior mean scaled to 0..100 over this grid's min..max."""
        t = self._types
        resolution, width, height, data = occupancy(belief)
        origin = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](
                x=belief.x_min - resolution / 2, y=belief.y_min - resolution / 2, z=0.0
            ),
            orientation=self._quaternion(0.0),
        )
        info = t["nav_msgs/msg/MapMetaData"](
            map_load_time=self._header(belief.t).stamp,
            resolution=resolution,
            width=width,
            height=height,
            origin=origin,
        )
        grid = t[OCCUPANCY_GRID](header=self._header(belief.t), info=info, data=data)
        return RosMessage(self.topic("belief", belief.robot), OCCUPANCY_GRID, grid)

    def phase(self, state: MissionState) -> RosMessage:
        """The mission phase as a ``String`` (``waiting``, ``running``, ``found``...)."""
        return RosMessage(self.topic("mission"), STRING, self._types[STRING](data=state.phase))

    def spl(self, batch: ObsBatch) -> list[RosMessage]:
        """One ``Float32`` per sample: its filtered sound level in dB."""
        topic = self.topic("spl", batch.robot)
        return [RosMessage(topic, FLOAT32, self._types[FLOAT32](data=value)) for value in batch.spl]


def occupancy(belief: Belief) -> tuple[float, int, int, np.ndarray]:
    """``(resolution, width, height, data)`` of a belief's occupancy grid.

    The belief's points are ``dx`` apart in x and ``dy`` in y; ``OccupancyGrid`` cells are
    square. With ``dx == dy`` (a square arena and grid, the default) each point is one
    cell. Otherwise the cells are ``min(dx, dy)`` across and each takes the nearest
    point's value, so the grid covers the same bounds with more cells along one axis.
    Values: ``round(100 * (mean - min) / (max - min))`` over this grid's finite means
    (0 everywhere if they are all equal), -1 (unknown) for NaN.
    """
    dx = (belief.x_max - belief.x_min) / (belief.nx - 1)
    dy = (belief.y_max - belief.y_min) / (belief.ny - 1)
    mean = np.asarray(belief.mean_db, dtype=np.float64).reshape(belief.ny, belief.nx)
    if math.isclose(dx, dy, rel_tol=1e-9):
        resolution = dx
    else:
        resolution = min(dx, dy)
        width = round((belief.x_max - belief.x_min) / resolution) + 1
        height = round((belief.y_max - belief.y_min) / resolution) + 1
        ix = np.clip(np.rint(np.arange(width) * resolution / dx).astype(int), 0, belief.nx - 1)
        iy = np.clip(np.rint(np.arange(height) * resolution / dy).astype(int), 0, belief.ny - 1)
        mean = mean[np.ix_(iy, ix)]
    finite = np.isfinite(mean)
    data = np.full(mean.shape, OCCUPANCY_UNKNOWN, dtype=np.int8)
    if finite.any():
        low, high = float(mean[finite].min()), float(mean[finite].max())
        span = high - low
        scaled = (mean - low) / span * OCCUPANCY_MAX if span > 0 else np.zeros_like(mean)
        data[finite] = np.rint(scaled[finite]).astype(np.int8)
    height, width = mean.shape
    return resolution, width, height, data.reshape(-1)
