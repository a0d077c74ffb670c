"""Decision latency of one planner at one sample count, measured in this process.

A decision is what the agent runtime does when its robot arrives at a waypoint
(``AgentCore.run_decision``): tell the planner the samples that came in since the last
decision, tell it the peers' planned waypoints, then ask it for the next waypoint. The
planner's cost grows with the samples it holds, so the protocol brings it to ``n - K*b``
samples untimed and then times ``K`` decisions that each add ``b`` more, ending at exactly
``n``. Peak memory is read from this process, so run one measurement per fresh process
(``sim.bench.worker``) for it to be that of one planner at one ``n``.
"""

from __future__ import annotations

import gc
import resource
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from sim.bench.data import DecisionData, FloatArray, generate
from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import Point, Samples, SearchAlgorithm
from swarm_agent.config import MissionFile

ROBOT_ID = 0
DEFAULT_DECISIONS = 20
SLOW_PLANNER_DECISIONS = {"naive-gp": 5}
"""Planners whose decisions take seconds at large n get fewer of them by default."""

MIN_BATCH, MAX_BATCH, SAMPLES_PER_BATCH_STEP = 4, 40, 50


@dataclass(frozen=True)
class DecisionResult:
    """One row of ``decision.json``."""

    planner: str
    n: int
    p50_ms: float
    p95_ms: float
    peak_rss_mb: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> DecisionResult:
        return cls(
            planner=str(data["planner"]),
            n=int(data["n"]),
            p50_ms=float(data["p50_ms"]),
            p95_ms=float(data["p95_ms"]),
            peak_rss_mb=float(data["peak_rss_mb"]),
        )


def default_decisions(planner: str) -> int:
    """K when ``--decisions`` is not given."""
    return SLOW_PLANNER_DECISIONS.get(planner, DEFAULT_DECISIONS)


