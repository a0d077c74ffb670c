"""Issue 14, item 5: the bridge stops a robot before it lets go of its socket.

The e-puck2 keeps its last wheel speeds through a disconnect, so a link that closes on a
bad reply, a reply timeout or a shutdown must send the zero-speed packet first. A robot
side on loopback records every command packet per connection and misbehaves in a
different way on each connection; the test checks the last packet before every close.
No Zenoh, no wall-clock rates: only the order of the packets.
"""

from __future__ import annotations

import csv
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from bridges.epuck.guard import WheelDecision
from bridges.epuck.link import RobotLink
from bridges.epuck.protocol import (
    COMMAND_SIZE,
    HEADER_EMPTY,
    HEADER_SENSORS,
    Command,
    ProtocolError,
    Sensors,
    decode_command,
    encode_sensors,
)
from sim.fake_epuck import FakeFleet, Fault
from sim.world import World
from swarm_agent.config import EpuckBridgeSettings, parse_mission, replace
from swarm_agent.protocol import LinkPhase

# Watchdogs far beyond the test's length: the guard never zeroes the wheels by itself,
# so a zero packet can only be the stop before a close. Short backoffs keep reconnecting.
SETTINGS = EpuckBridgeSettings(
    poll_hz=50.0,
    cmd_timeout_s=60.0,
    mission_timeout_s=60.0,
    reply_timeout_s=0.5,
    connect_timeout_s=2.0,
    backoff_min_s=0.05,
    backoff_max_s=0.2,
)
GOOD_PACKETS = 3  # answered well on each connection before the robot misbehaves
VARIANTS = ("bad-header", "trailing-bytes", "bad-microphones", "truncated", "silent")
WAIT_S = 30.0  # generous: a loaded 2-core machine


def good_reply(command: Command) -> bytes:
    if not command.sensors:
        return bytes([HEADER_EMPTY])
    return bytes([HEADER_SENSORS]) + encode_sensors(Sensors(microphones=(100, 200, 300, 400)))


