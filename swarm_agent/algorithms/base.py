"""The plugin interface every search algorithm implements (a public API).

An algorithm is an ask/tell object in the style of Bayesian-optimisation libraries: the
agent runtime *tells* it data (its own samples, peers' samples, peers' planned waypoints)
and *asks* it for the next waypoint when the robot arrives. The algorithm never owns time,
I/O, threads or motion: it does not read clocks, talk to Zenoh, sleep or drive the robot.
That keeps it testable in a plain loop and lets the simulator's fast path run thousands of
missions with the same code that runs on the robots.

Writing a plugin:

1. Subclass ``SearchAlgorithm``; set ``name`` (the name missions use) and, if it has
   settings, ``Params`` (a frozen ``msgspec.Struct`` with ``forbid_unknown_fields=True``;
   defaults for every field; constraints with ``msgspec.Meta``).
2. Implement ``tell`` and ``ask``; override ``tell_plan``/``forget`` only if the default
   bookkeeping in ``peer_plans`` is not enough (call ``super()`` when you do).
3. Draw every random number from ``context.rng``: the runtime seeds it per robot, so a
   mission is reproducible from its seed.
4. Register the class in your distribution's ``pyproject.toml``::

       [project.entry-points."swarm_search.algorithms"]
       my-search = "my_package.module:MySearch"

   The entry-point name is what a mission file's ``mission.algorithm`` selects, and
   ``[algorithms.my-search]`` holds its parameters.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import msgspec
import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_agent.config import Arena
from swarm_agent.protocol import ObsBatch

FloatArray = NDArray[np.float64]
Point = tuple[float, float]


def finite_point(value: object) -> Point | None:
    """A plugin's point as two finite floats, or None (anything else: it goes on the wire)."""
    try:
        x, y = (float(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        return None
    return (x, y) if math.isfinite(x) and math.isfinite(y) else None


@dataclass(frozen=True)
class AlgorithmContext:
    """What an algorithm may know about its mission, fixed for the mission's length.

    ``rng`` is this robot's own generator (``registry.context_seed``); it is the only
    source of randomness an algorithm should use. ``robots`` is the team size at start
    (peers may leave; see ``SearchAlgorithm.forget``).
    """

    robot_id: int
    robots: int
    arena: Arena
    margin_m: float
    nominal_speed_mps: float
    decision_horizon_s: float
    rng: np.random.Generator
    success_radius_m: float = 0.2

    def __post_init__(self) -> None:
        if self.margin_m < 0:
            raise ValueError("margin_m must not be negative")
        width = self.arena.x_max - self.arena.x_min
        height = self.arena.y_max - self.arena.y_min
        if 2 * self.margin_m >= min(width, height):
            raise ValueError("margin_m leaves no room in the arena")
        if self.nominal_speed_mps <= 0 or self.decision_horizon_s <= 0:
            raise ValueError("nominal speed and decision horizon must be positive")
        if self.success_radius_m < 0:
            raise ValueError("success_radius_m must not be negative")

    @property
    def max_step_m(self) -> float:
        """The longest step between consecutive waypoints, V*T (paper eq. 3)."""
        return self.nominal_speed_mps * self.decision_horizon_s


def _column(values: ArrayLike) -> FloatArray:
    """A read-only 1-D float64 view; the caller's own array is left writable."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise ValueError("sample columns must be one-dimensional")
    view = array.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True, eq=False)
class Samples:
    """Filtered signal samples taken along a trajectory: time (s), position (m), SPL (dB),
    and ``drive``: how fast the wheels turned while each was heard (0..1 of the firmware
    limit; zeros when the sender did not say).

    Columns are read-only float64 arrays of equal length, in the order they were taken.
    """

    t: FloatArray
    x: FloatArray
    y: FloatArray
    spl: FloatArray
    drive: FloatArray = field(default_factory=lambda: np.empty(0))

    def __post_init__(self) -> None:
        if len(self.drive) == 0:  # not told: heard standing still
            object.__setattr__(self, "drive", np.zeros(len(np.atleast_1d(self.t))))
        for name in ("t", "x", "y", "spl", "drive"):
            object.__setattr__(self, name, _column(getattr(self, name)))
        if not len(self.t) == len(self.x) == len(self.y) == len(self.spl) == len(self.drive):
            raise ValueError("sample columns differ in length")

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def empty(cls) -> Samples:
        return cls(t=np.empty(0), x=np.empty(0), y=np.empty(0), spl=np.empty(0))

    @classmethod
    def from_obs(cls, batch: ObsBatch) -> Samples:
        """The samples of one received ``ObsBatch`` (its ``robot`` is not kept here)."""
        return cls(
            t=np.asarray(batch.t, dtype=np.float64),
            x=np.asarray(batch.x, dtype=np.float64),
            y=np.asarray(batch.y, dtype=np.float64),
            spl=np.asarray(batch.spl, dtype=np.float64),
            drive=np.asarray(batch.drive, dtype=np.float64),
        )

    @classmethod
    def concatenate(cls, parts: Iterable[Samples]) -> Samples:
        """All ``parts`` one after the other; no parts gives an empty ``Samples``."""
        parts = list(parts)
        if not parts:
            return cls.empty()
        return cls(
            t=np.concatenate([p.t for p in parts]),
            x=np.concatenate([p.x for p in parts]),
            y=np.concatenate([p.y for p in parts]),
            spl=np.concatenate([p.spl for p in parts]),
            drive=np.concatenate([p.drive for p in parts]),
        )


@dataclass(frozen=True)
class Proposal:
    """An algorithm's answer: the next waypoint, and optionally where it believes the
    source is (published in the plan for monitoring; never used for control).

    A waypoint within the arrival tolerance of the robot means "stay": the robot holds
    for ``wait_s`` seconds (1 s when None) and asks again, e.g. to gather data first.
    """

    waypoint: Point
    expected_source: Point | None = None
    wait_s: float | None = None


@dataclass(frozen=True, eq=False)
class BeliefMap:
    """An algorithm's belief on a grid over the arena, for plots (``belief_map``).

    ``mean_db`` and ``std_db`` have shape (ny, nx): row ``iy`` is at
    ``y_min + iy * (y_max - y_min) / (ny - 1)``, column ``ix`` likewise in x.
    """

    mean_db: FloatArray
    std_db: FloatArray
    expected_source: Point | None
    samples: int


class NoParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Parameters of an algorithm that has none: any key in the mission file is an error."""


class SearchAlgorithm(abc.ABC):
    """Base of every search algorithm: observe data (``tell``), propose a waypoint (``ask``).

    The runtime promises:

    - one instance per robot and mission, created with this robot's ``AlgorithmContext``
      and a validated instance of ``Params``;
    - one call at a time, never concurrently (the runtime may call from a worker thread
      so that planning does not stall the control loop, so keep no thread-local state);
    - ``tell`` with this robot's own samples (``robot == context.robot_id``) as they are
      taken, and, when ``uses_peer_data`` is true, with each peer's samples as they arrive
      (possibly late, out of order between peers, never duplicated);
    - ``tell_plan`` with peers' planned waypoints (None when a peer has none), ``forget``
      when a peer leaves the mission;
    - ``ask`` when the robot has reached its waypoint (or has none yet), with its current
      position and the mission time in seconds.

    The algorithm promises: ``ask`` returns a waypoint inside the arena minus the margin
    (use ``clip``) and, unless documented otherwise, at most ``context.max_step_m`` away
    from ``position``; it is quick enough to run at every arrival; it owns no time, I/O,
    threads or motion, and draws randomness only from ``context.rng``.
    """

    name: ClassVar[str]
    """The entry-point name missions select this algorithm by."""

    Params: ClassVar[type[msgspec.Struct]] = NoParams
    """Parameter struct decoded from ``[algorithms.<name>]`` of the mission file."""

    uses_peer_data: ClassVar[bool] = True
    """False tells the runtime it may skip ``tell`` for peers' samples (saves work)."""

    def __init__(self, context: AlgorithmContext, params: msgspec.Struct | None = None) -> None:
        """Keep the context and the parameters (``Params()`` defaults when None)."""
        params_type = type(self).Params
        if params is None:
            params = params_type()
        elif not isinstance(params, params_type):
            raise TypeError(
                f"{type(self).__name__} expects {params_type.__name__}, got {type(params).__name__}"
            )
        self.context = context
        self.params: Any = params
        self.peer_plans: dict[int, Point] = {}

    @abc.abstractmethod
    def tell(self, robot: int, samples: Samples) -> None:
        """Take in samples of ``robot``: own when ``robot == context.robot_id``, else a peer's.

        Called often (own samples arrive in small batches along the path), so keep it
        incremental; do not rescan everything seen so far.
        """

    def tell_plan(self, robot: int, waypoint: Point | None) -> None:
        """Record a peer's planned waypoint (None: it has none). Own plans are ignored."""
        if robot == self.context.robot_id:
            return
        if waypoint is None:
            self.peer_plans.pop(robot, None)
        else:
            self.peer_plans[robot] = (float(waypoint[0]), float(waypoint[1]))

    def forget(self, robot: int) -> None:
        """A peer left the mission: drop its plan. Its samples remain valid data."""
        self.peer_plans.pop(robot, None)

    @abc.abstractmethod
    def ask(self, position: Point, t: float) -> Proposal:
        """The next waypoint for a robot at ``position`` at mission time ``t`` (seconds)."""

    def belief_map(self, nx: int, ny: int) -> BeliefMap | None:
        """The belief on an ``nx`` x ``ny`` grid over the arena, or None if the algorithm
        has none (the default). Called at a low rate, between decisions."""
        return None

    def clip(self, x: float, y: float) -> Point:
        """``(x, y)`` moved to the nearest point of the arena minus the margin."""
        cx, cy = self.context.arena.clamp(float(x), float(y), self.context.margin_m)
        return cx, cy
