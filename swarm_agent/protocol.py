"""The wire contract: every key expression and message type of a mission, in one place.

Payloads are msgpack-encoded msgspec Structs. Every message carries ``version``, the protocol
version; a receiver drops a message whose version it does not speak. Decoding happens at
the edge (``EdgeDecoder``): a payload that does not decode is dropped, counted per key
and logged at a limited rate, and the process goes on.

Key expressions (``NS`` is the mission namespace, ``ID`` the robot id):

=================================  ============================  ==============
key                                from -> to                    payload
=================================  ============================  ==============
``swarm/NS/robot/ID/pose``         mocap bridge or sim -> agent  ``Pose``
``swarm/NS/robot/ID/mic``          e-puck bridge or sim -> agent ``MicPacket``
``swarm/NS/robot/ID/cmd``          agent -> e-puck bridge or sim ``Cmd``
``swarm/NS/robot/ID/obs``          agent -> peers                ``ObsBatch``
``swarm/NS/robot/ID/plan``         agent -> peers                ``Plan``
``swarm/NS/robot/ID/belief``       agent -> observers (low rate) ``Belief``
``swarm/NS/robot/ID/alive``        agent (liveliness token)      none
``swarm/NS/robot/ID/wheels``       e-puck bridge -> observers    ``Wheels``
``swarm/NS/robot/ID/battery``      e-puck bridge -> observers    ``Battery``
``swarm/NS/robot/ID/proximity``    e-puck bridge -> observers    ``Proximity``
``swarm/NS/robot/ID/link``         e-puck bridge -> observers    ``LinkState``
``swarm/NS/robot/ID/tracking``     mocap bridge -> observers     ``Tracking``
``swarm/NS/mission``               supervisor (sim) -> all       ``MissionState``
``swarm/NS/clock``                 sim -> all (simulated time)   ``Clock``
=================================  ============================  ==============
"""

from __future__ import annotations

import logging
import math
import re
import time
from collections import Counter
from collections.abc import Callable
from typing import Annotated, Generic, Literal, TypeVar

import msgspec

PROTOCOL_VERSION = 2  # 2: the barrier counts of Cmd moved into Cmd.lockstep
KEY_ROOT = "swarm"

_NAMESPACE_RE = re.compile(r"^[A-Za-z0-9_.-]+$")

Amplitude = Annotated[int, msgspec.Meta(ge=0, le=4095)]
RobotId = Annotated[int, msgspec.Meta(ge=0, le=9999)]

MissionPhase = Literal["waiting", "running", "found", "timeout", "aborted"]
FINAL_PHASES: frozenset[str] = frozenset({"found", "timeout", "aborted"})
AgentActivity = Literal["waiting", "driving", "planning", "holding", "yielding", "stopped"]


class Message(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=False):
    """Base of every payload; ``version`` lets old and new processes tell each other apart."""

    version: int = PROTOCOL_VERSION


def _require_finite(what: str, *values: float) -> None:
    """Raise ``ValueError`` (so the edge decoder drops the message) on a NaN or infinity."""
    if not all(map(math.isfinite, values)):
        raise ValueError(f"{what} has a non-finite value")


class Pose(Message, frozen=True, kw_only=True):
    """Planar pose of one robot body: metres and radians, ``t`` in mission seconds."""

    t: float
    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        _require_finite("pose", self.t, self.x, self.y, self.yaw)


class MicPacket(Message, frozen=True, kw_only=True):
    """The four raw microphone amplitudes (0..4095) in e-puck2 packet order."""

    t: float
    amplitudes: tuple[Amplitude, Amplitude, Amplitude, Amplitude]

    def __post_init__(self) -> None:
        if not math.isfinite(self.t):
            raise ValueError("mic packet time is not finite")


class Barrier(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=False):
    """What a lockstep answer promises: the ``Clock.tick`` it answers, and the obs batches
    and plans its agent had published before it, which the simulator relays to every peer
    in ``Clock.sent`` (the barrier of docs/protocol.md)."""

    tick: int
    obs_sent: int = 0
    plans_sent: int = 0


