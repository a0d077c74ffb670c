"""The sans-IO core of one fake e-puck2: command bytes in, reply bytes out.

No sockets, no threads, no clock: the server feeds it bytes and seconds since the fake
started, and holds the lock around it (the ``World`` is shared by every robot). The robot
obeys the e-puck2 firmware as far as the bridge can tell: wheel speeds are clamped at
+-1100 steps/s, kept until the next command (also across a disconnect), and every command
is answered with exactly the blocks it requested (DESIGN section 9).
"""

from __future__ import annotations

import logging
import math
import random
from dataclasses import dataclass, field
from typing import Literal, cast

from bridges.epuck.protocol import (
    BATTERY_RAW_PER_VOLT,
    COMMAND_SIZE,
    HEADER_EMPTY,
    HEADER_IMAGE,
    HEADER_SENSORS,
    IMAGE_SIZE,
    SENSORS_SIZE,
    Command,
    Sensors,
    decode_command,
    encode_sensors,
)
from sim.world import World
from swarm_agent import epuck
from swarm_agent.errors import ConfigError
from swarm_agent.faults import FaultSyntaxError, split_fault
from swarm_agent.navigation import wrap_angle

log = logging.getLogger("fake-epuck")

FaultKind = Literal["garbage", "truncate", "silent", "close"]
FAULT_KINDS: tuple[str, ...] = ("garbage", "truncate", "silent", "close")

# The camera is not simulated: a black 160 x 120 frame, built once.
IMAGE_REPLY = bytes([HEADER_IMAGE]) + bytes(IMAGE_SIZE)
EMPTY_REPLY = bytes([HEADER_EMPTY])
_BLOCK_SIZES = {HEADER_IMAGE: IMAGE_SIZE, HEADER_SENSORS: SENSORS_SIZE, HEADER_EMPTY: 0}

# Battery: a full pack drains slowly and linearly; enough for a dashboard to show a trend.
BATTERY_FULL_V = 4.1
BATTERY_EMPTY_V = 3.5
BATTERY_DRAIN_V_PER_H = 0.3

# Proximity (IR) sensors, counter-clockwise from the front as on the e-puck2 (prox0 is
# front-right). A reading falls off exponentially with the gap to the nearest obstacle.
PROXIMITY_ANGLES_DEG = (-18.0, -45.0, -90.0, -150.0, 150.0, 90.0, 45.0, 18.0)
PROXIMITY_CONTACT = 3500
PROXIMITY_DECAY_M = 0.01
PROXIMITY_RANGE_M = 0.06
PROXIMITY_CONE_DEG = 30.0
AMBIENT = 3800
TOF_CONE_DEG = 12.0
TOF_MAX_MM = 2000


@dataclass(frozen=True)
class Fault:
    """A misbehaviour of one robot in a window of seconds since the fake started."""

    kind: FaultKind
    robot: int
    start_s: float
    duration_s: float | None = None

    def active(self, t: float) -> bool:
        end = math.inf if self.duration_s is None else self.start_s + self.duration_s
        return self.start_s <= t < end


def parse_fault(text: str) -> Fault:
    """``KIND:ROBOT@START[+DURATION]``, e.g. ``silent:1@5+2`` (the grammar of
    ``swarm_agent.faults.split_fault``); a bad one names ``--fault``."""
    usage = f"expected KIND:ROBOT@START[+DURATION] with KIND one of {', '.join(FAULT_KINDS)}"
    try:
        parts = split_fault(text, usage)
        if parts.kind not in FAULT_KINDS:
            raise FaultSyntaxError(f"{parts.text!r}: unknown fault {parts.kind!r}; {usage}")
        if not (parts.target.isascii() and parts.target.isdigit()):
            raise FaultSyntaxError(f"{parts.text!r}: robot {parts.target!r} is not a robot id")
        parts.refuse("=VALUE", "a robot misbehaves, it takes no value")
        start, duration = parts.start_s("time since the fake started"), parts.duration_s()
        if parts.kind == "close":
            parts.refuse("+DURATION", "close happens once")
    except FaultSyntaxError as error:
        raise ConfigError("--fault", str(error)) from None
    return Fault(cast(FaultKind, parts.kind), int(parts.target), start, duration)


