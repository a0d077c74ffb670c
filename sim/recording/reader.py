"""Reading a recording back: every message decoded into its protocol type again."""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
from mcap.reader import make_reader

from sim.recording.schemas import LIVELINESS_LEAF, leaf_of
from sim.recording.writer import MESSAGE_ENCODING, METADATA_NAME
from swarm_agent.errors import SwarmSearchError
from swarm_agent.protocol import MESSAGE_TYPES, Belief, Keys, Message, MissionState, Pose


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

    @property
    def namespace(self) -> str:
        if "namespace" in self.metadata:
            return self.metadata["namespace"]
        for topic in self.counts:
            parts = topic.split("/")
            if len(parts) > 2:
                return parts[1]
        return "?"

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.counts else 0.0

    @property
    def robots(self) -> list[int]:
        keys = Keys(self.namespace) if self.namespace != "?" else None
        ids = set()
        for topic in self.counts:
            robot = keys.robot_id_of(topic) if keys else None
            if robot is not None:
                ids.add(robot)
        return sorted(ids)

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
    decoders = {leaf: msgspec.json.Decoder(t) for leaf, t in MESSAGE_TYPES.items()}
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
                recording.counts[topic] += 1
                recording.schemas[topic] = schema.name if schema else ""
                if channel.message_encoding != MESSAGE_ENCODING:
                    raise RecordingError(f"{topic}: encoding {channel.message_encoding!r}")
                _decode(recording, decoders, topic, message.log_time, message.data)
    except (OSError, msgspec.DecodeError, msgspec.ValidationError) as error:
        raise RecordingError(f"{path}: {error}") from None
    except Exception as error:  # mcap raises its own errors for a broken file
        if isinstance(error, RecordingError):
            raise
        raise RecordingError(f"{path}: not a readable MCAP file ({error})") from None
    return recording


def _decode(
    recording: Recording,
    decoders: dict[str, msgspec.json.Decoder[Any]],
    topic: str,
    log_time: int,
    data: bytes,
) -> None:
    leaf = leaf_of(topic)
    if leaf == LIVELINESS_LEAF:
        recording.liveliness.append((log_time, topic, str(json.loads(data)["kind"])))
        recording.decoded += 1
        return
    decoder = decoders.get(leaf)
    if decoder is None:
        raise RecordingError(f"{topic}: no message type for this topic")
    message: Message = decoder.decode(data)
    recording.decoded += 1
    if isinstance(message, Pose):
        robot = _robot(topic)
        if robot is not None:
            recording.poses[robot].append(message)
    elif isinstance(message, Belief):
        recording.beliefs[message.robot].append(message)
    elif isinstance(message, MissionState):
        recording.missions.append(message)


def _robot(topic: str) -> int | None:
    parts = topic.split("/")
    if len(parts) >= 5 and parts[2] == "robot" and parts[3].isdigit():
        return int(parts[3])
    return None
