"""Shared fixtures. This directory is on ``sys.path`` (rootdir conftest), so test modules
can ``import helpers``."""

from __future__ import annotations

import os
import re
from collections.abc import Callable

import pytest
from helpers import free_tcp_port, unique_namespace
from hypothesis import settings

# The fuzz tests (docs/fuzzing.md) run a bounded number of examples in `make test`;
# HYPOTHESIS_PROFILE=long runs a hundred times as many (5,000 a test), for a manual hunt.
settings.register_profile("bounded", max_examples=50, deadline=None, print_blob=True)
settings.register_profile("long", max_examples=5_000, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "bounded"))


# The tier of a test is its folder (see the markers in pyproject.toml and the Makefile).
TIERS = {
    "unit": "unit",
    "inprocess": "inprocess",
    "integration": "processes",
    "daemon": "daemon",
    "multihost": "multihost",
}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        tier = TIERS.get(item.path.parent.name)
        if tier is not None:
            item.add_marker(tier)


@pytest.fixture
def namespace(request: pytest.FixtureRequest) -> str:
    """A Zenoh namespace no other test (or parallel run on this host) uses."""
    name = re.sub(r"[^A-Za-z0-9]", "", request.node.name)[:24]
    return unique_namespace("t", name)


@pytest.fixture
def port() -> int:
    """A free loopback TCP port for this test's simulator."""
    return free_tcp_port()


@pytest.fixture
def free_port() -> Callable[[], int]:
    """Ask for more free ports when a test needs several."""
    return free_tcp_port
