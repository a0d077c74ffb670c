"""Ports for processes that bind them later: free, and out of the way of outgoing links."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from sim.harness import ports


def test_a_port_is_free_and_below_the_ephemeral_range() -> None:
    first_ephemeral = ports._first_ephemeral_port()
    chosen = {ports.free_tcp_port() for _ in range(20)}
    assert all(ports.LOWEST_PORT <= port < first_ephemeral for port in chosen)
    assert len(chosen) > 1  # drawn at random, not the lowest free one each time
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", chosen.pop()))


def test_a_taken_port_is_never_handed_out(monkeypatch: pytest.MonkeyPatch) -> None:
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        taken = holder.getsockname()[1]
        draws = iter([taken, taken, taken + 1 if taken < 65535 else taken - 1])
        monkeypatch.setattr(ports._choice, "randrange", lambda *_: next(draws))
        monkeypatch.setattr(ports, "_first_ephemeral_port", lambda: 65_536)
        assert ports.free_tcp_port() != taken


def test_without_room_below_the_ephemeral_range_the_kernel_chooses(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    real_first = ports._first_ephemeral_port()
    squeezed = tmp_path / "range"
    squeezed.write_text("10500\t60999\n")
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE_FILE", squeezed)
    assert ports.free_tcp_port() >= real_first  # port 0: the kernel's own range
