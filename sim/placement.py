"""Where a simulated mission's robots start, and whether they fit at all.

A case's fixed start is a square grid of robots ``sim.start_spacing_m`` apart; ``random``
draws each robot apart from the others. Both must fit in the arena: a grid wider than
the arena used to be clamped onto its walls (16 robots in a 0.3 m arena: 24 overlapping
pairs, and no collision counted since they overlapped from the start), and random starts
that cannot be drawn apart failed the simulator after every process had started. The
harness asks ``placement_problem`` for every case and team first.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_agent.config import Arena, Case

FORMATION_MARGIN_M = 0.05
RANDOM_MARGIN_M = 0.1
RANDOM_MIN_SEPARATION_M = 0.12
RANDOM_START_ATTEMPTS = 10_000
# Random sequential placement of discs jams at about 55 % of the area covered; this many
# robots of the jammed count are always drawn apart within the attempts above.
RANDOM_FILL = 0.4


def formation(n: int, centre: tuple[float, float], spacing: float) -> list[tuple[float, float]]:
    """A square grid (ceil(sqrt(n)) columns) centred on ``centre``; a short last row is centred."""
    cols, rows = _grid(n)
    points = []
    for i in range(n):
        row, col = divmod(i, cols)
        in_row = min(cols, n - row * cols)
        points.append(
            (
                centre[0] + (col - (in_row - 1) / 2) * spacing,
                centre[1] + (row - (rows - 1) / 2) * spacing,
            )
        )
    return points


def _grid(n: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(n))
    return cols, math.ceil(n / cols)


def placement_problem(arena: Arena, case: Case, robots: int, spacing: float) -> str | None:
    """Why ``robots`` cannot start apart for ``case`` in ``arena`` (None: they can)."""
    width, height = arena.x_max - arena.x_min, arena.y_max - arena.y_min
    if case.start == "random":
        room_x, room_y = width - 2 * RANDOM_MARGIN_M, height - 2 * RANDOM_MARGIN_M
        d = RANDOM_MIN_SEPARATION_M
        most = 0
        if room_x > 0 and room_y > 0:  # discs of diameter d, centres in the room
            most = max(1, int(RANDOM_FILL * (room_x + d) * (room_y + d) / (math.pi * d * d / 4)))
        if robots > most:
            return (
                f"{robots} robots cannot start {d} m apart at random in a "
                f"{width:g} m x {height:g} m arena (at most {most})"
            )
        return None
    cols, rows = _grid(robots)
    need_x, need_y = (cols - 1) * spacing, (rows - 1) * spacing
    room_x, room_y = width - 2 * FORMATION_MARGIN_M, height - 2 * FORMATION_MARGIN_M
    if need_x > room_x + 1e-9 or need_y > room_y + 1e-9:
        return (
            f"{robots} robots in a {cols} x {rows} grid {spacing:g} m apart need "
            f"{need_x:.2f} m x {need_y:.2f} m; the arena leaves {room_x:.2f} m x {room_y:.2f} m "
            "(fewer robots, a smaller sim.start_spacing_m or a larger arena)"
        )
    return None


def start_positions(
    arena: Arena, case: Case, robots: int, spacing: float, rng: np.random.Generator
) -> list[tuple[float, float]]:
    """Every robot's start: the case's grid, or drawn apart with ``rng``."""
    if case.start == "random":
        return _random_starts(arena, robots, rng)
    points = formation(robots, (case.start[0], case.start[1]), spacing)
    # Shift the block inwards as a whole, so a start near a wall keeps the spacing.
    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    lo_x, hi_x = arena.x_min + FORMATION_MARGIN_M, arena.x_max - FORMATION_MARGIN_M
    lo_y, hi_y = arena.y_min + FORMATION_MARGIN_M, arena.y_max - FORMATION_MARGIN_M
    shift_x = max(lo_x - min(xs), 0.0) + min(hi_x - max(xs), 0.0)
    shift_y = max(lo_y - min(ys), 0.0) + min(hi_y - max(ys), 0.0)
    return [
        arena.clamp(float(x + shift_x), float(y + shift_y), FORMATION_MARGIN_M) for x, y in points
    ]


def _random_starts(
    arena: Arena, robots: int, rng: np.random.Generator
) -> list[tuple[float, float]]:
    m = RANDOM_MARGIN_M
    points: list[tuple[float, float]] = []
    for _ in range(robots):
        for _attempt in range(RANDOM_START_ATTEMPTS):
            x = float(rng.uniform(arena.x_min + m, arena.x_max - m))
            y = float(rng.uniform(arena.y_min + m, arena.y_max - m))
            if all(math.hypot(x - px, y - py) >= RANDOM_MIN_SEPARATION_M for px, py in points):
                points.append((x, y))
                break
        else:
            raise ValueError(f"cannot place {robots} robots apart in the arena")
    return points
