"""Starting and stopping child processes so that none outlives the harness.

Children are started with ``subprocess.Popen`` (fork + exec: a fresh interpreter that has
never seen a Zenoh session) in their own session, and with ``PR_SET_PDEATHSIG`` on Linux
so that even a SIGKILLed harness takes its children with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

log = logging.getLogger("swarm_mission")

_PR_SET_PDEATHSIG = 1


_LIBC = ctypes.CDLL("libc.so.6", use_errno=True) if sys.platform.startswith("linux") else None


def _die_with_parent() -> None:
    # Runs between fork and exec: a bare call, no dlopen (a lock another thread, e.g.
    # one of Zenoh's, may have held at the fork), which is why libc is loaded up front.
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def console_script(name: str) -> list[str]:
    """The command for one of our console scripts, from the same environment as this one."""
    candidate = Path(sys.executable).parent / name
    if candidate.exists():
        return [str(candidate)]
    modules = {
        "swarm-agent": "swarm_agent.cli",
        "swarm-sim": "sim.cli",
        "swarm-fake-epuck": "sim.fake_epuck.cli",
        "swarm-epuck-bridge": "bridges.epuck.cli",
        "swarm-supervisor": "bridges.supervisor.cli",
        "swarm-record": "sim.recording.cli",
    }
    return [sys.executable, "-m", modules[name]]


def child_environment() -> dict[str, str]:
    """Environment for children: one BLAS thread each (2 cores run up to 17 processes)."""
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


@dataclass
class Child:
    name: str
    process: subprocess.Popen[bytes]
    log_path: Path
    _log: IO[bytes]

    @property
    def returncode(self) -> int | None:
        return self.process.poll()

    def close_log(self) -> None:
        if not self._log.closed:
            self._log.close()

    def tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


def spawn(
    name: str, command: Sequence[str], log_path: Path, *, env: dict[str, str] | None = None
) -> Child:
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log_file = log_path.open("wb")
    process = subprocess.Popen(
        list(command),
        stdin=subprocess.DEVNULL,
        stdout=log_file,
        stderr=subprocess.STDOUT,
        env=env if env is not None else child_environment(),
        start_new_session=True,
        preexec_fn=_die_with_parent,  # noqa: PLW1509 - one bare libc call, see above
    )
    return Child(name, process, log_path, log_file)


def stop_all(children: Sequence[Child], *, grace_s: float = 3.0) -> None:
    """SIGINT every child still running, then SIGKILL whatever is left after ``grace_s``."""
    for child in children:
        if child.returncode is None:
            send_signal(child, signal.SIGINT)
            send_signal(child, signal.SIGCONT)  # a stopped one (a fault) handles it then
    deadline = time.monotonic() + grace_s
    for child in children:
        remaining = max(0.0, deadline - time.monotonic())
        try:
            child.process.wait(timeout=remaining)
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop within %.1f s: killing it", child.name, grace_s)
            send_signal(child, signal.SIGKILL)
            child.process.wait()
    for child in children:
        child.close_log()


def send_signal(child: Child, signum: signal.Signals) -> None:
    """Signal the child's whole process group; a child already gone is no error."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(child.process.pid, signum)
