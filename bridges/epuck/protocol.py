"""The e-puck2 WiFi protocol ("advanced sercom" over TCP), both directions, sans-IO.

The PC sends a 21-byte command; the robot answers with one block per request: a header
byte, then the block (``0x01`` image, 160 x 120 RGB565; ``0x02`` sensors, 104 bytes;
``0x03`` empty, when nothing was requested). Everything is little-endian (DESIGN
section 9). The bridge uses ``encode_command`` and ``ReplyReader``; ``swarm-fake-epuck``
uses ``decode_command`` and ``encode_sensors``, so one module holds the whole contract.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from swarm_agent.epuck import MAX_STEPS_PER_S, MIC_MAX_AMPLITUDE
from swarm_agent.errors import SwarmSearchError

COMMAND_START = 0x80
COMMAND_SIZE = 21

REQUEST_IMAGE = 0x01
REQUEST_SENSORS = 0x02

SETTING_CALIBRATE_PROXIMITY = 0x01
SETTING_STEP_POSITIONS = 0x04

HEADER_IMAGE = 0x01
HEADER_SENSORS = 0x02
HEADER_EMPTY = 0x03

IMAGE_SIZE = 160 * 120 * 2
SENSORS_SIZE = 104

BATTERY_RAW_PER_VOLT = 819.2

_COMMAND = struct.Struct("<BBBhhB12BB")
assert _COMMAND.size == COMMAND_SIZE

# Offsets inside the 104-byte sensor block (after its header byte).
_ACCEL = struct.Struct("<3h")  # 0
_GYRO = struct.Struct("<3h")  # 18
_PROXIMITY = struct.Struct("<8H")  # 37
_AMBIENT = struct.Struct("<8H")  # 53
_TOF = struct.Struct("<H")  # 69
_MICS = struct.Struct("<4H")  # 71: right, left, back, front
_ENCODERS = struct.Struct("<2h")  # 79: left, right
_BATTERY = struct.Struct("<H")  # 83
OFFSET_ACCEL, OFFSET_GYRO, OFFSET_PROXIMITY, OFFSET_AMBIENT = 0, 18, 37, 53
OFFSET_TOF, OFFSET_MICS, OFFSET_ENCODERS, OFFSET_BATTERY = 69, 71, 79, 83
OFFSET_SELECTOR, OFFSET_BUTTON = 89, 102


class ProtocolError(SwarmSearchError, ValueError):
    """Bytes from the robot that cannot be a reply: the link must be resynchronised."""


@dataclass(frozen=True)
class Command:
    """One command packet, as the PC sends it."""

    left: int = 0
    right: int = 0
    sensors: bool = True
    image: bool = False
    calibrate_proximity: bool = False
    step_positions: bool = False
    leds: int = 0
    rgb: tuple[int, ...] = (0,) * 12
    sound: int = 0

    @property
    def replies(self) -> tuple[int, ...]:
        """The headers the robot answers with, in order."""
        blocks = (HEADER_IMAGE,) * self.image + (HEADER_SENSORS,) * self.sensors
        return blocks or (HEADER_EMPTY,)


def encode_command(command: Command) -> bytes:
    """The 21 bytes of ``command``; wheel speeds are clamped at the firmware limit."""
    if len(command.rgb) != 12 or not all(0 <= c <= 100 for c in command.rgb):
        raise ValueError("rgb needs 12 values in 0..100 (LED2, 4, 6, 8 as R, G, B)")
    limit = MAX_STEPS_PER_S
    requests = REQUEST_IMAGE * command.image | REQUEST_SENSORS * command.sensors
    settings = (
        SETTING_CALIBRATE_PROXIMITY * command.calibrate_proximity
        | SETTING_STEP_POSITIONS * command.step_positions
    )
    return _COMMAND.pack(
        COMMAND_START,
        requests,
        settings,
        max(-limit, min(limit, int(command.left))),
        max(-limit, min(limit, int(command.right))),
        command.leds & 0xFF,
        *command.rgb,
        command.sound & 0xFF,
    )


def decode_command(packet: bytes) -> Command:
    """Parse a command packet (the robot's side); raises ``ProtocolError`` if it is not one."""
    if len(packet) != COMMAND_SIZE:
        raise ProtocolError(f"command packet has {len(packet)} bytes, not {COMMAND_SIZE}")
    start, requests, settings, left, right, leds, *rest = _COMMAND.unpack(packet)
    if start != COMMAND_START:
        raise ProtocolError(f"command packet starts with 0x{start:02x}, not 0x80")
    return Command(
        left=left,
        right=right,
        sensors=bool(requests & REQUEST_SENSORS),
        image=bool(requests & REQUEST_IMAGE),
        calibrate_proximity=bool(settings & SETTING_CALIBRATE_PROXIMITY),
        step_positions=bool(settings & SETTING_STEP_POSITIONS),
        leds=leds,
        rgb=tuple(rest[:12]),
        sound=rest[12],
    )


@dataclass(frozen=True)
class Sensors:
    """The parts of the sensor block swarm-search uses (the rest is kept raw)."""

    microphones: tuple[int, int, int, int]
    proximity: tuple[int, ...] = (0,) * 8
    ambient: tuple[int, ...] = (0,) * 8
    battery_raw: int = 0
    accelerometer: tuple[int, int, int] = (0, 0, 0)
    gyro: tuple[int, int, int] = (0, 0, 0)
    tof_mm: int = 0
    encoders: tuple[int, int] = (0, 0)
    selector: int = 0
    button: int = 0
    raw: bytes = field(default=b"", repr=False, compare=False)

    @property
    def battery_volts(self) -> float:
        return self.battery_raw / BATTERY_RAW_PER_VOLT


def encode_sensors(sensors: Sensors) -> bytes:
    """The 104-byte sensor block (without its header byte), as the firmware lays it out."""
    block = bytearray(SENSORS_SIZE)
    _ACCEL.pack_into(block, OFFSET_ACCEL, *sensors.accelerometer)
    _GYRO.pack_into(block, OFFSET_GYRO, *sensors.gyro)
    _PROXIMITY.pack_into(block, OFFSET_PROXIMITY, *sensors.proximity)
    _AMBIENT.pack_into(block, OFFSET_AMBIENT, *sensors.ambient)
    _TOF.pack_into(block, OFFSET_TOF, sensors.tof_mm)
    _MICS.pack_into(block, OFFSET_MICS, *sensors.microphones)
    _ENCODERS.pack_into(block, OFFSET_ENCODERS, *sensors.encoders)
    _BATTERY.pack_into(block, OFFSET_BATTERY, sensors.battery_raw)
    block[OFFSET_SELECTOR] = sensors.selector & 0xFF
    block[OFFSET_BUTTON] = sensors.button & 0xFF
    return bytes(block)


def decode_sensors(block: bytes) -> Sensors:
    """Parse a sensor block; raises ``ProtocolError`` for one no firmware could send.

    The microphones are 12-bit: a value above 4095 means the stream is misaligned or
    corrupt, which is the cheapest reliable check the block offers.
    """
    if len(block) != SENSORS_SIZE:
        raise ProtocolError(f"sensor block has {len(block)} bytes, not {SENSORS_SIZE}")
    microphones = _MICS.unpack_from(block, OFFSET_MICS)
    if max(microphones) > MIC_MAX_AMPLITUDE:
        raise ProtocolError(f"microphone amplitudes {microphones} exceed 12 bits")
    return Sensors(
        microphones=microphones,
        proximity=_PROXIMITY.unpack_from(block, OFFSET_PROXIMITY),
        ambient=_AMBIENT.unpack_from(block, OFFSET_AMBIENT),
        battery_raw=_BATTERY.unpack_from(block, OFFSET_BATTERY)[0],
        accelerometer=_ACCEL.unpack_from(block, OFFSET_ACCEL),
        gyro=_GYRO.unpack_from(block, OFFSET_GYRO),
        tof_mm=_TOF.unpack_from(block, OFFSET_TOF)[0],
        encoders=_ENCODERS.unpack_from(block, OFFSET_ENCODERS),
        selector=block[OFFSET_SELECTOR],
        button=block[OFFSET_BUTTON],
        raw=bytes(block),
    )


_BLOCK_SIZES = {HEADER_IMAGE: IMAGE_SIZE, HEADER_SENSORS: SENSORS_SIZE, HEADER_EMPTY: 0}


@dataclass
class Reply:
    """What the robot answered to one command."""

    sensors: Sensors | None = None
    image: bytes | None = None


class ReplyReader:
    """Reassembles the robot's answer to one command from bytes as TCP delivers them.

    ``feed`` takes any chunk (TCP has no message boundaries) and returns the ``Reply``
    once every expected block is in. A header the command did not ask for, or a block
    that does not parse, raises ``ProtocolError``: after that the stream's alignment is
    unknown and the caller reopens the link.
    """

    def __init__(self, expected: tuple[int, ...]) -> None:
        self._expected = list(expected)
        self._buffer = bytearray()
        self._reply = Reply()

    @property
    def done(self) -> bool:
        return not self._expected

    def feed(self, chunk: bytes) -> Reply | None:
        self._buffer += chunk
        while self._expected and self._buffer:
            header = self._buffer[0]
            if header != self._expected[0]:
                raise ProtocolError(
                    f"reply header 0x{header:02x}, expected 0x{self._expected[0]:02x}"
                )
            size = _BLOCK_SIZES[header]
            if len(self._buffer) < 1 + size:
                return None
            block = bytes(self._buffer[1 : 1 + size])
            del self._buffer[: 1 + size]
            self._expected.pop(0)
            if header == HEADER_SENSORS:
                self._reply.sensors = decode_sensors(block)
            elif header == HEADER_IMAGE:
                self._reply.image = block
        if self._expected:
            return None
        if self._buffer:
            raise ProtocolError(f"{len(self._buffer)} bytes more than the reply")
        return self._reply

    @property
    def missing(self) -> int:
        """Bytes still expected (for the 'truncated reply' message)."""
        total = sum(1 + _BLOCK_SIZES[h] for h in self._expected)
        return total - len(self._buffer)
