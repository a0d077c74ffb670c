"""One logging setup for every console script, so their lines look alike."""

from __future__ import annotations

import logging

LEVELS = ("debug", "info", "warning", "error")


def setup_logging(level: str, name: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )
