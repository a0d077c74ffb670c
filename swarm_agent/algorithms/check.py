"""The algorithm contract of docs/algorithms.md, checked: one conformance run over any
registered algorithm, built-in or plugin (``swarm-agent --check-algorithm NAME``).

What scikit-learn's ``check_estimator`` is for estimators: a plugin author learns that
a waypoint left the arena, or that a mission is not reproducible from its seed, from one
command instead of from a lab run. The check drives the algorithm through a short
synthetic mission in a plain loop (no Zenoh, no processes): robot 0 of four on the
mission's arena, a point source, peers whose samples and plans arrive as the runtime
delivers them, one peer that leaves. It runs that mission twice from the same seed, with
the global random generators disturbed in between.

Broken promises are ``problems``; what is allowed but worth knowing (steps longer than
V*T, the time per decision) are ``notes``. Speed is never a problem here: it depends on
the machine.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import (
    AlgorithmContext,
    BeliefMap,
    Point,
    Proposal,
    Samples,
    SearchAlgorithm,
    finite_point,
)
from swarm_agent.config import MissionFile
from swarm_agent.errors import ConfigError

ROBOTS = 4
DECISIONS = 40
LEAVING_PEER = 3
"""This peer is forgotten halfway through, as when its liveliness token goes."""

SAMPLE_SPACING_M = 0.05
STAY_S = 1.0
"""How long the runtime holds a robot whose waypoint is where it stands (``wait_s`` None)."""

NOT_A_PARAMETER = "no_such_parameter_of_any_algorithm"

Flown = tuple[Point, Point | None, float | None]
"""One ask's answer as the seed check compares it: waypoint, expected source, wait."""


@dataclass
class CheckReport:
    """What the check found: ``problems`` break the contract, ``notes`` do not."""

    name: str
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        verdict = "keeps the contract" if self.ok else f"{len(self.problems)} problem(s)"
        return [
            f"{self.name}: {verdict}",
            *(f"  problem: {p}" for p in self.problems),
            *(f"  note: {n}" for n in self.notes),
        ]


def _level_db(x: float, y: float, source: Point) -> float:
    """A point source on the arena, 50 dB at 1 m."""
    return 50.0 - 20.0 * math.log10(max(math.dist((x, y), source), 0.05))


def _path(start: Point, end: Point, t0: float, speed: float) -> tuple[list[Point], list[float]]:
    """Sample points from ``start`` to ``end`` (excluding ``start``) and their times."""
    distance = math.dist(start, end)
    steps = max(1, math.ceil(distance / SAMPLE_SPACING_M))
    points = [
        (start[0] + (end[0] - start[0]) * k / steps, start[1] + (end[1] - start[1]) * k / steps)
        for k in range(1, steps + 1)
    ]
    times = [t0 + distance / speed * k / steps for k in range(1, steps + 1)]
    return points, times


class _Mission:
    """The synthetic mission: robot 0 is the algorithm under test, peers follow fixed
    tours, and every sample carries seeded noise that does not come from the context."""

    def __init__(self, context: AlgorithmContext) -> None:
        arena, margin = context.arena, context.margin_m
        self.context = context
        self.lo = (arena.x_min + margin, arena.y_min + margin)
        self.hi = (arena.x_max - margin, arena.y_max - margin)
        self.source = (
            self.lo[0] + 0.8 * (self.hi[0] - self.lo[0]),
            self.lo[1] + 0.85 * (self.hi[1] - self.lo[1]),
        )
        self.noise = np.random.default_rng(12345)
        corners = [self.lo, (self.hi[0], self.lo[1]), self.hi, (self.lo[0], self.hi[1])]
        centre = ((self.lo[0] + self.hi[0]) / 2, (self.lo[1] + self.hi[1]) / 2)
        self.tours = {
            peer: [centre, corners[peer % 4], corners[(peer + 1) % 4]] for peer in (1, 2, 3)
        }

    def samples(self, points: list[Point], times: list[float], drive: float) -> Samples:
        xs, ys = np.array([p[0] for p in points]), np.array([p[1] for p in points])
        spl = [_level_db(x, y, self.source) for x, y in points]
        noisy = np.asarray(spl) + self.noise.normal(0.0, 1.5, len(points))
        return Samples(t=np.asarray(times), x=xs, y=ys, spl=noisy, drive=np.full(len(xs), drive))

    def peer_leg(self, peer: int, decision: int, t: float) -> tuple[Samples, Point]:
        tour = self.tours[peer]
        start, end = tour[decision % len(tour)], tour[(decision + 1) % len(tour)]
        points, times = _path(start, end, t, self.context.nominal_speed_mps)
        return self.samples(points[-8:], times[-8:], drive=0.5), end