def clamp_steps(speed: int) -> int:
    """A wheel speed as the firmware runs it: at most 1100 steps/s either way."""
    limit = epuck.MAX_STEPS_PER_S
    return max(-limit, min(limit, int(speed)))


def reply_size(command: Command) -> int:
    """Bytes of the complete answer to ``command``, headers included."""
    return sum(1 + _BLOCK_SIZES[header] for header in command.replies)


class CommandReader:
    """Cuts 21-byte commands out of a byte stream (TCP has no message boundaries).

    Raises ``ProtocolError`` on a packet that does not start with 0x80: the stream's
    alignment is then lost and the server drops the connection.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, chunk: bytes) -> list[Command]:
        self._buffer += chunk
        commands = []
        while len(self._buffer) >= COMMAND_SIZE:
            packet = bytes(self._buffer[:COMMAND_SIZE])
            del self._buffer[:COMMAND_SIZE]
            commands.append(decode_command(packet))
        return commands

    @property
    def pending(self) -> int:
        """Bytes of an incomplete command."""
        return len(self._buffer)


def battery_raw(t: float) -> int:
    """The battery reading ``t`` seconds after the fake started (volts * 819.2)."""
    volts = max(BATTERY_EMPTY_V, BATTERY_FULL_V - BATTERY_DRAIN_V_PER_H * t / 3600.0)
    return round(volts * BATTERY_RAW_PER_VOLT)


def wrap_int16(value: float) -> int:
    """The firmware's step counters are int16 and wrap around."""
    return (int(value) + 32768) % 65536 - 32768


@dataclass(frozen=True)
class Exchange:
    """What one command did: its index on this robot, the wheels it set, the bytes to send."""

    packet: int
    left: int
    right: int
    sensors: bool
    reply: bytes
    fault: FaultKind | None = None


@dataclass
class FakeRobot:
    """One fake e-puck2 in a shared ``World``; the caller serialises access to the world."""

    world: World
    robot: int
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    left: int = 0
    right: int = 0
    packets: int = 0
    _encoders: list[float] = field(default_factory=lambda: [0.0, 0.0])
    _closes: list[Fault] = field(default_factory=list)
    _warned_positions: bool = False

    def __post_init__(self) -> None:
        self.faults = tuple(f for f in self.faults if f.robot == self.robot)
        closes = [f for f in self.faults if f.kind == "close"]
        self._closes = sorted(closes, key=lambda f: f.start_s)
        self._rng = random.Random(self.seed * 10_000 + self.robot)

    # -- commands ------------------------------------------------------------------------

    def handle(self, command: Command, t: float) -> Exchange:
        """Apply ``command`` at ``t`` (seconds since the fake started) and build the answer."""
        self.apply(command)
        packet = self.packets
        self.packets += 1
        fault = self.reply_fault(t)
        if fault == "silent":
            reply = b""
        elif fault == "garbage":
            reply = self.garbage(reply_size(command))
        else:
            reply = self.reply(command, t)
            if fault == "truncate":
                reply = reply[: len(reply) // 2]
        return Exchange(packet, self.left, self.right, command.sensors, reply, fault)

    def apply(self, command: Command) -> None:
        """Set the wheels as the firmware would: clamped, and kept until the next command."""
        if command.step_positions:
            # Position mode (bytes 3-6 are step targets) is not modelled: the robot stops.
            if not self._warned_positions:
                log.warning("robot %d: step-position mode is not simulated; stopping", self.robot)
                self._warned_positions = True
            left, right = 0, 0
        else:
            left, right = clamp_steps(command.left), clamp_steps(command.right)
        self.left, self.right = left, right
        if left == 0 and right == 0:
            self.world.stop(self.robot)
        else:
            self.world.set_command(self.robot, *epuck.steps_to_twist(left, right))

    def reply(self, command: Command, t: float) -> bytes:
        """The firmware's answer: one block per request, in order, or the empty block."""
        parts = []
        for header in command.replies:
            if header == HEADER_IMAGE:
                parts.append(IMAGE_REPLY)
            elif header == HEADER_SENSORS:
                parts.append(bytes([HEADER_SENSORS]) + encode_sensors(self.sensors(t)))
            else:
                parts.append(EMPTY_REPLY)
        return b"".join(parts)

    def garbage(self, size: int) -> bytes:
        """``size`` random bytes whose first byte is no valid header (0x01..0x03)."""
        if size == 0:
            return b""
        return bytes([self._rng.randrange(4, 256)]) + self._rng.randbytes(size - 1)

    # -- faults ----------------------------------------------------------------------------

    def reply_fault(self, t: float) -> FaultKind | None:
        """The reply fault active at ``t`` (the first listed wins), if any."""
        for fault in self.faults:
            if fault.kind != "close" and fault.active(t):
                return fault.kind
        return None

    def close_due(self, t: float) -> bool:
        """True once for every ``close`` fault whose start has passed."""
        due = False
        while self._closes and self._closes[0].start_s <= t:
            self._closes.pop(0)
            due = True
        return due

    # -- the body ----------------------------------------------------------------------------

    def advance(self, dt: float) -> None:
        """Count the motor steps of ``dt`` seconds at the current wheel speeds."""
        self._encoders[0] += self.left * dt
        self._encoders[1] += self.right * dt

    @property
    def encoders(self) -> tuple[int, int]:
        return wrap_int16(self._encoders[0]), wrap_int16(self._encoders[1])

    def sensors(self, t: float) -> Sensors:
        """The sensor block now: microphones from the world, the rest cheap but plausible."""
        world = self.world
        proximity = tuple(
            proximity_value(obstacle_gap(world, self.robot, math.radians(a), PROXIMITY_CONE_DEG))
            for a in PROXIMITY_ANGLES_DEG
        )
        tof_m = obstacle_gap(world, self.robot, 0.0, TOF_CONE_DEG)
        return Sensors(
            microphones=world.mic_packet(self.robot),
            proximity=proximity,
            ambient=(AMBIENT,) * 8,
            battery_raw=battery_raw(t),
            tof_mm=min(TOF_MAX_MM, round(tof_m * 1000)),
            encoders=self.encoders,
        )


def proximity_value(gap_m: float) -> int:
    """An IR reading for an obstacle ``gap_m`` from the body surface (0 out of range)."""
    if gap_m >= PROXIMITY_RANGE_M:
        return 0
    return round(PROXIMITY_CONTACT * math.exp(-max(gap_m, 0.0) / PROXIMITY_DECAY_M))


def obstacle_gap(world: World, robot: int, angle: float, cone_deg: float) -> float:
    """Distance from the body surface, in direction ``angle`` (robot frame), to the nearest
    arena wall along that ray or other robot within ``cone_deg`` of it."""
    x, y, yaw = world.pose(robot)
    heading = yaw + angle
    c, s = math.cos(heading), math.sin(heading)
    radius = epuck.BODY_RADIUS_M
    ox, oy = x + radius * c, y + radius * s
    arena = world.mission.arena
    gap = math.inf
    if c > 1e-12:
        gap = min(gap, (arena.x_max - ox) / c)
    elif c < -1e-12:
        gap = min(gap, (arena.x_min - ox) / c)
    if s > 1e-12:
        gap = min(gap, (arena.y_max - oy) / s)
    elif s < -1e-12:
        gap = min(gap, (arena.y_min - oy) / s)
    cone = math.radians(cone_deg)
    for body in world.robots:
        if body.robot == robot:
            continue
        dx, dy = body.x - x, body.y - y
        if abs(wrap_angle(math.atan2(dy, dx) - heading)) <= cone:
            gap = min(gap, math.hypot(dx, dy) - 2 * radius)
    return max(gap, 0.0)
