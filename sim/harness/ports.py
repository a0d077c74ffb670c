"""Free loopback ports and unique namespaces, so parallel runs never see each other."""

from __future__ import annotations

import os
import re
import socket
import uuid


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def unique_namespace(*parts: str) -> str:
    raw = "-".join([*parts, f"{os.getpid()}", uuid.uuid4().hex[:6]])
    return re.sub(r"[^A-Za-z0-9_.-]", "_", raw)
