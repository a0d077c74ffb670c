"""What every console script shares: one logging format and one way to stop on a signal."""

from __future__ import annotations

import logging
import signal
import threading
from types import FrameType

LEVELS = ("debug", "info", "warning", "error")


def setup_logging(level: str, name: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        format=f"%(asctime)s.%(msecs)03d {name} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )


def stop_on_signals(stop: threading.Event, logger: logging.Logger, doing: str) -> None:
    """SIGINT and SIGTERM set ``stop`` (the program then stops its robots and leaves)."""

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        logger.info("%s: %s", signal.Signals(signum).name, doing)
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
