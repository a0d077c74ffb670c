"""One robot's TCP link: connect, poll, send wheel speeds, read replies, reconnect.

Each robot has a thread of its own, so a robot whose WiFi drops only stalls itself.
The e-puck2 protocol is lock-step (one reply per command), which also paces the link:
a packet goes out at once for every new command and every change of the watchdog's
decision (a stop), and sensors are asked for at the poll rate. Any error, a reply that does not
parse or one that does not arrive within ``reply_timeout_s``, closes the socket: after
that the stream's alignment is unknown, and reopening is the one sure resynchronisation.
Reconnects back off exponentially from ``backoff_min_s`` to ``backoff_max_s``.

The robot keeps its last wheel speeds until its next packet, through any disconnect, so
every close sends the zero-speed packet first (``_close``) while the socket can still
carry it: a robot that answers garbage or goes quiet stops, instead of driving on through
the backoff. Only the robot-to-PC stream is misaligned after a bad reply; the PC sends
whole packets (``_send`` completes a half-sent one first), so the robot reads the stop.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Callable
from typing import Protocol

from bridges.epuck.guard import MotorGuard, WheelDecision
from bridges.epuck.protocol import (
    Command,
    ProtocolError,
    Reply,
    ReplyReader,
    Sensors,
    encode_command,
)
from swarm_agent.config import EpuckBridgeSettings
from swarm_agent.geofence import Geofence
from swarm_agent.protocol import LinkPhase

log = logging.getLogger("epuck_bridge")

_RECV_SIZE = 65536
_SHUTDOWN_CONNECT_S = 0.5
# The stop before a close: how long its send may block, and how long to read what the
# robot still sends (its answer to the stop) before closing. A close with unread bytes
# resets the connection, which can drop the stop still in flight; a dead socket costs
# at most these two bounds.
STOP_SEND_S = 0.2
STOP_DRAIN_S = 0.2
_ZERO = WheelDecision(0, 0, "shutdown")


class LinkEvents(Protocol):
    """What a link reports; the bridge publishes it (and tests record it)."""

    def on_link(self, robot: int, state: LinkPhase, reason: str) -> None: ...

    def on_wheels(self, robot: int, decision: WheelDecision, packet: int) -> None: ...

    def on_sensors(self, robot: int, sensors: Sensors) -> None: ...


class RobotLink:
    """The bridge's side of one e-puck2: a thread that owns the socket.

    ``fence`` (``None``: no geofence, a bench test without mocap) fences every command at
    the pose given to ``on_pose``. A pose does not wake the thread: the fence is checked
    at every command and every poll, so it adds no packets.
    """

    def __init__(
        self,
        robot: int,
        host: str,
        port: int,
        settings: EpuckBridgeSettings,
        events: LinkEvents,
        *,
        clock: Callable[[], float] = time.monotonic,
        fence: Geofence | None = None,
    ) -> None:
        self.robot = robot
        self.host = host
        self.port = port
        self.settings = settings
        self.events = events
        self.clock = clock
        self.guard = MotorGuard(
            cmd_timeout_s=settings.cmd_timeout_s,
            mission_timeout_s=settings.mission_timeout_s,
            fence=fence,
            pose_timeout_s=settings.pose_timeout_s,
        )
        self.packets = 0
        self.connects = 0
        self.bad_packets = 0
        self.stopped_cleanly = False
        self._good_replies = 0
        self._ever_moved = False
        self._cmds = 0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"robot-{robot}", daemon=True)
        self._sock: socket.socket | None = None
        self._unsent = b""  # the tail of a packet a failed send left half-sent

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    # -- inputs (any thread) ---------------------------------------------------------------

    def on_cmd(self, v: float, omega: float, *, pose_t: float = -1.0) -> None:
        with self._lock:
            self.guard.on_cmd(v, omega, self.clock(), pose_t=pose_t)
            self._cmds += 1
        self._wake.set()

    def on_pose(self, x: float, y: float, yaw: float, t: float) -> None:
        with self._lock:
            self.guard.on_pose(x, y, yaw, t, self.clock())

    def on_agent(self, alive: bool) -> None:
        with self._lock:
            self.guard.on_agent(alive)
        self._wake.set()

    def on_mission(self, phase: str) -> None:
        with self._lock:
            self.guard.on_mission(phase, self.clock())
        self._wake.set()

    # -- lifecycle ----------------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Zero the motors, then close the link (returns at once; see ``join``)."""
        with self._lock:
            self.guard.shutdown()
        self._stopping.set()
        self._wake.set()

    def join(self, timeout: float) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    # -- the thread -----------------------------------------------------------------------

    def _run(self) -> None:
        backoff = self.settings.backoff_min_s
        while not self._stopping.is_set():
            sock = self._connect(self.settings.connect_timeout_s)
            if sock is not None:
                self._good_replies = 0
                try:
                    self._serve(sock)
                    break  # returns only when stopping, with the socket still open
                except Exception as error:
                    # Whatever went wrong, this thread must live on: it is the only one
                    # that can ever send this robot a stop.
                    if isinstance(error, ProtocolError):
                        self.bad_packets += 1
                    elif not isinstance(error, OSError):
                        log.exception("robot %d: link failed", self.robot)
                    reason = str(error) or type(error).__name__
                    log.warning(
                        "robot %d (%s): %s; reconnecting in %.1f s",
                        self.robot,
                        self.address,
                        reason,
                        backoff,
                    )
                    self._close(sock, stop_first=True)
                    self.events.on_link(self.robot, "down", reason)
                # Only a link that worked for a while earns a fast retry: a robot that
                # answers garbage at once must not be reconnected in a tight loop.
                if self._good_replies >= self.settings.poll_hz:
                    backoff = self.settings.backoff_min_s
            self._stopping.wait(backoff)
            backoff = min(backoff * 2.0, self.settings.backoff_max_s)
        self._stop_motors()

    def _connect(self, timeout: float) -> socket.socket | None:
        self.events.on_link(self.robot, "connecting", "")
        try:
            sock = socket.create_connection((self.host, self.port), timeout=timeout)
        except OSError as error:
            reason = f"cannot connect: {error.strerror or error}"
            self.events.on_link(self.robot, "down", reason)
            if self.connects == 0:
                log.warning("robot %d (%s): %s; retrying", self.robot, self.address, reason)
            return None
        self._sock, self._unsent = sock, b""
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(self.settings.reply_timeout_s)
        except OSError as error:
            self._close(sock, stop_first=True)
            self.events.on_link(self.robot, "down", f"cannot set up the socket: {error}")
            return None
        self.connects += 1
        log.info("robot %d: connected to %s", self.robot, self.address)
        self.events.on_link(self.robot, "up", "")
        return sock

    def _serve(self, sock: socket.socket) -> None:
        """Send a packet for every new command or stop, and poll when nothing else went.

        Sensors ride along whenever the last reading is most of a period old, so with
        the agents' 50 Hz commands every packet both drives and polls, and a command
        reaches the robot as soon as it arrives instead of at the next poll.
        """
        period = 1.0 / self.settings.poll_hz
        last_sensors = float("-inf")
        sent: tuple[int, int] | None = None
        sent_cmds = -1
        while not self._stopping.is_set():
            self._wake.clear()
            now = self.clock()
            with self._lock:
                decision = self.guard.decide(now)
                change_at = self.guard.next_change(now)
                cmds = self._cmds
            sensors = now >= last_sensors + 0.75 * period
            new_cmd = cmds != sent_cmds and decision.commanded
            if new_cmd or (decision.left, decision.right) != sent or now >= last_sensors + period:
                self._exchange(sock, decision, sensors=sensors)
                sent, sent_cmds = (decision.left, decision.right), cmds
                if sensors:
                    last_sensors = now
                continue
            wake_at = last_sensors + period
            if change_at is not None:
                wake_at = min(wake_at, change_at)
            self._wake.wait(max(0.0, wake_at - now))

    def _exchange(self, sock: socket.socket, decision: WheelDecision, *, sensors: bool) -> Reply:
        command = Command(left=decision.left, right=decision.right, sensors=sensors)
        self._send_command(sock, command, decision)
        reply = self._read_reply(sock, command)
        self._good_replies += 1
        if reply.sensors is not None:
            self.events.on_sensors(self.robot, reply.sensors)
        return reply

    def _send_command(self, sock: socket.socket, command: Command, decision: WheelDecision) -> None:
        """Send one packet, count it and report it as ``wheels`` (the robot now runs it)."""
        self._send(sock, encode_command(command))
        index = self.packets
        self.packets += 1
        self._ever_moved = self._ever_moved or decision.moving
        self.events.on_wheels(self.robot, decision, index)

    def _send(self, sock: socket.socket, data: bytes) -> None:
        """``sendall`` that remembers what a failure left unsent of a half-sent packet.

        ``sendall`` cannot tell how much went out; a stop sent after a half packet would be
        read shifted, as other wheel speeds. ``_stop_before_close`` sends the tail first.
        """
        view = memoryview(data)
        while view:
            try:
                view = view[sock.send(view) :]
            except OSError:
                self._unsent = bytes(view) if len(view) < len(data) else b""
                raise
        self._unsent = b""

    def _read_reply(self, sock: socket.socket, command: Command) -> Reply:
        reader = ReplyReader(command.replies)
        deadline = self.clock() + self.settings.reply_timeout_s
        while True:
            remaining = deadline - self.clock()
            if remaining <= 0:
                raise ProtocolError(f"reply truncated: {reader.missing} bytes missing")
            sock.settimeout(remaining)
            try:
                chunk = sock.recv(_RECV_SIZE)
            except TimeoutError:
                raise ProtocolError(f"reply truncated: {reader.missing} bytes missing") from None
            if not chunk:
                raise ConnectionResetError("the robot closed the connection")
            reply = reader.feed(chunk)
            if reply is not None:
                return reply

    def _stop_motors(self) -> None:
        """Send zero and wait for its reply; reconnect once briefly if the link is down."""
        sock = self._sock or self._connect(_SHUTDOWN_CONNECT_S)
        if sock is None:
            # A robot this bridge never set moving has nothing to stop.
            self.stopped_cleanly = not self._ever_moved
            log.log(
                logging.ERROR if self._ever_moved else logging.INFO,
                "robot %d (%s): link down, could not send the stop",
                self.robot,
                self.address,
            )
            return
        try:
            self._exchange(sock, _ZERO, sensors=False)
            self.stopped_cleanly = True
            log.info("robot %d: motors zeroed", self.robot)
        except (OSError, ProtocolError) as error:
            log.error("robot %d (%s): stop not confirmed: %s", self.robot, self.address, error)
        finally:
            # A confirmed stop needs no second one; anything else sends it again.
            self._close(sock, stop_first=not self.stopped_cleanly)
            self.events.on_link(self.robot, "down", "bridge stopped")

    def _close(self, sock: socket.socket, *, stop_first: bool) -> None:
        """Close the socket, with ``stop_first`` after the zero-speed packet (never raises).

        Every close but the one after a confirmed stop passes ``stop_first``: the robot
        keeps its last speeds until its next packet, whatever happens to the socket.
        """
        self._sock = None
        if stop_first:
            self._stop_before_close(sock)
        with contextlib.suppress(OSError):
            sock.close()

    def _stop_before_close(self, sock: socket.socket) -> None:
        """Best effort: send zero (within ``STOP_SEND_S``), then read until the robot is done.

        Its answer is not parsed: after a bad reply the stream's alignment is unknown.
        """
        try:
            sock.settimeout(STOP_SEND_S)
            self._send(sock, self._unsent + encode_command(Command(sensors=False)))
        except OSError as error:
            log.warning("robot %d: no stop before the close: %s", self.robot, error)
            return
        index = self.packets
        self.packets += 1
        log.info("robot %d: zero speed sent before closing the link", self.robot)
        self._report_stop(index)
        self._drain(sock)

    def _report_stop(self, index: int) -> None:
        """Publish the stop as ``wheels``; a bug in a handler must not skip the close."""
        try:
            self.events.on_wheels(self.robot, _ZERO, index)
        except Exception:
            log.exception("robot %d: reporting the stop failed", self.robot)

    def _drain(self, sock: socket.socket) -> None:
        """Half-close, then read until the robot closes or ``STOP_DRAIN_S`` runs out.

        A socket closed with unread bytes sends a reset, and a reset may drop the stop
        still in flight; after the FIN the robot reads the stop, then the end.
        """
        deadline = self.clock() + STOP_DRAIN_S
        try:
            sock.shutdown(socket.SHUT_WR)
            while (remaining := deadline - self.clock()) > 0:
                sock.settimeout(remaining)
                if not sock.recv(_RECV_SIZE):
                    return
        except OSError as error:  # a timeout, or a reset: nothing more to wait for
            log.debug("robot %d: drain before the close ended: %s", self.robot, error)