def batch_size(n: int) -> int:
    """b, the new samples per timed decision: ``clip(n // 50, 4, 40)``."""
    return min(max(n // SAMPLES_PER_BATCH_STEP, MIN_BATCH), MAX_BATCH)


def warm_samples(n: int, decisions: int) -> int:
    """``n - K*b``, the samples told untimed; ``ValueError`` unless at least one."""
    if decisions < 1:
        raise ValueError("decisions must be 1 or more")
    warm = n - decisions * batch_size(n)
    if warm < 1:
        need = decisions * batch_size(n) + 1
        raise ValueError(
            f"n = {n} is too small for {decisions} decisions of {batch_size(n)} samples "
            f"(needs at least {need})"
        )
    return warm


def build_planner(name: str, mission: MissionFile, seed: int, robots: int) -> SearchAlgorithm:
    """Planner ``name`` for robot 0, built as ``swarm-agent`` builds it from the mission file."""
    return registry.create_for_mission(name, mission, ROBOT_ID, seed, robots=robots)


@dataclass(frozen=True)
class _Decision:
    """Everything one decision passes to the planner, prepared before the clock starts."""

    batches: list[tuple[int, Samples]]
    plans: list[tuple[int, Point]]
    position: Point
    t: float


def run_decisions(
    planner: SearchAlgorithm, data: DecisionData, decisions: int, flush_s: float = 1.0
) -> FloatArray:
    """Seconds each of ``decisions`` timed decisions took; the planner ends with all of
    ``data`` (peers' samples only if ``planner.uses_peer_data``, as in the runtime).

    Untimed first: the first ``n - K*b`` samples in ``flush_s`` batches per robot (one
    ``ObsBatch`` per robot and flush period), the peers' plans and one warm-up ``ask``.
    Each timed decision tells the next ``b`` samples (one ``tell`` per robot), the peers'
    current waypoints, and asks at robot 0's latest position and the latest sample time.
    """
    n = len(data)
    warm = warm_samples(n, decisions)
    b = batch_size(n)
    windows = np.floor(data.t[:warm] / flush_s).astype(np.int64)
    starts = np.flatnonzero(np.diff(windows, prepend=windows[0] - 1))
    for start, end in zip(starts, [*starts[1:], warm], strict=True):
        _tell(planner, _batches(data, int(start), int(end)))
    warm_up = _prepare(data, warm, warm)
    _plan(planner, warm_up.plans)
    planner.ask(warm_up.position, warm_up.t)
    timed = [_prepare(data, warm + k * b, warm + (k + 1) * b) for k in range(decisions)]
    gc.collect()  # the set-up's garbage is not the first decision's cost

    seconds = np.empty(decisions)
    clock = time.perf_counter
    for k, decision in enumerate(timed):
        started = clock()
        _tell(planner, decision.batches)
        _plan(planner, decision.plans)
        _ask_for_a_move(planner, decision.position, decision.t)
        seconds[k] = clock() - started
    return seconds


MAX_HOLDS = 3


def _ask_for_a_move(planner: SearchAlgorithm, position: Point, t: float) -> None:
    """Ask as the runtime does until the planner proposes a move: a planner that first
    holds (``bs-r`` listens at each arrival) is timed for the hold's answer and the
    move's, not for the hold's answer alone."""
    proposal = planner.ask(position, t)
    for _ in range(MAX_HOLDS):
        if proposal.wait_s is None:
            return
        t += proposal.wait_s
        proposal = planner.ask(position, t)


def _batches(data: DecisionData, start: int, end: int) -> list[tuple[int, Samples]]:
    """Samples ``start:end`` as one ``Samples`` per robot, own robot first."""
    robot = data.robot[start:end]
    out = []
    for r in range(data.robots):
        pick = np.flatnonzero(robot == r) + start
        if len(pick):
            out.append(
                (r, Samples(t=data.t[pick], x=data.x[pick], y=data.y[pick], spl=data.spl[pick]))
            )
    return out


def _prepare(data: DecisionData, start: int, end: int) -> _Decision:
    """The decision taken right after sample ``end - 1`` arrived, telling ``start:end``."""
    own = np.flatnonzero(data.robot[:end] == ROBOT_ID)
    last_own = int(own[-1])
    waypoints = data.peer_waypoints[end - 1]
    plans = [(j + 1, (float(wx), float(wy))) for j, (wx, wy) in enumerate(waypoints)]
    return _Decision(
        batches=_batches(data, start, end),
        plans=plans,
        position=(float(data.x[last_own]), float(data.y[last_own])),
        t=float(data.t[end - 1]),
    )


def _tell(planner: SearchAlgorithm, batches: list[tuple[int, Samples]]) -> None:
    for robot, samples in batches:
        if robot == ROBOT_ID or planner.uses_peer_data:
            planner.tell(robot, samples)


def _plan(planner: SearchAlgorithm, plans: list[tuple[int, Point]]) -> None:
    for robot, waypoint in plans:
        planner.tell_plan(robot, waypoint)


def percentiles_ms(seconds: FloatArray) -> tuple[float, float]:
    """p50 and p95 in milliseconds (numpy's linear interpolation)."""
    p50, p95 = np.percentile(seconds * 1000.0, [50.0, 95.0], method="linear")
    return float(p50), float(p95)


def peak_rss_mb() -> float:
    """This process's peak resident set size so far, in MB (ru_maxrss is KiB on Linux)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0


def measure(
    planner: str, n: int, *, decisions: int, seed: int, mission: MissionFile
) -> DecisionResult:
    """One (planner, n) measurement in this process, with one BLAS thread as the agents."""
    data = generate(n, seed, mission)
    with threadpool_limits(limits=1):
        algorithm = build_planner(planner, mission, seed, data.robots)
        seconds = run_decisions(algorithm, data, decisions, mission.agent.obs_flush_s)
    p50, p95 = percentiles_ms(seconds)
    return DecisionResult(planner=planner, n=n, p50_ms=p50, p95_ms=p95, peak_rss_mb=peak_rss_mb())
