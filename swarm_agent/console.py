"""What every console script shares: one logging format, one way to stop on a signal, and
one error path (``console_main``)."""

from __future__ import annotations

import errno
import functools
import gc
import logging
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import ParamSpec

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
    """SIGINT, SIGTERM and SIGHUP set ``stop`` (the program then stops its robots and
    leaves): SIGHUP is what a process started over ``ssh -tt`` gets when its session is lost."""

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        logger.info("%s: %s", signal.Signals(signum).name, doing)
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGHUP, on_signal)


def wait_for_stop(stop: threading.Event, poll_s: float = 0.1) -> None:
    """Block the main thread until ``stop`` is set, waking every ``poll_s`` seconds.

    A plain ``stop.wait()`` can sleep forever: the kernel may deliver SIGINT to one of
    Zenoh's threads, and then CPython only flags the signal; its handler runs when the
    main thread next executes bytecode, which a lock wait without a timeout never does.
    """
    while not stop.wait(poll_s):
        pass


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


def skip_exit_collections() -> None:
    """Spare the interpreter's exit its garbage collections: call it just before a
    daemon's ``main`` returns, once its robots are stopped and its files written.

    Why: CPython's finalisation collects garbage over every object still alive (an
    agent's archive of observations, numpy, scipy, msgspec types). On a loaded 2-core
    machine that was most of an agent's exit: 0.5 to 1 s of the 0.6 to 1.1 s from the
    SIGINT (py-spy: the main thread in ``gc_collect_main``), up to 1.6 s later in a
    mission or under more load, and the harness kills a child not gone 3 s after its
    SIGINT (issue 14, item 8, docs/reliability.md). Frozen objects are never collected;
    the process's memory goes back to the OS at exit anyway. The rest of the exit
    (atexit handlers, Zenoh's clean-up of its shared-memory files) runs as before.
    """
    gc.disable()
    gc.freeze()
