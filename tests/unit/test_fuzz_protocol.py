"""Fuzzing the wire contract: whatever bytes arrive, the edge decoder returns a valid
message or drops and counts the payload with a one-line reason, and never raises.

See docs/fuzzing.md for the budget and how to run longer.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import msgspec
import pytest
from fuzzing import (
    MESSAGE_TYPE_LIST,
    any_value,
    budget,
    fields_of,
    mutated_bytes,
    one_line,
    struct_info,
    valid_messages,
)
from helpers import example_messages
from hypothesis import given
from hypothesis import strategies as st

from swarm_agent.protocol import (
    PROTOCOL_VERSION,
    Belief,
    Clock,
    DropCounter,
    EdgeDecoder,
    Message,
    MicPacket,
    ObsBatch,
    encode,
)

KEY = "swarm/fuzz/robot/3/any"
TYPES = MESSAGE_TYPE_LIST
EXAMPLES: list[Message] = example_messages()

# Lists a sender may fill with NaN on purpose (docs/protocol.md: a belief is dropped for a
# non-finite time, bound or expected source, not for its grid values).
NON_FINITE_ALLOWED: dict[type[Message], frozenset[str]] = {
    Belief: frozenset({"mean_db", "std_db"}),
}


class _Lines(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def edge_decode(message_type: type[Message], payload: bytes) -> Message | None:
    """Decode at the edge and check the drop contract: a drop is counted once and logged
    on one line that names the key; an accepted message is not counted."""
    lines = _Lines()
    logger = logging.Logger("fuzz.edge")
    logger.addHandler(lines)
    drops = DropCounter(logger, interval_s=0.0)
    message = EdgeDecoder(message_type, drops).decode(KEY, payload)
    if message is None:
        assert drops.counts == {KEY: 1}
        assert len(lines.lines) == 1
        assert one_line(lines.lines[0]), lines.lines
        assert lines.lines[0].startswith(f"dropped malformed message on {KEY}: ")
    else:
        assert type(message) is message_type
        assert drops.total == 0 and not lines.lines
        check_invariants(message)
    return message


def _floats(value: Any) -> list[float]:
    if isinstance(value, float):
        return [value]
    if isinstance(value, list | tuple):
        return [f for item in value for f in _floats(item)]
    return []


def check_invariants(message: Message) -> None:
    """What every accepted message promises its handler."""
    assert message.version == PROTOCOL_VERSION
    allowed = NON_FINITE_ALLOWED.get(type(message), frozenset())
    for name in message.__struct_fields__:
        if name not in allowed:
            values = _floats(getattr(message, name))
            assert all(math.isfinite(v) for v in values), f"{name} = {values}"
    if isinstance(message, MicPacket):
        assert len(message.amplitudes) == 4
        assert all(0 <= a <= 4095 for a in message.amplitudes)
    if isinstance(message, ObsBatch):
        assert len(message.t) == len(message.x) == len(message.y) == len(message.spl)
        assert 0 <= message.robot <= 9999
    if isinstance(message, Belief):
        assert len(message.mean_db) == len(message.std_db) == message.nx * message.ny
        assert message.x_min < message.x_max and message.y_min < message.y_max
    if isinstance(message, Clock):
        assert message.t >= 0
    # What is accepted goes out again unchanged, on the wire and (if JSON can hold it)
    # into a recording; test_fuzz_recording covers the rest.
    # (Bytes, not the structs, are compared: NaN in a belief grid is not equal to itself.)
    payload = encode(message)
    assert encode(msgspec.msgpack.decode(payload, type=type(message))) == payload
    if not any(not math.isfinite(v) for name in allowed for v in getattr(message, name)):
        text = msgspec.json.encode(message)
        assert msgspec.json.encode(msgspec.json.decode(text, type=type(message))) == text


# -- valid messages round-trip -------------------------------------------------------------


@given(valid_messages())
def test_a_valid_message_round_trips(message: Message) -> None:
    decoded = edge_decode(type(message), encode(message))
    assert decoded is not None
    assert encode(decoded) == encode(message)


# -- what arrives from the network --------------------------------------------------------


@given(st.sampled_from(TYPES), st.binary(max_size=200))
def test_random_bytes_are_dropped_or_valid(message_type: type[Message], payload: bytes) -> None:
    edge_decode(message_type, payload)


@given(st.sampled_from(TYPES), any_value())
def test_random_structures_are_dropped_or_valid(message_type: type[Message], value: Any) -> None:
    edge_decode(message_type, msgspec.msgpack.encode(value))


@pytest.mark.parametrize("message_type", TYPES, ids=lambda t: t.__name__)
@budget(0.5)
@given(st.data())
def test_nasty_field_values_are_dropped_or_valid(
    message_type: type[Message], data: st.DataObject
) -> None:
    """The right field names with NaN, infinities, huge integers, wrong-length arrays,
    unknown enum words, missing and unknown fields: every type gets its own examples."""
    fields = data.draw(fields_of(message_type, nasty=True))
    edge_decode(message_type, msgspec.msgpack.encode(fields))


@given(st.data())
def test_one_junk_field_is_dropped_or_valid(data: st.DataObject) -> None:
    """A valid message with one field replaced by any value at all."""
    message = data.draw(st.sampled_from(EXAMPLES))
    fields = msgspec.to_builtins(message)
    name = data.draw(st.sampled_from(sorted(fields)))
    fields[name] = data.draw(any_value())
    edge_decode(type(message), msgspec.msgpack.encode(fields))


@given(st.data())
def test_mutated_valid_encodings_are_dropped_or_valid(data: st.DataObject) -> None:
    message = data.draw(st.sampled_from(EXAMPLES))
    payload = data.draw(mutated_bytes(encode(message)))
    edge_decode(type(message), payload)


@given(st.sampled_from(EXAMPLES), st.sampled_from(TYPES))
def test_a_message_on_the_wrong_key_is_dropped_or_valid(
    message: Message, message_type: type[Message]
) -> None:
    decoded = edge_decode(message_type, encode(message))
    if message_type is not type(message):
        # Only a type whose required fields the other happens to carry can accept it.
        assert decoded is None or set(type(message).__struct_fields__) >= {
            f.name for f in struct_info(message_type).fields if f.required
        }


@given(st.sampled_from(EXAMPLES), st.integers(0, 3000))
def test_a_deeply_nested_unknown_field_is_ignored_or_dropped(message: Message, depth: int) -> None:
    """An unknown field is skipped, however deep; past msgspec's recursion limit the
    payload is dropped (it raised RecursionError out of the edge before)."""
    fields = msgspec.to_builtins(message)
    head = msgspec.msgpack.encode({**fields, "z": None})[:-1]  # the map without z's value
    decoded = edge_decode(type(message), head + b"\x91" * depth + b"\xc0")
    if depth < 500:
        assert decoded is not None and encode(decoded) == encode(message)
