"""The motion-capture client in a child process, and the parent that supervises it.

libmotioncapture's ``connect`` to a Vicon or OptiTrack host that does not answer blocks
forever *while holding the GIL*, so no thread, timer or signal handler of the process
that called it runs again. The client therefore lives in a child process (``spawn``
start method) that sends what it reads through a pipe; the parent never calls into
libmotioncapture and stays free to enforce a connect timeout and a frame timeout,
terminate the child and try again with exponential backoff. Nothing here knows Zenoh.

Child -> parent messages are tuples: ``("connecting",)`` once the child runs,
``("connected",)`` after ``connect`` returned, ``("frame", wall, bodies)`` per frame
(``bodies``: (name, x, y, z, qw, qx, qy, qz) tuples, ``wall``: ``time.time()`` when
the frame arrived) and ``("failed", fatal, text)`` before the child exits.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import logging
import multiprocessing
import multiprocessing.connection
import signal
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any, Literal, Protocol

from bridges.mocap.tracking import BodyFrame
from swarm_agent.errors import SwarmSearchError

log = logging.getLogger("mocap")

RawBody = tuple[str, float, float, float, float, float, float, float]
ReaderState = Literal["waiting", "starting", "connecting", "streaming"]

MOCAP_EXTRA = "pip install 'swarm-search[mocap]'"
STARTUP_TIMEOUT_S = 15.0  # spawning a child on a busy 2-core machine can take seconds
KILL_GRACE_S = 0.5


class FatalReaderError(SwarmSearchError):
    """Retrying cannot help (e.g. this build of motioncapture lacks the system)."""


class FrameSource(Protocol):
    def next_frame(self) -> list[RawBody]:
        """Block until the next frame; the bodies it holds."""
        ...


@dataclass(frozen=True)
class ReaderSpec:
    """What the child connects to; pickled to it, so ``connect`` is a module-level function."""

    system: str
    options: dict[str, str] = field(default_factory=dict)
    connect: Callable[[ReaderSpec], FrameSource] | None = None  # None: libmotioncapture


@dataclass(frozen=True)
class Frame:
    wall: float
    bodies: list[BodyFrame]


# -- the child ------------------------------------------------------------------------------


class MotioncaptureSource:
    """libmotioncapture's client as a ``FrameSource``."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def next_frame(self) -> list[RawBody]:
        self.client.waitForNextFrame()
        bodies: list[RawBody] = []
        for name, body in self.client.rigidBodies.items():
            p, q = body.position, body.rotation
            bodies.append(
                (str(name), float(p[0]), float(p[1]), float(p[2]),
                 float(q.w), float(q.x), float(q.y), float(q.z))
            )  # fmt: skip
        return bodies


def client_installed() -> bool:
    """Whether the ``motioncapture`` package is there, found without loading its C++
    client: it is an extra (``[mocap]``) because it has no wheel for every platform."""
    try:
        return importlib.util.find_spec("motioncapture") is not None
    except (ImportError, ValueError):  # a broken parent package or a module without spec
        return False


def connect_motioncapture(spec: ReaderSpec) -> FrameSource:
    import motioncapture  # noqa: PLC0415 - only the child process loads the C++ client

    return MotioncaptureSource(motioncapture.connect(spec.system, spec.options))


def _classify(spec: ReaderSpec, error: BaseException) -> tuple[bool, str]:
    """(fatal, one-line text) for an exception raised by ``connect``."""
    text = str(error).strip() or type(error).__name__
    if isinstance(error, ImportError):
        return True, f"cannot load the motioncapture package: {text} ({MOCAP_EXTRA})"
    if "Unknown motion capture type" in text:
        try:
            import motioncapture  # noqa: PLC0415

            version = getattr(motioncapture, "__version__", "?")
        except ImportError:
            version = "?"
        return True, (
            f"this motioncapture build ({version}) has no {spec.system.upper()} support ({text})"
        )
    return False, " ".join(text.split())


def _die_with_parent() -> None:
    """Linux: the kernel kills this child when the parent dies, even mid-``connect``."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def child_main(conn: Connection, spec: ReaderSpec) -> None:
    """The child's whole life: connect, then send every frame until something fails."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    connect = spec.connect or connect_motioncapture
    try:
        conn.send(("connecting",))
        try:
            source = connect(spec)
        except Exception as error:
            fatal, text = _classify(spec, error)
            conn.send(("failed", fatal, text))
            return
        conn.send(("connected",))
        while True:
            try:
                bodies = source.next_frame()
            except Exception as error:
                conn.send(("failed", False, " ".join(str(error).split()) or repr(error)))
                return
            conn.send(("frame", time.time(), bodies))
    except (BrokenPipeError, EOFError, OSError):
        return  # the parent is gone or closed the pipe


# -- the parent -----------------------------------------------------------------------------


