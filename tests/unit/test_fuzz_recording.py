"""Fuzzing recordings: whatever payloads the recorder is handed, the file it writes reads
back, message for message; whatever file the reader is handed, it raises only
``RecordingError``. See docs/fuzzing.md."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import pytest
from fuzzing import budget, mutated_bytes, valid_messages
from helpers import example_messages
from hypothesis import given
from hypothesis import strategies as st
from mcap.writer import CompressionType

from sim.recording.reader import RecordingError, read_recording
from sim.recording.writer import RecordingWriter
from swarm_agent.protocol import MESSAGE_TYPES, DropCounter, Keys, Message, encode

KEYS = Keys("fuzz")
TOPICS = sorted(MESSAGE_TYPES)
_quiet = logging.Logger("fuzz.recording")
_quiet.addHandler(logging.NullHandler())


def _key(topic: str, robot: int = 1) -> str:
    key = getattr(KEYS, topic)
    return str(key(robot) if callable(key) else key)


def _topic_of(message: Message) -> str:
    return next(topic for topic, t in MESSAGE_TYPES.items() if t is type(message))


def _recording(items: list[tuple[str, bytes]], compression: CompressionType) -> bytes:
    stream = io.BytesIO()
    writer = RecordingWriter(stream, drops=DropCounter(_quiet), compression=compression)
    for i, (key, payload) in enumerate(items):
        writer.write(key, 1_000 + i, payload)
    writer.finish()
    return stream.getvalue()


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz-recording") / "recording.mcap"


_payload = st.one_of(
    valid_messages().map(lambda m: (_key(_topic_of(m)), encode(m))),
    st.tuples(st.sampled_from(TOPICS).map(_key), st.binary(max_size=40)),
    st.sampled_from(example_messages()).flatmap(
        lambda m: st.tuples(st.just(_key(_topic_of(m))), mutated_bytes(encode(m)))
    ),
)


@budget(0.3)
@given(st.lists(_payload, max_size=6))
def test_what_the_writer_accepts_reads_back(scratch: Path, items: list[tuple[str, bytes]]) -> None:
    stream = io.BytesIO()
    writer = RecordingWriter(stream, drops=DropCounter(_quiet), compression=CompressionType.NONE)
    written = [writer.write(key, 1_000 + i, payload) for i, (key, payload) in enumerate(items)]
    writer.finish()
    scratch.write_bytes(stream.getvalue())
    recording = read_recording(scratch)
    assert recording.decoded == sum(written) == writer.messages
    assert recording.counts == writer.counts


_VALID = _recording(
    [(_key(_topic_of(m)), encode(m)) for m in example_messages()], CompressionType.NONE
)
_VALID_ZSTD = _recording(
    [(_key(_topic_of(m)), encode(m)) for m in example_messages()], CompressionType.ZSTD
)


@pytest.mark.parametrize("data", [_VALID, _VALID_ZSTD], ids=["plain", "zstd"])
def test_the_files_mutated_below_read(scratch: Path, data: bytes) -> None:
    scratch.write_bytes(data)
    assert read_recording(scratch).decoded == len(example_messages())


@budget(0.5)
@given(st.sampled_from((_VALID, _VALID_ZSTD)).flatmap(mutated_bytes) | st.binary(max_size=300))
def test_a_broken_file_is_a_recording_error(scratch: Path, data: bytes) -> None:
    scratch.write_bytes(data)
    try:
        recording = read_recording(scratch)
    except RecordingError as error:
        assert str(error)
    else:
        assert recording.decoded == sum(recording.counts.values())
