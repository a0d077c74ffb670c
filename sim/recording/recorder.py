"""The Zenoh side of ``swarm-record``: subscribe to a namespace and feed a writer.

Subscriber callbacks run on Zenoh's only network thread (``payload_handler``), and a
lockstep mission publishes thousands of messages per wall second, so a callback only
appends ``(key, time.time_ns(), payload)`` to a queue. A writer thread of its own
converts and writes them. The queue is unbounded: a slow writer makes the recording lag
(and the process grow), it never loses a message. At the end the writer drains the queue
before the file is finished.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable

import msgspec
import zenoh

from sim.recording.writer import RecordingWriter
from swarm_agent.console import wait_for_stop
from swarm_agent.protocol import FINAL_PHASES, Keys, MissionState
from swarm_agent.transport import liveliness_handler, opened_session, payload_handler

log = logging.getLogger("record")

# A queued item: (key, log time in ns, payload); a liveliness change has ``kind`` for payload.
Item = tuple[str, int, bytes | str]

DRAIN_PERIOD_S = 0.05


class Recorder:
    """Records ``swarm/NS/**`` and the liveliness of ``swarm/NS/robot/*/alive``."""

    def __init__(
        self,
        keys: Keys,
        writer: RecordingWriter,
        *,
        on_final: Callable[[str], None] | None = None,
        hold_start: int = 0,
    ) -> None:
        self.keys = keys
        self.hold_start = hold_start
        self._waiting_for = set(range(hold_start))
        self.ready = threading.Event()
        self.writer = writer
        self.on_final = on_final
        self.received = 0
        self.final_phase: str | None = None
        self.max_backlog = 0
        self._queue: collections.deque[Item] = collections.deque()
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._write_loop, name="record-writer")
        self._mission_decoder = msgspec.msgpack.Decoder(MissionState)
        self._error: BaseException | None = None

    # -- Zenoh's thread: keep these cheap ------------------------------------------------

    def on_payload(self, key: str, payload: bytes) -> None:
        self._queue.append((key, time.time_ns(), payload))
        self.received += 1
        if self._waiting_for and key.endswith("/cmd"):
            robot = self.keys.robot_id_of(key)
            if robot is not None:
                self._waiting_for.discard(robot)
                if not self._waiting_for:
                    self.ready.set()
        if key == self.keys.mission and self.final_phase is None:
            self._check_final(payload)

    def on_join(self, key: str) -> None:
        self._queue.append((key, time.time_ns(), "put"))
        self.received += 1

    def on_leave(self, key: str) -> None:
        self._queue.append((key, time.time_ns(), "delete"))
        self.received += 1

    def _check_final(self, payload: bytes) -> None:
        try:
            phase = self._mission_decoder.decode(payload).phase
        except (msgspec.DecodeError, msgspec.ValidationError, RecursionError):
            return  # the writer counts and logs it
        if phase in FINAL_PHASES:
            self.final_phase = phase
            if self.on_final is not None:
                self.on_final(phase)

    # -- the writer thread ---------------------------------------------------------------

    def _drain(self) -> None:
        queue = self._queue
        self.max_backlog = max(self.max_backlog, len(queue))
        while queue:
            key, stamp, data = queue.popleft()
            if isinstance(data, str):
                self.writer.write_liveliness(key, stamp, data)
            else:
                self.writer.write(key, stamp, data)

    def _write_loop(self) -> None:
        try:
            while not self._closing.wait(DRAIN_PERIOD_S):
                self._drain()
            self._drain()
        except BaseException as error:  # keep it for close(): a recording must not fail silently
            log.exception("the recording's writer failed")
            self._error = error

    # -- life cycle -------------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        """Write everything still queued and finish the file."""
        self._closing.set()
        self._thread.join()
        if self._error is None:
            self._drain()  # anything appended after the thread's last look
        self.writer.finish()
        if self._error is not None:
            raise RuntimeError("the recording's writer failed") from self._error

    def run(self, conf: zenoh.Config, stop: threading.Event, out: str) -> None:
        """Record until ``stop`` is set; the session is closed before the file is finished."""
        self.start()
        try:
            with opened_session(conf) as session:
                subscriber = session.declare_subscriber(
                    self.keys.everything, payload_handler(self.on_payload)
                )
                alive = session.liveliness().declare_subscriber(
                    self.keys.alive("*"),
                    liveliness_handler(self.on_join, self.on_leave),
                    history=True,
                )
                log.info("recording %s to %s", self.keys.everything, out)
                token = None
                if self.hold_start:
                    # Commands from every agent arrive: the links to all of them are up, so
                    # the simulator (``--wait-for recorder``) may start the mission.
                    while not stop.is_set() and not self.ready.wait(0.1):
                        pass
                    if self.ready.is_set():
                        token = session.liveliness().declare_token(self.keys.ready("recorder"))
                        log.info("every robot's commands arrive: the mission may start")
                wait_for_stop(stop)
                subscriber.undeclare()
                alive.undeclare()
                if token is not None:
                    token.undeclare()
        finally:
            self.close()