class Cmd(Message, frozen=True, kw_only=True):
    """Body twist for one robot; ``lockstep`` answers a clock tick (None on the wall clock,
    so a lab command carries nothing of the barrier).

    ``peers`` is how many peer agents this agent sees; the simulator (and the lab's
    supervisor) starts a mission only once every agent sees all the others, so no early
    message is lost. ``pose_t`` is the stamp of the pose the command was computed from
    (-1: none), so a bridge can tell, and a benchmark measure, how old the pose behind a
    wheel command is.
    """

    t: float
    v: float
    omega: float
    peers: int = -1
    pose_t: float = -1.0
    lockstep: Barrier | None = None

    @property
    def tick(self) -> int:
        """The tick this command answers; -1 on the wall clock."""
        return self.lockstep.tick if self.lockstep is not None else -1

    def __post_init__(self) -> None:
        _require_finite("cmd", self.t, self.v, self.omega, self.pose_t)


class ObsBatch(Message, frozen=True, kw_only=True):
    """Filtered signal samples taken along one robot's trajectory since its last batch.

    ``seq`` counts batches per robot from 0, so receivers can detect gaps; ``stamp`` is
    the mission time at which the batch was sent. ``drive`` is, per sample, how fast the
    robot's wheels were turning while the sample was heard (the faster wheel over the
    firmware limit, 0 = standing still): motor noise grows with it. Empty from senders
    older than it (their samples count as heard standing still).
    """

    robot: RobotId
    seq: int
    stamp: float
    t: list[float]
    x: list[float]
    y: list[float]
    spl: list[float]
    drive: list[float] = []

    def __post_init__(self) -> None:
        if not len(self.t) == len(self.x) == len(self.y) == len(self.spl):
            raise ValueError("obs columns differ in length")
        if self.drive and (
            len(self.drive) != len(self.t) or not all(0.0 <= d <= 1.0 for d in self.drive)
        ):
            raise ValueError("obs drive must be empty or one value in 0..1 per sample")
        if not math.isfinite(self.stamp) or not all(
            math.isfinite(value)
            for column in (self.t, self.x, self.y, self.spl)
            for value in column
        ):
            raise ValueError("obs has a non-finite value")


class Plan(Message, frozen=True, kw_only=True):
    """What one agent is doing: where it is, where it goes next, what it believes."""

    robot: RobotId
    seq: int
    t: float
    x: float
    y: float
    yaw: float
    waypoint: tuple[float, float] | None
    activity: AgentActivity
    algorithm: str
    expected_source: tuple[float, float] | None = None
    # Observations this agent holds, its own and its peers' (a restarted agent catches up).
    samples: int = 0
    # ObsBatch messages the sender had published when it made this plan: a peer that
    # holds fewer asks the swarm's history, so a lost last batch is not lost for good.
    obs_sent: Annotated[int, msgspec.Meta(ge=0)] = 0

    def __post_init__(self) -> None:
        values = [self.t, self.x, self.y, self.yaw, *(self.waypoint or ())]
        values += list(self.expected_source or ())
        _require_finite("plan", *values)


class Belief(Message, frozen=True, kw_only=True):
    """One agent's belief about the field, for plots and recordings (never for control).

    ``mean_db`` and ``std_db`` hold the posterior on an ``nx`` x ``ny`` grid spanning the
    arena bounds given, row-major with x varying fastest: value ``[iy * nx + ix]`` is at
    ``(x_min + ix * (x_max - x_min) / (nx - 1), y_min + iy * (y_max - y_min) / (ny - 1))``.
    """

    robot: RobotId
    seq: int
    t: float
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    nx: Annotated[int, msgspec.Meta(ge=2, le=201)]
    ny: Annotated[int, msgspec.Meta(ge=2, le=201)]
    mean_db: list[float]
    std_db: list[float]
    expected_source: tuple[float, float] | None = None
    samples: Annotated[int, msgspec.Meta(ge=0)] = 0
    algorithm: str = ""

    def __post_init__(self) -> None:
        if len(self.mean_db) != self.nx * self.ny or len(self.std_db) != self.nx * self.ny:
            raise ValueError("belief grid values do not match nx * ny")
        values = [self.t, self.x_min, self.x_max, self.y_min, self.y_max]
        values += list(self.expected_source or ())
        _require_finite("belief", *values)
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError("belief grid bounds are empty")


WheelReason = Literal[
    "cmd",
    "geofence",
    "no-cmd",
    "agent-gone",
    "mission-not-running",
    "no-mission",
    "no-pose",
    "shutdown",
]


class Wheels(Message, frozen=True, kw_only=True):
    """The wheel speeds the e-puck bridge just sent to a robot, and why.

    ``reason`` is ``cmd`` when the agent's command drives the wheels, ``geofence`` when it
    does with its forward speed cut by the geofence; any other value names the watchdog
    that zeroed them. ``packet`` counts command packets sent on this
    robot's link since the bridge started; ``pose_t`` is the ``Cmd.pose_t`` applied.
    """

    t: float
    left: int
    right: int
    reason: WheelReason
    packet: int
    pose_t: float = -1.0

    def __post_init__(self) -> None:
        _require_finite("wheels", self.t, self.pose_t)


