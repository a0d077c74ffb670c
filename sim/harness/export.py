"""``swarm-mission export --rosbag2 OUT SOURCE``: recordings as ROS 2 bags.

SOURCE is one recording (OUT is then its bag folder) or a run or campaign folder (every
``recording.mcap`` under it becomes a bag at OUT/the recording's folder, relative to
SOURCE). ``rosbags`` comes with the ``ros`` extra; without it this is one line naming it.
"""

from __future__ import annotations

import argparse
import logging
from collections import Counter
from pathlib import Path
from typing import Any

from sim.recording.reader import RecordingError
from sim.recording.ros_extra import ros_namespace
from swarm_agent.console import LEVELS
from swarm_agent.errors import ConfigError

log = logging.getLogger("swarm_mission")

RECORDING_NAME = "recording.mcap"


def add_export_parser(commands: Any) -> None:
    export = commands.add_parser(
        "export",
        help="turn recordings into ROS 2 bags (standard message types, CDR, MCAP storage)",
        description=(
            "Write SOURCE (a recording, or a run or campaign folder: every recording.mcap "
            "under it) as ROS 2 bags: poses (geometry_msgs/PoseStamped and /tf), beliefs "
            "(nav_msgs/OccupancyGrid), sound levels (std_msgs/Float32) and the mission "
            "phase (std_msgs/String); docs/ros2.md."
        ),
    )
    export.set_defaults(func=export_command)
    export.add_argument(
        "--rosbag2",
        type=Path,
        required=True,
        metavar="OUT",
        help="the bag folder (SOURCE a file) or the folder of the bags (SOURCE a folder); "
        "a bag folder must not exist",
    )
    export.add_argument("source", type=Path, metavar="SOURCE", help="recording or folder")
    export.add_argument(
        "--ros-namespace",
        default="swarm_ros",
        metavar="NS",
        help="the ROS namespace of the topics (default swarm_ros; not swarm, see docs/ros2.md)",
    )
    export.add_argument("--log-level", choices=LEVELS, default="info")


def plan(source: Path, out: Path) -> list[tuple[Path, Path]]:
    """``(recording, bag folder)`` pairs; raises ``ConfigError`` for a missing source, a
    folder without recordings or a bag folder that exists."""
    if source.is_file():
        pairs = [(source, out)]
    elif source.is_dir():
        recordings = sorted(source.rglob(RECORDING_NAME))
        if not recordings:
            raise ConfigError("SOURCE", f"{source}: no {RECORDING_NAME} under it")
        pairs = [(r, out / r.parent.relative_to(source)) for r in recordings]
    else:
        raise ConfigError("SOURCE", f"{source}: no such file or folder")
    for _, bag in pairs:
        if bag.exists():
            raise ConfigError("--rosbag2", f"{bag} exists already (a bag is never overwritten)")
    return pairs


def export_command(args: argparse.Namespace) -> int:
    namespace = ros_namespace(args.ros_namespace, needed_by="--rosbag2")
    from sim.recording import ros2bag  # noqa: PLC0415 (the optional ros extra, there now)

    pairs = plan(args.source, args.rosbag2)
    for recording, bag in pairs:
        bag.parent.mkdir(parents=True, exist_ok=True)
        try:
            counts = ros2bag.export_rosbag2(recording, bag, namespace)
        except RecordingError as error:
            raise ConfigError("SOURCE", str(error)) from None
        log.info("%s -> %s: %d messages", recording, bag, sum(counts.values()))
        for line in count_lines(bag, counts):
            print(line)
    return 0


def count_lines(bag: Path, counts: Counter[str]) -> list[str]:
    """Where the bag went and its messages per topic."""
    width = max((len(topic) for topic in counts), default=5)
    lines = [f"bag: {bag}", f"{'topic':<{width}}  messages"]
    lines += [f"{topic:<{width}}  {counts[topic]}" for topic in sorted(counts)]
    lines.append("")
    return lines
