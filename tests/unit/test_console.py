"""``console_main``: the one error path of every console script."""

from __future__ import annotations

import errno
import logging
import signal
import threading

import pytest

from swarm_agent.console import console_main, stop_on_signals, wait_for_stop
from swarm_agent.errors import ConfigError, OutputError, SwarmSearchError

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _exit(error: BaseException) -> int:
    @console_main("swarm-test")
    def main() -> int:
        raise error

    return main()


@pytest.mark.parametrize(
    ("error", "code", "line"),
    [
        (ConfigError("--out", "runs is a file, not a folder"), 2,
         "swarm-test: error: --out: runs is a file, not a folder"),
        (SwarmSearchError("3 runs differ"), 2, "swarm-test: error: 3 runs differ"),
        (OutputError("cannot write results.json: the disk is full"), 1,
         "swarm-test: error: cannot write results.json: the disk is full"),
        (OSError(errno.ENOSPC, "No space left on device", "runs/x.mcap"), 1,
         "swarm-test: error: runs/x.mcap: the disk is full"),
        (PermissionError(errno.EACCES, "Permission denied", "/etc/x"), 1,
         "swarm-test: error: /etc/x: Permission denied"),
        (KeyboardInterrupt(), 130, "swarm-test: interrupted"),
    ],
)  # fmt: skip
def test_each_error_is_one_line_and_its_exit_code(
    error: BaseException, code: int, line: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _exit(error) == code
    assert capsys.readouterr().err == line + "\n"


def test_a_bug_is_not_hidden() -> None:
    with pytest.raises(ZeroDivisionError):
        _exit(ZeroDivisionError("a bug keeps its traceback"))


def test_the_exit_code_of_the_program_passes_through() -> None:
    @console_main("swarm-test")
    def main(code: int) -> int:
        return code

    assert main(0) == 0 and main(130) == 130


def test_a_signal_that_lands_on_another_thread_still_ends_the_wait() -> None:
    """The kernel may hand SIGINT to any thread (Zenoh has several); the wait must wake."""
    stop, idle, fallback_fired = threading.Event(), threading.Event(), threading.Event()
    saved = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
    worker = threading.Thread(target=idle.wait, daemon=True)
    worker.start()

    def give_up() -> None:
        fallback_fired.set()
        stop.set()

    fallback = threading.Timer(10.0, give_up)
    try:
        stop_on_signals(stop, logging.getLogger("test"), "stopping")
        threading.Timer(0.2, signal.pthread_kill, (worker.ident, signal.SIGINT)).start()
        fallback.start()
        wait_for_stop(stop)
    finally:
        fallback.cancel()
        idle.set()
        for signum, handler in saved.items():
            signal.signal(signum, handler)
    assert not fallback_fired.is_set(), "SIGINT on a worker thread never ran the handler"
