"""Reading a recording back: every message decoded into its protocol type again.

Both forms of recording read alike: older ones (topics with the namespace,
``swarm/NS/robot/2/pose``, tuples as arrays, None as null) and newer ones (topics
``/swarm/robot/2/pose``, the namespace in the metadata, ``jsonform``). The Foxglove
channels (protobuf, schemas ``foxglove.*``) are derived from the raw ones: they are
counted in ``foxglove`` and not decoded.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
from mcap.reader import make_reader

from sim.recording.jsonform import JsonForm
from sim.recording.schemas import LIVELINESS_LEAF, leaf_of, robot_of
from sim.recording.writer import MESSAGE_ENCODING, METADATA_NAME
from swarm_agent.errors import SwarmSearchError
from swarm_agent.protocol import KEY_ROOT, MESSAGE_TYPES, Belief, Message, MissionState, Pose

FOXGLOVE_ENCODING = "protobuf"
FOXGLOVE_SCHEMA_PREFIX = "foxglove."


class RecordingError(SwarmSearchError, ValueError):
    """The file is not a recording this package can read."""


@dataclass
class Recording:
    """What a recording holds, by kind; every message was decoded with its type."""

    path: Path
    metadata: dict[str, str] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)
    schemas: dict[str, str] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    poses: dict[int, list[Pose]] = field(default_factory=lambda: defaultdict(list))
    beliefs: dict[int, list[Belief]] = field(default_factory=lambda: defaultdict(list))
    missions: list[MissionState] = field(default_factory=list)
    liveliness: list[tuple[int, str, str]] = field(default_factory=list)  # (ns, key, kind)
    decoded: int = 0
    foxglove: Counter[str] = field(default_factory=Counter)  # derived messages per topic

    @property
    def namespace(self) -> str:
        if "namespace" in self.metadata:
            return self.metadata["namespace"]
        for topic in self.counts:  # an older recording: swarm/NS/...
            parts = topic.split("/")
            if len(parts) > 2 and parts[0] == KEY_ROOT:
                return parts[1]
        return "?"

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.counts else 0.0

    @property
    def robots(self) -> list[int]:
        return sorted({r for r in map(robot_of, self.counts) if r is not None})

    @property
    def final(self) -> MissionState | None:
        """The first final mission state (found, timeout, aborted), else the last state."""
        for state in self.missions:
            if state.phase in ("found", "timeout", "aborted"):
                return state
        return self.missions[-1] if self.missions else None


def read_recording(path: Path) -> Recording:
    """Read and decode every message of ``path``; raises ``RecordingError`` on a bad one."""
    recording = Recording(path)
    decoder = JsonForm()
    try:
        with path.open("rb") as stream:
            reader = make_reader(stream)
            for record in reader.iter_metadata():
                if record.name == METADATA_NAME:
                    recording.metadata.update(record.metadata)
            first = True
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                topic = channel.topic
                if first:
                    recording.start_ns = message.log_time
                    first = False
                recording.end_ns = message.log_time
                if _derived(schema.name if schema else "", channel.message_encoding):
                    recording.foxglove[topic] += 1
                    continue
                recording.counts[topic] += 1
                recording.schemas[topic] = schema.name if schema else ""
                if channel.message_encoding != MESSAGE_ENCODING:
                    raise RecordingError(f"{topic}: encoding {channel.message_encoding!r}")
                _decode(recording, decoder, topic, message.log_time, message.data)
    except (OSError, msgspec.DecodeError, msgspec.ValidationError) as error:
        raise RecordingError(f"{path}: {error}") from None
    except Exception as error:  # mcap raises its own errors for a broken file
        if isinstance(error, RecordingError):
            raise
        raise RecordingError(f"{path}: not a readable MCAP file ({error})") from None
    return recording


def _derived(schema_name: str, encoding: str) -> bool:
    """A Foxglove channel, made from the raw ones: nothing of its own to decode."""
    return encoding == FOXGLOVE_ENCODING and schema_name.startswith(FOXGLOVE_SCHEMA_PREFIX)


def _decode(
    recording: Recording, decoder: JsonForm, topic: str, log_time: int, data: bytes
) -> None:
    leaf = leaf_of(topic)
    if leaf == LIVELINESS_LEAF:
        recording.liveliness.append((log_time, topic, str(json.loads(data)["kind"])))
        recording.decoded += 1
        return
    message_type = MESSAGE_TYPES.get(leaf)
    if message_type is None:
        raise RecordingError(f"{topic}: no message type for this topic")
    message: Message = decoder.decode(data, message_type)
    recording.decoded += 1
    if isinstance(message, Pose):
        robot = robot_of(topic)
        if robot is not None:
            recording.poses[robot].append(message)
    elif isinstance(message, Belief):
        recording.beliefs[message.robot].append(message)
    elif isinstance(message, MissionState):
        recording.missions.append(message)
