"""The one place an agent reads time from.

In the lab, time is the wall clock; headless, it is the simulator's clock as published on
``swarm/NS/clock``. Agent code asks a ``Clock`` and never calls ``time.time()`` itself, so
the same code path runs faster than real time in lockstep.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Mission time in seconds."""
        ...


class WallClock:
    """Wall-clock seconds since the epoch, comparable across NTP-synchronised lab hosts."""

    simulated = False

    def now(self) -> float:
        return time.time()


class SimulatedClock:
    """Follows the simulator's published time; never runs backwards."""

    simulated = True

    def __init__(self) -> None:
        self._t = 0.0
        self._tick = -1
        self._started = threading.Event()

    def now(self) -> float:
        return self._t

    @property
    def tick(self) -> int:
        return self._tick

    @property
    def started(self) -> bool:
        return self._started.is_set()

    def advance(self, t: float, tick: int) -> bool:
        """Move to ``t``; returns False (and ignores it) for a time already passed."""
        if tick < self._tick or t < self._t:
            return False
        self._t = t
        self._tick = tick
        if not self._started.is_set():  # set() takes a lock: not at every tick
            self._started.set()
        return True
