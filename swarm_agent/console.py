"""What every console script shares: one logging format, one way to stop on a signal, and
one error path (``console_main``)."""

from __future__ import annotations

import contextlib
import errno
import functools
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import NoReturn, ParamSpec

from swarm_agent.errors import SwarmSearchError

P = ParamSpec("P")
log = logging.getLogger(__name__)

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


def console_main(prog: str) -> Callable[[Callable[P, int]], Callable[P, int]]:
    """The one error path of every console script: its ``main`` returns an exit code, and
    an error of ours or an OS error on its inputs and outputs (a busy port, a full disk,
    a file that cannot be read) is one line ``PROG: error: ...`` instead of a traceback.

    Exit codes: 2 for what the user gave (``ConfigError``, a refused resume: the error's
    ``exit_code``), 1 for what failed while running (``OutputError``, an OS error),
    130 for Ctrl-C before the program's own signal handling is in place.
    """

    def wrap(main: Callable[P, int]) -> Callable[P, int]:
        @functools.wraps(main)
        def run(*args: P.args, **kwargs: P.kwargs) -> int:
            try:
                return main(*args, **kwargs)
            except SwarmSearchError as error:
                print(f"{prog}: error: {error}", file=sys.stderr)
                return error.exit_code
            except OSError as error:
                log.debug("%s failed", prog, exc_info=True)
                print(f"{prog}: error: {describe_os_error(error)}", file=sys.stderr)
                return 1
            except KeyboardInterrupt:
                print(f"{prog}: interrupted", file=sys.stderr)
                return 130

        return run

    return wrap


def describe_os_error(error: OSError) -> str:
    """``FILE: what went wrong`` in words (``the disk is full``), without errno noise."""
    why = "the disk is full" if error.errno == errno.ENOSPC else (error.strerror or str(error))
    name = error.filename
    return f"{name}: {why}" if name is not None else why


def exit_without_teardown(code: int) -> NoReturn:
    """Leave the process now with ``code``, skipping the interpreter's teardown.

    For a daemon that has stopped its robots, closed its Zenoh session and written its
    files: nothing is left to do, yet CPython's finalisation (garbage collections over
    every object, module teardown, the native destructors of numpy, scipy and Zenoh, and
    joining a planner thread that is still deciding) was most of an agent's exit: 0.5 to
    1.5 s of 0.7 to 1.6 s on a loaded 2-core machine, and the harness SIGKILLs a child not
    gone 3 s after its SIGINT (issue 14, item 8). Logging and the standard streams are
    flushed first; Zenoh's stale shared-memory files are removed by the next Zenoh process
    that exits normally (the simulator, the recorder).
    """
    if os.environ.get("S8_MODE") == "freeze":
        import gc
        gc.disable()
        gc.freeze()
        sys.exit(code)
    if os.environ.get("S8_MODE") == "normal":
        sys.exit(code)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(code)