def bad_reply(variant: str, command: Command) -> bytes:
    """The answer of a robot gone wrong: each raises ProtocolError or times out the bridge."""
    good = good_reply(command)
    if variant == "bad-header":
        return bytes([0x5A]) * len(good)
    if variant == "trailing-bytes":
        return good + b"\x00\x01\x02"
    if variant == "bad-microphones":  # a sensor block no 12-bit firmware could send
        return bytes([HEADER_SENSORS]) + encode_sensors(Sensors(microphones=(5000,) * 4))
    if variant == "truncated":
        return good[: max(1, len(good) // 2)] if len(good) > 1 else b""
    return b""  # silent: read, obey, never answer


@dataclass
class Connection:
    """What one connection carried: every complete command, and how the robot answered."""

    variant: str
    packets: list[tuple[int, int]] = field(default_factory=list)
    answered_bad: list[bool] = field(default_factory=list)
    misaligned: bool = False
    ended: bool = False


class GarbageRobot:
    """A robot side that answers a few commands well, then garbage, on every connection.

    Connection ``i`` misbehaves as ``VARIANTS[i % 5]`` once it has answered
    ``GOOD_PACKETS`` moving commands well, so the bridge closes each connection while
    it drives the robot.
    """

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.connections: list[Connection] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def ended(self) -> list[Connection]:
        with self._lock:
            return [c for c in self.connections if c.ended]

    def _serve(self) -> None:
        self.server.settimeout(0.1)
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            with self._lock:
                record = Connection(VARIANTS[len(self.connections) % len(VARIANTS)])
                self.connections.append(record)
            with conn:
                self._talk(conn, record)
            with self._lock:
                record.ended = True

    def _talk(self, conn: socket.socket, record: Connection) -> None:
        """Read commands until the bridge closes (a FIN or a reset), answering each."""
        buffer = b""
        conn.settimeout(0.1)
        while not self._stop.is_set():
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return  # reset by the bridge: the connection ended
            if not chunk:
                return
            buffer += chunk
            while len(buffer) >= COMMAND_SIZE:
                packet, buffer = buffer[:COMMAND_SIZE], buffer[COMMAND_SIZE:]
                try:
                    command = decode_command(packet)
                except ProtocolError:
                    record.misaligned = True
                    return
                self._answer(conn, record, command)

    def _answer(self, conn: socket.socket, record: Connection, command: Command) -> None:
        moving = sum(1 for left, right in record.packets if left or right)
        bad = moving >= GOOD_PACKETS
        with self._lock:
            record.packets.append((command.left, command.right))
            record.answered_bad.append(bad)
        reply = bad_reply(record.variant, command) if bad else good_reply(command)
        try:
            conn.sendall(reply)
        except OSError:
            return  # the bridge closed already; the next recv ends the connection

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.server.close()


class Recorder:
    def __init__(self) -> None:
        self.links: list[tuple[LinkPhase, str]] = []
        self.wheels: list[tuple[WheelDecision, int]] = []

    def on_link(self, robot: int, state: LinkPhase, reason: str) -> None:
        self.links.append((state, reason))

    def on_wheels(self, robot: int, decision: WheelDecision, packet: int) -> None:
        self.wheels.append((decision, packet))

    def on_sensors(self, robot: int, sensors: Sensors) -> None:
        pass


def wait_until(predicate: Callable[[], object], timeout: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return bool(predicate())


def driving_link(port: int, events: Recorder) -> RobotLink:
    """A link whose agent commands 0.1 m/s for the whole test (the guard never zeroes it)."""
    link = RobotLink(0, "127.0.0.1", port, SETTINGS, events)
    link.on_agent(True)
    link.on_mission("running")
    link.on_cmd(0.1, 0.0)
    return link


@pytest.fixture
def garbage_robot() -> Iterator[GarbageRobot]:
    robot = GarbageRobot()
    yield robot
    robot.close()


def test_every_close_after_garbage_or_a_timeout_comes_after_a_zero_packet(
    garbage_robot: GarbageRobot,
) -> None:
    events = Recorder()
    link = driving_link(garbage_robot.port, events)
    link.start()
    try:
        # Two rounds of the five misbehaviours: ten closes by the bridge itself.
        assert wait_until(lambda: len(garbage_robot.ended()) >= 2 * len(VARIANTS)), (
            f"only {len(garbage_robot.ended())} connections ended"
        )
    finally:
        link.stop()
        assert link.join(10.0)
    assert wait_until(lambda: all(c.ended for c in garbage_robot.connections), timeout=5.0)
    connections = garbage_robot.ended()
    assert {c.variant for c in connections} == set(VARIANTS)
    assert link.bad_packets >= 2 * len(VARIANTS)  # garbage and timeouts alike

    *closed_by_faults, last = connections
    for number, connection in enumerate(connections):
        packets = connection.packets
        what = f"connection {number} ({connection.variant}): {packets}"
        assert not connection.misaligned, what
        # The bridge drove the robot, garbage or not, until it stopped it...
        stop = packets.index((0, 0)) if (0, 0) in packets else len(packets)
        assert all(left > 0 and left == right for left, right in packets[:stop]), what
        # ... and once stopping sent nothing else: the last packet before the close is 0/0.
        assert stop < len(packets) and set(packets[stop:]) == {(0, 0)}, what
        if connection is not last:
            assert stop >= 1 and len(packets) - stop == 1, what
    # The last connection is link.stop()'s: the one during a backoff reconnects only to
    # send zero, and a failed stop on it sends zero again before the close.
    # Every other connection was closed by the bridge over a bad answer to a moving command.
    for connection in closed_by_faults:
        first_bad = connection.answered_bad.index(True)
        assert connection.packets[first_bad] != (0, 0), connection

    stops = [packet for decision, packet in events.wheels if not decision.moving]
    assert len(stops) >= len(connections) - 1  # each stop is published as wheels
    packets = [packet for _, packet in events.wheels]
    assert packets == list(range(len(packets)))  # and counted in the packet index


def test_a_fake_robot_answering_garbage_is_stopped_while_the_bridge_backs_off(
    tmp_path: Path,
) -> None:
    # The project's fake e-puck2 keeps its last speeds on a disconnect, as the real one
    # does. With a backoff far longer than the test, the robot must be still after the
    # first garbage reply, not driving on until the next connection.
    mission = parse_mission(
        {"sim": {"motor_noise": 0.0}, "cases": [{"name": "c", "start": [0, 0], "source": [1, 1]}]}
    )
    world = World(mission, mission.cases[0], robots=1, seed=1, judge=False)
    settings = replace(SETTINGS, backoff_min_s=60.0, backoff_max_s=60.0)
    trace = tmp_path / "trace.csv"
    with FakeFleet(world, {0: 0}, faults=[Fault("garbage", 0, 0.0)], trace=trace) as fleet:
        link = RobotLink(0, *fleet.address(0), settings, Recorder())
        link.on_agent(True)
        link.on_mission("running")
        link.on_cmd(0.1, 0.0)
        link.start()
        try:
            assert wait_until(lambda: link.bad_packets >= 1 and not fleet.connected(0))
            assert link.connects == 1  # still backing off
            assert fleet.wheels(0) == (0, 0)
        finally:
            link.stop()
            assert link.join(10.0)
    with trace.open(encoding="utf-8") as file:
        rows = [(int(r["left"]), int(r["right"])) for r in csv.DictReader(file)]
    assert rows[0][0] > 0 and rows[0][0] == rows[0][1], rows  # the garbage answered a drive
    assert rows[-1] == (0, 0), rows
