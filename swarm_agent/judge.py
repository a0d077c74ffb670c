"""The mission's rules of success, one implementation for the simulator and the lab.

``sim.world.World`` judges with the true poses, ``swarm-supervisor``
(``bridges.supervisor.judge``) with the tracked ones; the rules are these functions:
found when a robot's centre is within ``success_radius_m`` of the source, timeout at
``time_limit_s``, a collision whenever two bodies start to overlap, and the ideal time
of the paper (the nearest robot driving straight into the success radius).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from swarm_agent.epuck import BODY_DIAMETER_M

# Mission time within this of the limit counts as the limit (sums of float steps).
TIME_EPS_S = 1e-9


def finder(
    positions: Iterable[tuple[int, float, float]], source: tuple[float, float], radius_m: float
) -> int | None:
    """The first robot (in the order given) whose centre is within ``radius_m``."""
    sx, sy = source
    for robot, x, y in positions:
        if math.hypot(x - sx, y - sy) <= radius_m:
            return robot
    return None


def timed_out(mission_time_s: float, limit_s: float) -> bool:
    return mission_time_s >= limit_s - TIME_EPS_S


def overlapping_pairs(positions: Iterable[tuple[int, float, float]]) -> set[tuple[int, int]]:
    """Pairs of bodies that overlap now (plain Python: a few robots, every tick)."""
    limit = BODY_DIAMETER_M**2
    bodies = list(positions)
    pairs = set()
    for i, (a, ax, ay) in enumerate(bodies):
        for b, bx, by in bodies[i + 1 :]:
            dx, dy = ax - bx, ay - by
            if dx * dx + dy * dy < limit:
                pairs.add((a, b) if a < b else (b, a))
    return pairs


def ideal_time_s(
    starts: Mapping[int, tuple[float, float]] | Iterable[tuple[float, float]],
    source: tuple[float, float],
    radius_m: float,
    nominal_speed_mps: float,
) -> float:
    """Time the nearest robot needs to drive straight into the success radius."""
    if nominal_speed_mps <= 0.0:
        raise ValueError("nominal_speed must be positive")
    points = list(starts.values()) if isinstance(starts, Mapping) else list(starts)
    if not points:
        return math.nan
    sx, sy = source
    nearest = min(math.hypot(x - sx, y - sy) for x, y in points)
    return max(nearest - radius_m, 0.0) / nominal_speed_mps