class ReaderSupervisor:
    """Keeps one reader child alive and returns its frames; call ``poll`` in a loop.

    A child that says nothing within ``connect_timeout_s`` of starting to connect, or
    sends no frame for ``frame_timeout_s`` once connected, is killed and replaced after a
    delay that doubles from ``backoff_min_s`` to ``backoff_max_s`` (reset by a frame).
    """

    def __init__(
        self,
        spec: ReaderSpec,
        *,
        where: str,
        connect_timeout_s: float = 5.0,
        frame_timeout_s: float = 2.0,
        backoff_min_s: float = 1.0,
        backoff_max_s: float = 10.0,
        startup_timeout_s: float = STARTUP_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.spec = spec
        self.where = where
        self.connect_timeout_s = connect_timeout_s
        self.frame_timeout_s = frame_timeout_s
        self.backoff_min_s = min(backoff_min_s, backoff_max_s)
        self.backoff_max_s = backoff_max_s
        self.startup_timeout_s = startup_timeout_s
        self.clock = clock
        self._context = multiprocessing.get_context("spawn")
        self._process: Any = None
        self._conn: Connection | None = None
        self.state: ReaderState = "waiting"
        self._deadline = clock()  # of the current state; "waiting": when to start
        self._backoff = self.backoff_min_s
        self.attempts = 0
        self.connects = 0
        self.frames = 0
        self.retries: deque[tuple[str, float]] = deque(maxlen=100)  # (why, delay)

    @property
    def child_pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    def poll(self, timeout: float) -> list[Frame]:
        """Frames that arrived within ``timeout`` s (may be empty); drives the retries.

        Raises ``FatalReaderError`` when retrying cannot help.
        """
        if self.state == "waiting":
            wait = self._deadline - self.clock()
            if wait > 0:
                time.sleep(min(timeout, wait))
                return []
            self._start()
        assert self._conn is not None
        frames: list[Frame] = []
        ready = multiprocessing.connection.wait([self._conn, self._process.sentinel], timeout)
        if ready:
            frames = self._drain()
        if self.state != "waiting":
            self._check_deadline()
        return frames

    def close(self) -> None:
        """Stop the child (if any); the supervisor can be polled again afterwards."""
        self._stop_child()
        self.state = "waiting"

    # -- internals ------------------------------------------------------------------------

    def _start(self) -> None:
        parent_conn, child_conn = self._context.Pipe(duplex=False)
        process = self._context.Process(
            target=child_main, args=(child_conn, self.spec), name="mocap-reader", daemon=True
        )
        process.start()
        child_conn.close()
        self._process, self._conn = process, parent_conn
        self.attempts += 1
        self.state = "starting"
        self._deadline = self.clock() + self.startup_timeout_s
        log.debug("%s: reader process %d started", self.where, process.pid)

    def _drain(self) -> list[Frame]:
        frames: list[Frame] = []
        assert self._conn is not None
        while self.state != "waiting" and self._conn.poll():
            try:
                message = self._conn.recv()
            except (EOFError, OSError):
                self._child_died()
                break
            frame = self._handle(message)
            if frame is not None:
                frames.append(frame)
        if self.state != "waiting" and not self._process.is_alive() and not self._conn.poll():
            self._child_died()
        return frames

    def _handle(self, message: tuple[Any, ...]) -> Frame | None:
        kind = message[0]
        now = self.clock()
        if kind == "connecting":
            self.state = "connecting"
            self._deadline = now + self.connect_timeout_s
        elif kind == "connected":
            self.state = "streaming"
            self.connects += 1
            self._deadline = now + self.frame_timeout_s
            log.info("%s: connected", self.where)
        elif kind == "frame":
            self._deadline = now + self.frame_timeout_s
            self._backoff = self.backoff_min_s
            self.frames += 1
            return Frame(message[1], [BodyFrame(*body) for body in message[2]])
        elif kind == "failed":
            _, fatal, text = message
            self._stop_child()
            if fatal:
                self.state = "waiting"
                raise FatalReaderError(text)
            self._retry(text)
        return None

    def _check_deadline(self) -> None:
        if self.clock() < self._deadline:
            return
        if self.state == "starting":
            why = f"reader process did not start within {self.startup_timeout_s:g} s"
        elif self.state == "connecting":
            why = f"no answer within {self.connect_timeout_s:g} s"
        else:
            why = f"no frame for {self.frame_timeout_s:g} s"
        self._stop_child()
        self._retry(why)

    def _child_died(self) -> None:
        code = self._process.exitcode if self._process is not None else None
        self._stop_child()
        self._retry(f"reader process exited (code {code})")

    def _retry(self, why: str) -> None:
        delay = self._backoff
        self._backoff = min(self._backoff * 2.0, self.backoff_max_s)
        self.retries.append((why, delay))
        verb = "reconnecting" if self.connects else "retrying"
        log.warning("%s: %s; %s in %.1f s", self.where, why, verb, delay)
        self.state = "waiting"
        self._deadline = self.clock() + delay

    def _stop_child(self) -> None:
        process, conn = self._process, self._conn
        self._process = self._conn = None
        if conn is not None:
            conn.close()
        if process is None:
            return
        if process.is_alive():
            process.terminate()  # SIGTERM: the default action ends even a blocked child
            process.join(KILL_GRACE_S)
            if process.is_alive():
                process.kill()
                process.join(KILL_GRACE_S)
        else:
            process.join(0)
        with contextlib.suppress(ValueError):
            process.close()


def where(system: str, host: str) -> str:
    """How log lines name the system: ``vicon at 10.0.0.5``."""
    return f"{system} at {host}" if host and system != "mock" else system
