"""Fuzzing the e-puck2 packets, both directions, as TCP delivers them (in any chunks):
the parsers return a packet, ask for more bytes, or raise ``ProtocolError``, and nothing
else; valid packets round-trip. See docs/fuzzing.md."""

from __future__ import annotations

import itertools

from fuzzing import mutated_bytes
from hypothesis import given
from hypothesis import strategies as st

from bridges.epuck.protocol import (
    COMMAND_SIZE,
    HEADER_IMAGE,
    HEADER_SENSORS,
    IMAGE_SIZE,
    SENSORS_SIZE,
    Command,
    ProtocolError,
    Reply,
    ReplyReader,
    Sensors,
    decode_command,
    decode_sensors,
    encode_command,
    encode_sensors,
)
from sim.fake_epuck.robot import CommandReader
from swarm_agent.epuck import MAX_STEPS_PER_S, twist_to_steps

_wheel = st.integers(-MAX_STEPS_PER_S, MAX_STEPS_PER_S)
_byte = st.integers(0, 255)
_finite = st.floats(allow_nan=False, allow_infinity=False)
commands = st.builds(
    Command,
    left=_wheel,
    right=_wheel,
    sensors=st.booleans(),
    image=st.booleans(),
    calibrate_proximity=st.booleans(),
    step_positions=st.booleans(),
    leds=_byte,
    rgb=st.tuples(*[st.integers(0, 100)] * 12),
    sound=_byte,
)
_u16, _i16 = st.integers(0, 65535), st.integers(-32768, 32767)
sensors = st.builds(
    Sensors,
    microphones=st.tuples(*[st.integers(0, 4095)] * 4),
    proximity=st.tuples(*[_u16] * 8),
    ambient=st.tuples(*[_u16] * 8),
    battery_raw=_u16,
    accelerometer=st.tuples(_i16, _i16, _i16),
    gyro=st.tuples(_i16, _i16, _i16),
    tof_mm=_u16,
    encoders=st.tuples(_i16, _i16),
    selector=_byte,
    button=_byte,
)


@st.composite
def chunked(draw: st.DrawFn, data: bytes) -> list[bytes]:
    """``data`` cut at random places, empty chunks included."""
    cuts = sorted(draw(st.lists(st.integers(0, len(data)), max_size=8)))
    bounds = [0, *cuts, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(bounds)]


# -- commands (the robot's side) -------------------------------------------------------------


@given(commands)
def test_a_command_round_trips(command: Command) -> None:
    packet = encode_command(command)
    assert len(packet) == COMMAND_SIZE
    assert decode_command(packet) == command


@given(st.binary(max_size=2 * COMMAND_SIZE))
def test_random_bytes_are_a_command_or_a_protocol_error(packet: bytes) -> None:
    try:
        command = decode_command(packet)
    except ProtocolError as error:
        assert str(error)
        return
    assert len(packet) == COMMAND_SIZE and packet[0] == 0x80
    assert -32768 <= command.left <= 32767 and -32768 <= command.right <= 32767
    assert len(command.rgb) == 12


@given(st.lists(commands, max_size=5).flatmap(
    lambda cs: st.tuples(st.just(cs), chunked(b"".join(map(encode_command, cs))))
))  # fmt: skip
def test_the_fake_robot_cuts_commands_out_of_any_chunks(
    case: tuple[list[Command], list[bytes]],
) -> None:
    sent, chunks = case
    reader = CommandReader()
    received = [command for chunk in chunks for command in reader.feed(chunk)]
    assert received == sent
    assert reader.pending == 0


@given(st.lists(commands, min_size=1, max_size=3).flatmap(
    lambda cs: mutated_bytes(b"".join(map(encode_command, cs))).flatmap(chunked)
))  # fmt: skip
def test_a_mutated_command_stream_parses_or_is_a_protocol_error(chunks: list[bytes]) -> None:
    reader = CommandReader()
    fed = 0
    try:
        for chunk in chunks:
            fed += len(chunk)
            reader.feed(chunk)
    except ProtocolError:
        return
    assert reader.pending == fed % COMMAND_SIZE


# -- replies (the bridge's side) -----------------------------------------------------------------


def _reply_bytes(command: Command, block: bytes) -> bytes:
    parts = []
    for header in command.replies:
        if header == HEADER_IMAGE:
            parts.append(bytes([HEADER_IMAGE]) + bytes(range(256)) * (IMAGE_SIZE // 256))
        elif header == HEADER_SENSORS:
            parts.append(bytes([HEADER_SENSORS]) + block)
        else:
            parts.append(bytes([header]))
    return b"".join(parts)


@given(sensors)
def test_a_sensor_block_round_trips(reading: Sensors) -> None:
    block = encode_sensors(reading)
    assert len(block) == SENSORS_SIZE
    assert decode_sensors(block) == reading


@given(st.binary(min_size=SENSORS_SIZE, max_size=SENSORS_SIZE) | st.binary(max_size=120))
def test_a_random_sensor_block_parses_or_is_a_protocol_error(block: bytes) -> None:
    try:
        reading = decode_sensors(block)
    except ProtocolError:
        return
    assert all(0 <= m <= 4095 for m in reading.microphones)
    assert reading.raw == block


@given(st.data(), commands, sensors)
def test_a_reply_in_any_chunks_is_read_once_and_whole(
    data: st.DataObject, command: Command, reading: Sensors
) -> None:
    stream = _reply_bytes(command, encode_sensors(reading))
    reader = ReplyReader(command.replies)
    replies = [reader.feed(chunk) for chunk in data.draw(chunked(stream))]
    done = [r for r in replies if r is not None]
    assert len(done) >= 1 and all(r is done[0] for r in done)
    assert reader.done and reader.missing == 0
    assert done[0].sensors == (reading if command.sensors else None)
    assert (done[0].image is not None) == command.image
    assert len(done[0].image or b"") == (IMAGE_SIZE if command.image else 0)


@given(st.data(), commands.filter(lambda c: not c.image), sensors)
def test_a_mutated_reply_is_a_reply_more_bytes_or_a_protocol_error(
    data: st.DataObject, command: Command, reading: Sensors
) -> None:
    stream = data.draw(mutated_bytes(_reply_bytes(command, encode_sensors(reading))))
    reader = ReplyReader(command.replies)
    result: Reply | None = None
    try:
        for chunk in data.draw(chunked(stream)):
            result = reader.feed(chunk)
    except ProtocolError as error:
        assert str(error)
        return
    if result is None:
        assert not reader.done or not stream
        assert reader.missing > 0 or not command.replies
    else:
        assert reader.done and len(stream) == sum(
            1 + {HEADER_SENSORS: SENSORS_SIZE}.get(h, 0) for h in command.replies
        )


# -- what the bridge sends for any command an agent can send ----------------------------------


@given(_finite, _finite)
def test_any_finite_twist_becomes_wheel_speeds_within_the_limit(v: float, omega: float) -> None:
    """``Cmd`` lets any finite v and omega through the edge (1e308 included)."""
    left, right = twist_to_steps(v, omega)
    assert isinstance(left, int) and isinstance(right, int)
    assert abs(left) <= MAX_STEPS_PER_S and abs(right) <= MAX_STEPS_PER_S
    assert decode_command(encode_command(Command(left=left, right=right))).left == left
