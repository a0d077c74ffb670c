"""One robot link against a scripted or fake e-puck2 on a real loopback socket (no Zenoh)."""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from bridges.epuck.guard import WheelDecision
from bridges.epuck.link import RobotLink
from bridges.epuck.protocol import (
    COMMAND_SIZE,
    HEADER_EMPTY,
    HEADER_SENSORS,
    Sensors,
    decode_command,
    encode_sensors,
)
from sim.fake_epuck import FakeFleet
from sim.world import World
from swarm_agent.config import Arena, EpuckBridgeSettings, parse_mission
from swarm_agent.geofence import Geofence
from swarm_agent.protocol import LinkPhase

SETTINGS = EpuckBridgeSettings(
    poll_hz=50.0, reply_timeout_s=0.2, connect_timeout_s=0.5, backoff_min_s=0.05, backoff_max_s=0.2
)


class ScriptedRobot:
    """The robot side, minimal: records wheel speeds, answers, or misbehaves on request."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.wheels: list[tuple[float, int, int]] = []
        self.connections = 0
        self.garbage = False
        self.closed_after_last = threading.Event()
        self._stop = False
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self.server.settimeout(0.1)
        while not self._stop:
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            self.connections += 1
            with conn:
                self._talk(conn)
            self.closed_after_last.set()

    def _talk(self, conn: socket.socket) -> None:
        buffer = b""
        conn.settimeout(0.1)
        while not self._stop:
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            if not chunk:
                return
            buffer += chunk
            while len(buffer) >= COMMAND_SIZE:
                command = decode_command(buffer[:COMMAND_SIZE])
                buffer = buffer[COMMAND_SIZE:]
                self.wheels.append((time.monotonic(), command.left, command.right))
                if self.garbage:
                    conn.sendall(bytes([0x5A]) * 105)
                elif command.sensors:
                    block = encode_sensors(Sensors(microphones=(100, 200, 300, 400)))
                    conn.sendall(bytes([HEADER_SENSORS]) + block)
                else:
                    conn.sendall(bytes([HEADER_EMPTY]))

    def last(self) -> tuple[int, int]:
        return self.wheels[-1][1:] if self.wheels else (0, 0)

    def close(self) -> None:
        self._stop = True
        self._thread.join(2.0)
        self.server.close()


class Recorder:
    def __init__(self) -> None:
        self.links: list[tuple[LinkPhase, str]] = []
        self.wheels: list[tuple[WheelDecision, int]] = []
        self.sensors: list[Sensors] = []

    def on_link(self, robot: int, state: LinkPhase, reason: str) -> None:
        self.links.append((state, reason))

    def on_wheels(self, robot: int, decision: WheelDecision, packet: int) -> None:
        self.wheels.append((decision, packet))

    def on_sensors(self, robot: int, sensors: Sensors) -> None:
        self.sensors.append(sensors)


@pytest.fixture
def robot() -> Iterator[ScriptedRobot]:
    scripted = ScriptedRobot()
    yield scripted
    scripted.close()


@contextlib.contextmanager
def running_link(port: int, events: Recorder) -> Iterator[RobotLink]:
    link = RobotLink(0, "127.0.0.1", port, SETTINGS, events)
    link.start()
    try:
        yield link
    finally:
        link.stop()
        link.join(3.0)


def wait_until(predicate: Callable[[], object], timeout: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def go(link: RobotLink) -> None:
    link.on_agent(True)
    link.on_mission("running")
    link.on_cmd(0.1, 0.0)


def test_commands_reach_the_robot_and_sensors_come_back(robot: ScriptedRobot) -> None:
    events = Recorder()
    with running_link(robot.port, events) as link:
        assert wait_until(lambda: robot.wheels)
        assert robot.last() == (0, 0)  # nothing said go yet
        go(link)
        assert wait_until(lambda: robot.last() != (0, 0))
        assert robot.last()[0] == robot.last()[1] > 0
        assert wait_until(lambda: len(events.sensors) >= 5)
        assert events.sensors[-1].microphones == (100, 200, 300, 400)
        assert ("up", "") in events.links
        packets = [packet for _, packet in events.wheels]
        assert packets == list(range(len(packets)))


def test_the_robot_stops_when_commands_stop(robot: ScriptedRobot) -> None:
    with running_link(robot.port, Recorder()) as link:
        go(link)
        assert wait_until(lambda: robot.last() != (0, 0))
        last_cmd = time.monotonic()
        assert wait_until(lambda: robot.last() == (0, 0), timeout=2.0)
        stopped = next(t for t, left, right in robot.wheels if t > last_cmd and left == right == 0)
        assert stopped - last_cmd <= SETTINGS.cmd_timeout_s + 0.1


def test_stop_zeroes_the_motors_before_closing(robot: ScriptedRobot) -> None:
    link = RobotLink(0, "127.0.0.1", robot.port, SETTINGS, Recorder())
    link.start()
    go(link)
    for _ in range(20):  # keep commanding, as a live agent does
        link.on_cmd(0.1, 0.0)
        time.sleep(0.01)
    assert robot.last() != (0, 0)
    link.on_cmd(0.1, 0.0)
    link.stop()
    assert link.join(3.0)
    assert robot.closed_after_last.wait(2.0)
    assert robot.last() == (0, 0)
    assert link.stopped_cleanly


def test_garbage_reopens_the_link_and_it_recovers(robot: ScriptedRobot) -> None:
    events = Recorder()
    robot.garbage = True
    with running_link(robot.port, events) as link:
        assert wait_until(lambda: robot.connections >= 3)
        assert link.bad_packets >= 2
        assert any(state == "down" and "header" in reason for state, reason in events.links)
        robot.garbage = False
        count = len(events.sensors)
        assert wait_until(lambda: len(events.sensors) >= count + 10)


def test_an_unreachable_robot_is_retried_with_backoff() -> None:
    with socket.socket() as placeholder:
        placeholder.bind(("127.0.0.1", 0))
        port = placeholder.getsockname()[1]  # bound, not listening: connections are refused
        events = Recorder()
        with running_link(port, events) as link:
            time.sleep(1.0)
        attempts = sum(1 for state, _ in events.links if state == "connecting")
        # 0.05 s doubling to 0.2 s: about 1 + 1 + 1 + 5 attempts in a second, not hundreds.
        assert 3 <= attempts <= 12
        assert link.connects == 0
        assert link.stopped_cleanly  # it never moved: nothing to stop


class FailingOnce(Recorder):
    def __init__(self) -> None:
        super().__init__()
        self.failed = False

    def on_sensors(self, robot: int, sensors: Sensors) -> None:
        if not self.failed:
            self.failed = True
            raise RuntimeError("a bug in a publisher")
        super().on_sensors(robot, sensors)


def test_a_bug_in_a_handler_does_not_kill_the_link(robot: ScriptedRobot) -> None:
    events = FailingOnce()
    with running_link(robot.port, events) as link:
        go(link)
        assert wait_until(lambda: len(events.sensors) >= 5)
        assert events.failed and robot.connections >= 2
        assert wait_until(lambda: robot.last() != (0, 0))


def test_a_fake_robot_outside_the_fence_gets_no_linear_speed_however_it_is_commanded() -> None:
    # The fake's world is the default 2 m arena; the bridge fences a narrower one, so the
    # robot at x = 0.6 stands 0.2 m beyond the fence (x_max 0.3 + 0.1 m margin).
    mission = parse_mission(
        {
            "sim": {"motor_noise": 0.0},
            "cases": [{"name": "c", "start": [0.6, 0.0], "source": [0, 0]}],
        }
    )
    world = World(mission, mission.cases[0], robots=1, seed=2, judge=False)
    fence = Geofence.around(Arena(x_min=-0.3, x_max=0.3, geofence_margin_m=0.1))
    events = Recorder()
    feeding = threading.Event()
    with FakeFleet(world, {0: 0}) as fleet:
        link = RobotLink(0, *fleet.address(0), SETTINGS, events, fence=fence)

        def mocap() -> None:  # what the mocap bridge would publish, at 100 Hz
            while feeding.is_set():
                x, y, yaw = fleet.pose(0)
                link.on_pose(x, y, yaw, time.time())
                time.sleep(0.01)

        feeding.set()
        feeder = threading.Thread(target=mocap, daemon=True)
        feeder.start()
        link.start()
        try:
            x0, _, yaw = fleet.pose(0)
            outward = 0.1 if math.cos(yaw) > 0 else -0.1  # forward or reverse, whichever is out
            link.on_agent(True)
            link.on_mission("running")
            for _ in range(30):  # 0.3 s of an agent commanding it further out
                link.on_cmd(outward, 0.0)
                time.sleep(0.01)
            assert fleet.wheels(0) == (0, 0)
            assert fleet.pose(0)[0] == pytest.approx(x0, abs=1e-6)
            assert events.wheels and events.wheels[-1][0].reason == "geofence"
            assert not any(decision.moving for decision, _ in events.wheels)
            for _ in range(30):  # the way back in is allowed
                link.on_cmd(-outward, 0.0)
                time.sleep(0.01)
            assert fleet.wheels(0) != (0, 0) and fleet.pose(0)[0] < x0 - 0.01
            assert events.wheels[-1][0].reason == "cmd"
            feeding.clear()  # the mocap loses the robot: the fence cannot be checked
            feeder.join(1.0)
            lost = time.monotonic()
            while time.monotonic() - lost < 0.5:
                link.on_cmd(-outward, 0.0)
                time.sleep(0.01)
            assert fleet.wheels(0) == (0, 0)
            assert events.wheels[-1][0].reason == "no-pose"
        finally:
            feeding.clear()
            link.stop()
            link.join(3.0)
