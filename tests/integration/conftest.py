"""Fixtures the process-tier tests share."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from certs import Lab


@pytest.fixture
def lab(tmp_path: Path, free_port: Callable[[], int], namespace: str) -> Iterator[Lab]:
    """A TLS router with the lab's access rules and a certificate per role (tests/certs.py)."""
    lab = Lab.start(tmp_path / "tls", free_port(), namespace)
    try:
        yield lab
    finally:
        lab.close()