class _Broken(Exception):
    """A promise was broken; the problem is in the report and the run stops."""


def _call(report: CheckReport, what: str, call: Callable[..., Any], *args: Any) -> Any:
    """``call(*args)``; an exception becomes a problem naming ``what`` (and ``_Broken``)."""
    try:
        return call(*args)
    except Exception as error:  # any exception breaks the contract: name it
        report.problems.append(f"{what} raised {type(error).__name__}: {error}")
        raise _Broken from error


def _broken(report: CheckReport, problem: str) -> _Broken:
    report.problems.append(problem)
    return _Broken()


def _checked(report: CheckReport, mission: _Mission, proposal: Any, decision: int) -> Flown:
    """A proposal as the seed check compares it, once it keeps the contract."""
    where = f"ask #{decision}"
    if not isinstance(proposal, Proposal):
        raise _broken(report, f"{where} returned {type(proposal).__name__}, not a Proposal")
    if finite_point(proposal.waypoint) is None:
        raise _broken(report, f"{where}: waypoint {proposal.waypoint!r} is not two finite numbers")
    x, y = (float(v) for v in proposal.waypoint)
    inside = 1e-9
    if not (
        mission.lo[0] - inside <= x <= mission.hi[0] + inside
        and mission.lo[1] - inside <= y <= mission.hi[1] + inside
    ):
        raise _broken(
            report,
            f"{where}: waypoint ({x:.3f}, {y:.3f}) is outside the arena minus the margin "
            "(use self.clip)",
        )
    source = proposal.expected_source
    if source is not None and finite_point(source) is None:
        raise _broken(report, f"{where}: expected_source {source!r} is not two finite numbers")
    wait = proposal.wait_s
    if wait is not None and not (
        isinstance(wait, int | float) and math.isfinite(wait) and wait >= 0
    ):
        raise _broken(report, f"{where}: wait_s {wait!r} is not a finite number >= 0")
    expected = None if source is None else (float(source[0]), float(source[1]))
    return (x, y), expected, None if wait is None else float(wait)


def _check_belief_map(report: CheckReport, algorithm: SearchAlgorithm) -> None:
    nx, ny = 7, 5
    belief = _call(report, "belief_map", algorithm.belief_map, nx, ny)
    if belief is None:
        return
    if not isinstance(belief, BeliefMap):
        raise _broken(report, f"belief_map returned {type(belief).__name__}, not a BeliefMap")
    for name in ("mean_db", "std_db"):
        array = np.asarray(getattr(belief, name))
        if array.shape != (ny, nx):
            raise _broken(
                report, f"belief_map({nx}, {ny}).{name} has shape {array.shape}, not {(ny, nx)}"
            )
        if not np.all(np.isfinite(array)):
            raise _broken(report, f"belief_map.{name} holds non-finite values")


@dataclass
class _Flight:
    """What one run of the synthetic mission gave."""

    answers: list[Flown] = field(default_factory=list)
    steps_m: list[float] = field(default_factory=list)
    ask_s: list[float] = field(default_factory=list)


def _fly(
    report: CheckReport, algorithm: SearchAlgorithm, mission: _Mission, decisions: int
) -> _Flight:
    """The mission in a plain loop, as the runtime calls an algorithm: peers' samples and
    plans, then an ask at each arrival, then the samples of the leg driven."""
    flight = _Flight()
    me, speed = algorithm.context.robot_id, algorithm.context.nominal_speed_mps
    position = ((mission.lo[0] + mission.hi[0]) / 2, (mission.lo[1] + mission.hi[1]) / 2)
    t = 0.0
    _call(report, "tell (own samples)", algorithm.tell, me, mission.samples([position], [t], 0.0))
    for decision in range(decisions):
        for peer in range(1, ROBOTS):
            if peer == LEAVING_PEER and decision >= decisions // 2:
                continue
            samples, target = mission.peer_leg(peer, decision, t)
            _call(report, f"tell (peer {peer})", algorithm.tell, peer, samples)
            _call(report, "tell_plan", algorithm.tell_plan, peer, target)
        if decision == decisions // 2:
            _call(report, "forget", algorithm.forget, LEAVING_PEER)
        started = time.perf_counter()
        proposal = _call(report, f"ask #{decision}", algorithm.ask, position, t)
        flight.ask_s.append(time.perf_counter() - started)
        answer = _checked(report, mission, proposal, decision)
        flight.answers.append(answer)
        waypoint, _, wait = answer
        flight.steps_m.append(math.dist(position, waypoint))
        if flight.steps_m[-1] < 1e-6:  # stay: the runtime holds the robot, then asks again
            t += STAY_S if wait is None else wait
            own = mission.samples([position], [t], 0.0)
        else:
            points, times = _path(position, waypoint, t, speed)
            own = mission.samples(points, times, 1.0)
            position, t = waypoint, times[-1]
        _call(report, "tell (own samples)", algorithm.tell, me, own)
    return flight


