"""Free loopback ports and unique namespaces, so parallel runs never see each other."""

from __future__ import annotations

import os
import random
import re
import socket
import uuid
from pathlib import Path

EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
LOWEST_PORT = 10_000
"""Ports are chosen from here up to the kernel's ephemeral range."""

_choice = random.Random()  # seeded from os.urandom: parallel workers draw apart


def free_tcp_port() -> int:
    """A loopback TCP port that is free now, for a process that binds it later.

    It comes from below the kernel's ephemeral range: a port in that range can be taken
    in the meantime by any outgoing connection's local end (seen: a fake robot's port
    taken by a Zenoh link of a test running alongside, "Address already in use"). Drawn
    at random, so two harnesses choosing at once do not both take the lowest free one.
    """
    first_ephemeral = _first_ephemeral_port()
    if first_ephemeral - LOWEST_PORT >= 1_000:
        for _ in range(200):
            port = _choice.randrange(LOWEST_PORT, first_ephemeral)
            if _bindable(port):
                return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:  # the kernel's choice
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _first_ephemeral_port() -> int:
    try:
        return int(EPHEMERAL_RANGE_FILE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32_768  # Linux's default; elsewhere the same convention is common


def _bindable(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def unique_namespace(*parts: str) -> str:
    raw = "-".join([*parts, f"{os.getpid()}", uuid.uuid4().hex[:6]])
    return re.sub(r"[^A-Za-z0-9_.-]", "_", raw)
