"""Realistic planner input for benchmarks: a team driving random-waypoint paths.

A planner's cost depends on how many samples it holds and where they lie, so the decision
benchmark feeds it data shaped like a mission's: every robot samples at the agent's rate
while driving at the nominal speed, and the level comes from the simulator's own sound
field and noise (``sim.source``), not from a copy of its formulas. Generation is a pure
function of its arguments: the same seed gives the same arrays, and the data for ``n``
samples is the first ``n`` samples of the data for any larger ``n`` (every robot draws from
its own streams, tick by tick), so a sweep over ``n`` grows one mission rather than
sampling unrelated ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from sim.source import MIC_COUNT, SoundField
from swarm_agent.config import MissionFile, load_mission, replace
from swarm_agent.epuck import MAX_WHEEL_SPEED_MPS

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Point = tuple[float, float]
BenchNoise = Literal["clean", "noisy"]

PAPER_MISSION = Path(__file__).resolve().parents[1] / "examples" / "paper.toml"  # shipped
"""The paper's mission file (arena, p0, nominal speed), next to the package in a checkout."""

SOURCE_XY: Point = (0.85, 0.85)
"""The source of the paper's cases C1, C2 and RW."""

ROBOTS = 4

_PATH_STREAM, _NOISE_STREAM = 0, 1
_WAYPOINT_CHUNK = 64


@dataclass(frozen=True, eq=False)
class DecisionData:
    """``n`` samples of a team in time order, plus what each robot's peers planned.

    Sample ``i`` was taken by robot ``robot[i]`` at time ``t[i]`` (s) at ``(x[i], y[i])``
    (m) with level ``spl[i]`` (dB). Within a tick the robots come in id order, so the
    samples are interleaved: ``robots * rate_hz`` of them per second of mission.
    ``peer_waypoints[i, j - 1]`` is the waypoint robot ``j`` (1 .. robots - 1) was driving
    to at ``t[i]``.
    """

    t: FloatArray
    robot: IntArray
    x: FloatArray
    y: FloatArray
    spl: FloatArray
    peer_waypoints: FloatArray
    robots: int

    def __len__(self) -> int:
        return len(self.t)


def paper_mission() -> MissionFile:
    """The mission file the benchmark uses; raises ``ConfigError`` if it is missing."""
    return load_mission(PAPER_MISSION)


def generate(
    n: int,
    seed: int,
    mission: MissionFile,
    *,
    robots: int = ROBOTS,
    noise: BenchNoise = "noisy",
    source_xy: Point = SOURCE_XY,
) -> DecisionData:
    """``n`` samples of ``robots`` robots on random-waypoint paths in ``mission.arena``.

    Each robot starts at a uniform point of the arena minus ``agent.arena_margin_m``,
    drives straight at ``agent.nominal_speed_mps`` to a uniform waypoint there, then to
    the next, and samples every ``1 / agent.sample_rate_hz`` s from t = 0. The level is
    ``SoundField.true_spl`` of a source at ``source_xy`` with ``mission.source``'s p0,
    plus one packet of the ``noise`` variant's noise per sample (``SoundField.noise``).
    """
    if n < 1:
        raise ValueError("n must be 1 or more")
    if robots < 1:
        raise ValueError("robots must be 1 or more")
    if seed < 0:
        raise ValueError("seed must not be negative")
    if noise not in ("clean", "noisy"):
        # lab-like noise differs per microphone; one level per sample would need the
        # agent's signal pipeline, which this generator does not run.
        raise ValueError(f"noise must be 'clean' or 'noisy', got {noise!r}")
    agent = mission.agent
    ticks = -(-n // robots)
    t_tick = np.arange(ticks, dtype=np.float64) / agent.sample_rate_hz
    field = SoundField(replace(mission.source, noise=noise), position=source_xy)
    driving = agent.nominal_speed_mps / MAX_WHEEL_SPEED_MPS

    x = np.empty((ticks, robots))
    y = np.empty((ticks, robots))
    spl = np.empty((ticks, robots))
    waypoints = np.empty((ticks, robots, 2))
    for r in range(robots):
        path_rng = _stream(seed, r, _PATH_STREAM)
        noise_rng = _stream(seed, r, _NOISE_STREAM)
        x[:, r], y[:, r], waypoints[:, r] = _drive(mission, path_rng, t_tick)
        true = field.true_spl(x[:, r], y[:, r])
        for k in range(ticks):
            levels = field.noisy_levels([float(true[k])] * MIC_COUNT, driving, noise_rng)
            spl[k, r] = levels[0]  # clean and noisy offset all four microphones alike

    return DecisionData(
        t=np.repeat(t_tick, robots)[:n],
        robot=np.tile(np.arange(robots, dtype=np.int64), ticks)[:n],
        x=x.reshape(-1)[:n],
        y=y.reshape(-1)[:n],
        spl=spl.reshape(-1)[:n],
        peer_waypoints=np.repeat(waypoints[:, 1:], robots, axis=0)[:n],
        robots=robots,
    )


def _stream(seed: int, robot: int, stream: int) -> np.random.Generator:
    """One robot's own generator for one purpose, independent of the team size and ``n``."""
    return np.random.default_rng(np.random.SeedSequence([seed, robot, stream]))


def _drive(
    mission: MissionFile, rng: np.random.Generator, t: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions at times ``t`` along a random-waypoint polyline, and the waypoint ahead.

    The robot covers arc length ``speed * t``; a sample interval that turns a corner moves
    it less than that in a straight line, so it never exceeds the nominal speed.
    """
    arena, margin = mission.arena, mission.agent.arena_margin_m
    low = (arena.x_min + margin, arena.y_min + margin)
    high = (arena.x_max - margin, arena.y_max - margin)
    s = mission.agent.nominal_speed_mps * t
    needed = float(s[-1]) if len(s) else 0.0
    chunks: list[FloatArray] = []
    covered = 0.0
    while covered <= needed:
        chunk = rng.uniform(low, high, size=(_WAYPOINT_CHUNK, 2))
        chunks.append(chunk)
        points = np.concatenate(chunks)
        covered = float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
    points = np.concatenate(chunks)
    legs = np.diff(points, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    leg = np.searchsorted(starts, s, side="right") - 1
    fraction = (s - starts[leg]) / np.maximum(lengths[leg], 1e-12)
    position = points[leg] + fraction[:, None] * legs[leg]
    return position[:, 0], position[:, 1], points[leg + 1]