class Battery(Message, frozen=True, kw_only=True):
    """Battery of one robot: the raw ADC value and volts (raw / 819.2)."""

    t: float
    raw: int
    volts: float

    def __post_init__(self) -> None:
        _require_finite("battery", self.t, self.volts)


class Proximity(Message, frozen=True, kw_only=True):
    """The eight infrared proximity sensors (larger is closer) and their ambient light."""

    t: float
    values: list[int]
    ambient: list[int] = []

    def __post_init__(self) -> None:
        _require_finite("proximity", self.t)


LinkPhase = Literal["connecting", "up", "down"]


class LinkState(Message, frozen=True, kw_only=True):
    """The e-puck bridge's TCP link to one robot; sent on every change and every second."""

    t: float
    state: LinkPhase
    address: str
    connects: int = 0
    bad_packets: int = 0
    reason: str = ""

    def __post_init__(self) -> None:
        _require_finite("link state", self.t)


class Tracking(Message, frozen=True, kw_only=True):
    """Whether the motion-capture system sees one robot's body; sent on change and at 1 Hz.

    ``last_seen`` is the stamp of the body's last good frame (-1: never seen).
    """

    t: float
    body: str
    tracked: bool
    last_seen: float = -1.0
    frames: int = 0
    dropped: int = 0
    reason: str = ""

    def __post_init__(self) -> None:
        _require_finite("tracking", self.t, self.last_seen)


class MissionState(Message, frozen=True, kw_only=True):
    """Phase of the mission as the supervisor sees it; ``who`` is the robot that found it."""

    phase: MissionPhase
    t: float
    who: int | None = None
    reason: str = ""

    def __post_init__(self) -> None:
        # An agent on the wall clock takes ``now - t`` as its mission start.
        _require_finite("mission state", self.t)


class Clock(Message, frozen=True, kw_only=True):
    """Simulated time. ``tick`` numbers lockstep steps; agents answer it in ``Cmd.tick``.

    ``sent`` is a barrier: (robot, obs_sent, plans_sent) from the commands the simulator
    applied last. Before handling the tick, an agent waits for and applies exactly those
    peer messages, which makes a lockstep run repeatable whatever the delivery timing.
    ``phase`` repeats the mission phase so that the tick it starts on is exact too;
    ``mic`` says whether microphone packets were published with this tick.
    """

    t: float
    tick: int
    lockstep: bool
    sent: list[tuple[int, int, int]] = []
    phase: MissionPhase | None = None
    mic: bool = False

    def __post_init__(self) -> None:
        if not math.isfinite(self.t) or self.t < 0:
            raise ValueError("clock time must be finite and not negative")


# -- key expressions -------------------------------------------------------------------


def check_namespace(namespace: str) -> str:
    """Return ``namespace`` if it is a single safe key chunk, else raise ``ValueError``."""
    if not _NAMESPACE_RE.match(namespace):
        raise ValueError(
            f"namespace {namespace!r} must be letters, digits, '_', '-' or '.', with no '/'"
        )
    return namespace


