"""A recording as a ROS 2 bag: every pose, belief, sound level and mission phase in
standard ROS 2 types (``sim.recording.ros2``), CDR-encoded, in a rosbag2 folder with
MCAP storage, written with ``rosbags`` (the ``ros`` extra), so ``ros2 bag``, rviz2 and
Foxglove read it without this package."""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Final, Literal

import msgspec
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError

from sim.recording.jsonform import JsonForm
from sim.recording.reader import RecordingError
from sim.recording.ros2 import DEFAULT_ROS_NAMESPACE, Ros2Mapper, serialize
from sim.recording.schemas import leaf_of
from sim.recording.writer import MESSAGE_ENCODING
from swarm_agent.errors import OutputError
from swarm_agent.protocol import MESSAGE_TYPES, Message

log = logging.getLogger(__name__)

BAG_VERSION: Final[Literal[8]] = (
    8  # rosbags writes 8 or 9; 8 is the older, read by more rosbag2 releases
)
MAPPED_LEAVES = frozenset({"pose", "belief", "obs", "mission"})


def raw_messages(path: Path) -> Iterator[tuple[int, str, Message]]:
    """``(log time ns, topic, message)`` of the recording's raw messages of the kinds a bag
    holds, in log-time order; raises ``RecordingError`` on a file or message it cannot read."""
    decoder = JsonForm()
    try:
        with path.open("rb") as stream:
            for _schema, channel, record in make_reader(stream).iter_messages(log_time_order=True):
                leaf = leaf_of(channel.topic)
                if channel.message_encoding != MESSAGE_ENCODING or leaf not in MAPPED_LEAVES:
                    continue  # Foxglove channels, liveliness, kinds with no ROS message
                message = decoder.decode(record.data, MESSAGE_TYPES[leaf])
                yield record.log_time, channel.topic, message
    except (OSError, msgspec.DecodeError, msgspec.ValidationError) as error:
        raise RecordingError(f"{path}: {error}") from None
    except RecordingError:
        raise
    except Exception as error:  # mcap raises its own errors for a broken file
        raise RecordingError(f"{path}: not a readable MCAP file ({error})") from None


def export_rosbag2(
    recording: Path, out: Path, namespace: str = DEFAULT_ROS_NAMESPACE
) -> Counter[str]:
    """Write the bag folder ``out`` (it must not exist) from ``recording``; the messages
    per ROS topic. Each message's bag time is the recording's log time of its source.

    Raises ``RecordingError`` for an unreadable recording (``out`` is removed then) and
    ``FileExistsError`` when ``out`` exists."""
    if out.exists():
        raise FileExistsError(17, "exists already (a bag is never overwritten)", str(out))
    mapper = Ros2Mapper(namespace)
    counts: Counter[str] = Counter()
    writer = Writer(out, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    connections: dict[str, Any] = {}
    try:
        writer.open()
        for log_time, topic, message in raw_messages(recording):
            for ros in mapper.map(topic, message):
                connection = connections.get(ros.topic)
                if connection is None:
                    connection = connections[ros.topic] = writer.add_connection(
                        ros.topic, ros.msgtype, typestore=mapper.store
                    )
                writer.write(connection, log_time, serialize(mapper.store, ros))
                counts[ros.topic] += 1
    except BaseException as error:  # a bad recording, the writer, a full disk, Ctrl-C
        writer.abort()
        _remove(out)  # no half bag left behind
        if isinstance(error, WriterError):
            raise OutputError(f"cannot write {out}: {error}") from None
        raise
    writer.close()
    log.debug("%s -> %s: %d messages", recording, out, sum(counts.values()))
    return counts


def _remove(folder: Path) -> None:
    """The half-written bag folder of a failed export (only files rosbags wrote there)."""
    if not folder.is_dir():
        return
    for child in folder.iterdir():
        child.unlink(missing_ok=True)
    folder.rmdir()
