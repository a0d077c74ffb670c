"""Fixtures of the multi-host tier: a network-namespace bed per test, or a one-line skip."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from netbed import NetBed, probe


@pytest.fixture(scope="session")
def netns_unavailable() -> str | None:
    """Why beds cannot be made here, decided once a session by making one namespace."""
    return probe()


@pytest.fixture
def netns_required(netns_unavailable: str | None) -> None:
    """Skip (one line) where there is no root or no ``ip netns``, e.g. in a container."""
    if netns_unavailable is not None:
        pytest.skip(
            f"multi-host tests need root and network namespaces (ip netns): {netns_unavailable}"
        )


@pytest.fixture
def netbed(netns_required: None) -> Iterator[NetBed]:
    """A bed of this test's own; its namespaces are deleted however the test ends."""
    with NetBed() as bed:
        yield bed