def _registration(report: CheckReport, cls: type[SearchAlgorithm], name: str) -> None:
    if getattr(cls, "name", None) != name:
        report.problems.append(
            f"the class's name is {getattr(cls, 'name', None)!r}, not the registered {name!r} "
            "(plans and reports carry the class's name)"
        )
    _call(report, "Params() with the defaults", cls.Params)
    try:
        registry.parse_params(name, cls, {NOT_A_PARAMETER: 1})
    except ConfigError:
        return
    report.problems.append(
        "Params accepts a key it does not have (use forbid_unknown_fields=True): "
        "a misspelt setting would pass silently"
    )


def _new(
    cls: type[SearchAlgorithm], mission: MissionFile, params: Any, seed: int
) -> SearchAlgorithm:
    return cls(registry.mission_context(mission, 0, seed, robots=ROBOTS), params)


def _disturb_global_generators(seed: int) -> None:
    """Reseed the generators an algorithm must not use, differently for each run: a run
    that depends on them then differs from the other."""
    random.seed(seed)
    np.random.seed(seed)  # the legacy global generator: what is checked


def check_algorithm(
    name: str,
    *,
    cls: type[SearchAlgorithm] | None = None,
    mission: MissionFile | None = None,
    params: Mapping[str, Any] | None = None,
    seed: int = 0,
    decisions: int = DECISIONS,
) -> CheckReport:
    """Check algorithm ``name`` (the registered one, or ``cls``) against the contract.

    ``mission`` gives the arena and agent settings (default: the paper's) and, unless
    ``params`` is given, the ``[algorithms.NAME]`` table; ``decisions`` is the number of
    asks per run. Raises ``ConfigError`` when the algorithm cannot be loaded or its
    parameters are invalid: nothing to check then.
    """
    mission = mission or MissionFile()
    cls = cls or registry.algorithm_class(name)
    table = mission.algorithms.get(name, {}) if params is None else params
    parsed = registry.parse_params(name, cls, table)  # bad parameters: the user's error
    report = CheckReport(name)
    threads = threading.active_count()
    try:
        _registration(report, cls, name)
        flights = []
        for disturbance in (1, 2):
            _disturb_global_generators(disturbance)
            algorithm = _call(report, "__init__", _new, cls, mission, parsed, seed)
            flights.append(_fly(report, algorithm, _Mission(algorithm.context), decisions))
            if len(flights) == 1:
                _check_belief_map(report, algorithm)
    except _Broken:
        return report
    first, second = (flight.answers for flight in flights)
    if first != second:
        differ = next(k for k, (a, b) in enumerate(zip(first, second, strict=True)) if a != b)
        report.problems.append(
            f"two runs from the same seed differ from ask #{differ} on: some randomness does "
            "not come from context.rng, or state outlives the instance"
        )
    if threading.active_count() > threads:
        report.problems.append(
            f"{threading.active_count() - threads} thread(s) started and still running: "
            "an algorithm starts no threads"
        )
    _notes(report, algorithm.context, flights[0])
    return report


def _notes(report: CheckReport, context: AlgorithmContext, flight: _Flight) -> None:
    longest = max(flight.steps_m, default=0.0)
    if longest > context.max_step_m + 1e-9:
        report.notes.append(
            f"steps up to {longest:.2f} m, above V*T = {context.max_step_m:.2f} m "
            "(allowed when the algorithm documents it)"
        )
    p50, p95 = np.percentile(flight.ask_s, [50, 95])
    report.notes.append(
        f"{len(flight.ask_s)} asks: p50 {1000 * p50:.1f} ms, p95 {1000 * p95:.1f} ms, "
        f"max {1000 * max(flight.ask_s):.1f} ms on this machine"
    )
