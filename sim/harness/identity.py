"""Whether two runs of one spec made the same mission: the proof that the backends agree.

The in-process engine and the processes over Zenoh drive the same lockstep rules, so the
same spec must give the same outcome, mission time, finder, collisions and trajectories,
tick for tick. ``differences`` says what differs; ``swarm-mission campaign --check N``
runs a sample of an in-process campaign again as processes and compares.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from sim.harness.results import RunResult
from swarm_agent.summary import MissionSummary

# The results-row fields the two backends must agree on; the summaries' starts and
# trajectories too (phase, finder, time and collisions are in the row).
ROW_FIELDS = ("outcome", "mission_time_s", "found_by", "collisions", "ideal_time_s")


def differences(
    row_a: RunResult,
    summary_a: MissionSummary | None,
    row_b: RunResult,
    summary_b: MissionSummary | None,
) -> list[str]:
    """What differs between two runs, one short line per field (empty: identical)."""
    found = [
        f"{name}: {getattr(row_a, name)!r} != {getattr(row_b, name)!r}"
        for name in ROW_FIELDS
        if not _same(getattr(row_a, name), getattr(row_b, name))
    ]
    if summary_a is None or summary_b is None:
        return [*found, "a summary is missing"]
    if summary_a.starts != summary_b.starts:
        found.append("starts differ")
    if summary_a.trajectories != summary_b.trajectories:
        found.append(
            f"trajectories: {_first_divergence(summary_a.trajectories, summary_b.trajectories)}"
        )
    return found


def _same(a: Any, b: Any) -> bool:
    """Equal, NaN included (a run without an ideal time on both sides)."""
    both_nan = isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    return both_nan or a == b


def _first_divergence(a: Sequence[Any], b: Sequence[Any]) -> str:
    for robot, (track_a, track_b) in enumerate(zip(a, b, strict=False)):
        for p, q in zip(track_a, track_b, strict=False):
            if list(p) != list(q):
                return f"robot {robot} first differs at t={p[0]:.2f} s: {p} != {q}"
        if len(track_a) != len(track_b):
            return f"robot {robot}: {len(track_a)} != {len(track_b)} points"
    return f"{len(a)} != {len(b)} robots"


def sample(count: int, population: int) -> list[int]:
    """``count`` indices spread evenly over ``population`` (first and last included)."""
    if count <= 0 or population <= 0:
        return []
    if count >= population:
        return list(range(population))
    if count == 1:
        return [0]
    step = (population - 1) / (count - 1)
    return sorted({round(i * step) for i in range(count)})