class Keys:
    """Key expressions of one mission namespace."""

    def __init__(self, namespace: str) -> None:
        self.namespace = check_namespace(namespace)
        self.prefix = f"{KEY_ROOT}/{namespace}"

    def robot(self, robot: int | str, leaf: str) -> str:
        return f"{self.prefix}/robot/{robot}/{leaf}"

    def pose(self, robot: int | str) -> str:
        return self.robot(robot, "pose")

    def mic(self, robot: int | str) -> str:
        return self.robot(robot, "mic")

    def cmd(self, robot: int | str) -> str:
        return self.robot(robot, "cmd")

    def obs(self, robot: int | str) -> str:
        return self.robot(robot, "obs")

    def plan(self, robot: int | str) -> str:
        return self.robot(robot, "plan")

    def belief(self, robot: int | str) -> str:
        return self.robot(robot, "belief")

    def alive(self, robot: int | str) -> str:
        return self.robot(robot, "alive")

    def wheels(self, robot: int | str) -> str:
        return self.robot(robot, "wheels")

    def battery(self, robot: int | str) -> str:
        return self.robot(robot, "battery")

    def proximity(self, robot: int | str) -> str:
        return self.robot(robot, "proximity")

    def link(self, robot: int | str) -> str:
        return self.robot(robot, "link")

    def tracking(self, robot: int | str) -> str:
        return self.robot(robot, "tracking")

    def history(self, robot: int | str, leaf: str) -> str:
        """Queryable of what the swarm holds of ``robot``'s ``leaf`` (obs, plan); answered
        by every agent for obs (peers keep each other's batches), by the owner for plans."""
        return self.robot(robot, f"{leaf}/history")

    def bridge(self, name: str) -> str:
        """Liveliness token of a bridge daemon (``epuck``, ``mocap``): the supervisor aborts
        the mission when one goes, since nobody can drive (or see) the robots then."""
        return f"{self.prefix}/bridge/{name}"

    @property
    def supervisor(self) -> str:
        """Liveliness token of whoever judges the mission (``swarm-sim``, ``swarm-supervisor``):
        agents stop their robots when it goes."""
        return f"{self.prefix}/supervisor"

    def ready(self, name: str) -> str:
        """Liveliness token of an observer that must not miss the start (``swarm-sim
        --wait-for NAME`` holds the mission until it exists)."""
        return f"{self.prefix}/ready/{name}"

    @property
    def mission(self) -> str:
        return f"{self.prefix}/mission"

    @property
    def clock(self) -> str:
        return f"{self.prefix}/clock"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    def robot_id_of(self, key: str) -> int | None:
        """The robot id in a robot key (``swarm/NS/robot/ID/...``), or None."""
        parts = key.split("/")
        if len(parts) >= 5 and parts[2] == "robot":
            chunk = parts[3]
            # Only the canonical spelling: "01", "+1" or "1_0" must not alias robot 1.
            if chunk.isdigit() and chunk.isascii() and str(int(chunk)) == chunk:
                return int(chunk)
        return None


# -- encoding and decoding at the edge -----------------------------------------------

_encoder = msgspec.msgpack.Encoder()

M = TypeVar("M", bound=Message)

# Every topic and the message type that travels on it; ``swarm-record`` and the docs use it.
MESSAGE_TYPES: dict[str, type[Message]] = {
    "pose": Pose,
    "mic": MicPacket,
    "cmd": Cmd,
    "obs": ObsBatch,
    "plan": Plan,
    "belief": Belief,
    "wheels": Wheels,
    "battery": Battery,
    "proximity": Proximity,
    "link": LinkState,
    "tracking": Tracking,
    "mission": MissionState,
    "clock": Clock,
}


def encode(message: Message) -> bytes:
    return _encoder.encode(message)


class DropCounter:
    """Counts malformed messages per key and logs them at most once per interval per key."""

    def __init__(self, logger: logging.Logger, interval_s: float = 5.0) -> None:
        self.logger = logger
        self.interval_s = interval_s
        self.counts: Counter[str] = Counter()
        self._last_log: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def drop(self, key: str, why: str) -> None:
        self.counts[key] += 1
        now = time.monotonic()
        last = self._last_log.get(key)
        if last is not None and now - last < self.interval_s:
            self._suppressed[key] += 1
            return
        suppressed = self._suppressed.pop(key, 0)
        more = f" (+{suppressed} more since last report)" if suppressed else ""
        self._last_log[key] = now
        self.logger.warning("dropped malformed message on %s: %s%s", key, why, more)


class EdgeDecoder(Generic[M]):
    """Decodes one message type; returns None (and counts) for anything it cannot use."""

    def __init__(self, message_type: type[M], drops: DropCounter) -> None:
        self.message_type = message_type
        self._decoder = msgspec.msgpack.Decoder(message_type)
        self._drops = drops

    def decode(self, key: str, payload: bytes) -> M | None:
        # msgspec raises RecursionError for arrays nested ~1000 deep, even in an ignored field.
        try:
            message = self._decoder.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError, RecursionError) as error:
            self._drops.drop(key, f"{self.message_type.__name__}: {error}")
            return None
        if message.version != PROTOCOL_VERSION:
            self._drops.drop(
                key, f"protocol version {message.version}, expected {PROTOCOL_VERSION}"
            )
            return None
        return message

    def handler(self, on_message: Callable[[str, M], None]) -> Callable[[str, bytes], None]:
        """Wrap a typed handler into a raw (key, payload) handler."""

        def handle(key: str, payload: bytes) -> None:
            message = self.decode(key, payload)
            if message is not None:
                on_message(key, message)

        return handle
