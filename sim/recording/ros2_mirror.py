"""``swarm-ros-mirror``: a live mission as ROS 2 messages, for zenoh-bridge-ros2dds.

It subscribes to ``swarm/NS/**`` and republishes each pose, belief, sound level and
mission phase as the CDR-encoded ROS 2 messages of ``sim.recording.ros2`` on the Zenoh
keys zenoh-bridge-ros2dds routes ROS 2 topics on (``/swarm_ros/robot_0/pose`` on
``swarm_ros/robot_0/pose``, ``/tf`` on ``tf``), so ``ros2 topic echo`` and rviz2 see the
swarm through the bridge. It never publishes under ``swarm/``. Needs the ``ros`` extra.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from collections import Counter
from typing import Any

from sim.recording.ros_extra import ros_namespace
from swarm_agent import __version__
from swarm_agent.console import (
    LEVELS,
    console_main,
    setup_logging,
    stop_on_signals,
    wait_for_stop,
)
from swarm_agent.protocol import (
    Belief,
    DropCounter,
    EdgeDecoder,
    Keys,
    Message,
    MissionState,
    ObsBatch,
    Pose,
)
from swarm_agent.transport import (
    DEFAULT_NAMESPACE,
    add_zenoh_arguments,
    fast_publisher,
    opened_session,
    payload_handler,
    zenoh_config,
)

log = logging.getLogger("ros_mirror")

MIRRORED: dict[str, type[Message]] = {
    "pose": Pose,
    "belief": Belief,
    "obs": ObsBatch,
    "mission": MissionState,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-ros-mirror",
        description=(
            "Republish a mission's poses, beliefs, sound levels and phase as CDR-encoded "
            "ROS 2 messages on the Zenoh keys zenoh-bridge-ros2dds maps ROS 2 topics to "
            "(docs/ros2.md)."
        ),
    )
    parser.add_argument(
        "--ros-namespace",
        default="swarm_ros",
        metavar="NS",
        help="the ROS namespace of the topics (default swarm_ros; not swarm)",
    )
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_zenoh_arguments(parser)
    return parser


class Mirror:
    """Decodes the swarm's messages, maps them and puts their CDR bytes (``handle``)."""

    def __init__(self, keys: Keys, session: Any, ros_namespace: str) -> None:
        from sim.recording import ros2  # noqa: PLC0415 (the optional ros extra)

        self._ros2 = ros2
        self.keys = keys
        self.session = session
        self.mapper = ros2.Ros2Mapper(ros_namespace)
        self.drops = DropCounter(log)
        self._decoders = {leaf: EdgeDecoder(t, self.drops) for leaf, t in MIRRORED.items()}
        self._publishers: dict[str, Any] = {}
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def leaf(self, key: str) -> str | None:
        """The mirrored kind of ``key``, or None (other kinds, history replies)."""
        if key == self.keys.mission:
            return "mission"
        robot = self.keys.robot_id_of(key)
        if robot is None:
            return None
        leaf = key.rsplit("/", 1)[-1]
        return leaf if leaf in MIRRORED and key == self.keys.robot(robot, leaf) else None

    def handle(self, key: str, payload: bytes) -> None:
        leaf = self.leaf(key)
        if leaf is None:
            return
        message = self._decoders[leaf].decode(key, payload)
        if message is None:
            return
        robot = getattr(message, "robot", None)
        if robot is not None and robot != self.keys.robot_id_of(key):
            self.drops.drop(key, f"robot {robot} on another robot's key")
            return
        for ros in self.mapper.map(key, message):
            data = self._ros2.serialize(self.mapper.store, ros)
            ros_key = self._ros2.zenoh_key(ros.topic)
            with self._lock:
                publisher = self._publishers.get(ros_key)
                if publisher is None:
                    publisher = self._publishers[ros_key] = fast_publisher(self.session, ros_key)
                self.counts[ros.topic] += 1
            publisher.put(data)

    def close(self) -> None:
        with self._lock:
            for publisher in self._publishers.values():
                publisher.undeclare()
            self._publishers.clear()


@console_main("swarm-ros-mirror")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "ros-mirror")
    ros_ns = ros_namespace(args.ros_namespace, needed_by="rosbags")
    keys = Keys(args.namespace or DEFAULT_NAMESPACE)
    stop = threading.Event()
    stop_on_signals(stop, log, "stopping the mirror")
    with opened_session(zenoh_config(args)) as session:
        mirror = Mirror(keys, session, ros_ns)
        subscriber = session.declare_subscriber(keys.everything, payload_handler(mirror.handle))
        log.info(
            "mirroring %s as ROS 2 topics /%s/... on Zenoh keys %s/... and tf",
            keys.everything, ros_ns, ros_ns,
        )  # fmt: skip
        wait_for_stop(stop)
        subscriber.undeclare()
        mirror.close()
    total = sum(mirror.counts.values())
    log.info(
        "%d ROS 2 messages on %d topics, %d malformed messages dropped",
        total, len(mirror.counts), mirror.drops.total,
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
