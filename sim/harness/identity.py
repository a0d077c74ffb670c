"""Whether two runs of one spec made the same mission: the proof that the backends agree.

The in-process engine and the processes over Zenoh drive the same lockstep rules, so the
same spec must give the same outcome, mission time, finder, collisions and trajectories,
tick for tick. ``differences`` says what differs; ``swarm-mission campaign --check N``
runs a sample of an in-process campaign again as processes and compares.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

# The results-row fields and summary fields the two backends must agree on.
ROW_FIELDS = ("outcome", "mission_time_s", "found_by", "collisions", "ideal_time_s")
SUMMARY_FIELDS = ("phase", "who", "mission_time_s", "collisions", "starts", "trajectories")


def differences(
    row_a: Mapping[str, Any],
    summary_a: Mapping[str, Any],
    row_b: Mapping[str, Any],
    summary_b: Mapping[str, Any],
) -> list[str]:
    """What differs between two runs, one short line per field (empty: identical)."""
    found: list[str] = []
    for name in ROW_FIELDS:
        if row_a.get(name) != row_b.get(name):
            found.append(f"{name}: {row_a.get(name)!r} != {row_b.get(name)!r}")
    for name in SUMMARY_FIELDS:
        a, b = summary_a.get(name), summary_b.get(name)
        if a == b:
            continue
        if name == "trajectories" and isinstance(a, list) and isinstance(b, list):
            found.append(f"trajectories: {_first_divergence(a, b)}")
        elif name not in ("phase", "who", "mission_time_s", "collisions"):  # said above
            found.append(f"{name} differ")
    return found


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
