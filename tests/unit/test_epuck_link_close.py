"""The stop before a close, on a scripted socket: whole packets, never a raise.

A loopback socket never sends half a packet, so these cases (a send that fails midway,
a socket that refuses everything) are played by a stand-in with the socket's methods.
"""

from __future__ import annotations

import socket
from typing import cast

import pytest

from bridges.epuck.guard import WheelDecision
from bridges.epuck.link import RobotLink
from bridges.epuck.protocol import COMMAND_SIZE, Command, Sensors, decode_command, encode_command
from swarm_agent.config import EpuckBridgeSettings
from swarm_agent.protocol import LinkPhase


class ScriptedSocket:
    """Accepts ``accept`` bytes per ``send`` call in turn; ``None`` raises a timeout."""

    def __init__(self, *accept: int | None) -> None:
        self.accept = list(accept)
        self.sent = bytearray()
        self.closed = False
        self.half_closed = False

    def send(self, data: memoryview) -> int:
        limit = self.accept.pop(0) if self.accept else len(data)
        if limit is None:
            raise TimeoutError("timed out")
        self.sent += bytes(data[:limit])
        return min(limit, len(data))

    def settimeout(self, _timeout: float | None) -> None:
        if self.closed:
            raise OSError("bad file descriptor")

    def shutdown(self, _how: int) -> None:
        self.half_closed = True

    def recv(self, _size: int) -> bytes:
        return b""  # the robot closed its side too

    def close(self) -> None:
        self.closed = True


class Recorder:
    def __init__(self) -> None:
        self.wheels: list[tuple[WheelDecision, int]] = []

    def on_link(self, robot: int, state: LinkPhase, reason: str) -> None:
        pass

    def on_wheels(self, robot: int, decision: WheelDecision, packet: int) -> None:
        self.wheels.append((decision, packet))

    def on_sensors(self, robot: int, sensors: Sensors) -> None:
        pass


def _link(events: Recorder) -> RobotLink:
    return RobotLink(0, "127.0.0.1", 1000, EpuckBridgeSettings(), events)


def _commands(data: bytes) -> list[tuple[int, int]]:
    assert len(data) % COMMAND_SIZE == 0, f"{len(data)} bytes: a packet is cut"
    packets = [data[i : i + COMMAND_SIZE] for i in range(0, len(data), COMMAND_SIZE)]
    return [(c.left, c.right) for c in map(decode_command, packets)]


def test_a_half_sent_packet_is_completed_before_the_stop() -> None:
    events = Recorder()
    link = _link(events)
    fake = ScriptedSocket(8, None)  # 8 bytes go out, then the send times out
    sock = cast(socket.socket, fake)
    drive = Command(left=500, right=500)
    with pytest.raises(TimeoutError):
        link._send(sock, encode_command(drive))
    link._close(sock, stop_first=True)
    assert _commands(bytes(fake.sent)) == [(500, 500), (0, 0)]
    assert fake.half_closed and fake.closed
    assert [(d.left, d.right, p) for d, p in events.wheels] == [(0, 0, 0)]


def test_a_packet_that_never_left_is_not_sent_before_the_stop() -> None:
    link = _link(Recorder())
    fake = ScriptedSocket(None)
    sock = cast(socket.socket, fake)
    with pytest.raises(TimeoutError):
        link._send(sock, encode_command(Command(left=500, right=500)))
    link._close(sock, stop_first=True)
    assert _commands(bytes(fake.sent)) == [(0, 0)]


def test_a_socket_that_takes_nothing_is_closed_without_a_raise() -> None:
    events = Recorder()
    link = _link(events)
    fake = ScriptedSocket(None, None)
    link._close(cast(socket.socket, fake), stop_first=True)
    assert fake.sent == b"" and fake.closed
    assert events.wheels == [] and link.packets == 0  # nothing was sent, nothing reported


def test_a_closed_socket_is_closed_again_without_a_raise() -> None:
    link = _link(Recorder())
    fake = ScriptedSocket()
    fake.closed = True
    link._close(cast(socket.socket, fake), stop_first=True)
    assert fake.sent == b""
