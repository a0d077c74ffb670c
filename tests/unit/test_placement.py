"""Starts that fit the arena, or one line saying why not, before any process starts."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sim.placement import (
    RANDOM_MIN_SEPARATION_M,
    placement_problem,
    start_positions,
)
from swarm_agent.config import Arena, Case
from swarm_agent.epuck import BODY_DIAMETER_M

PAPER = Arena()  # 2 m x 2 m
SMALL = Arena(x_min=-0.15, x_max=0.15, y_min=-0.15, y_max=0.15)


def _case(start: tuple[float, float] | str) -> Case:
    return Case(name="c", start=start, source=(0.1, 0.1))  # type: ignore[arg-type]


def _closest(points: list[tuple[float, float]]) -> float:
    return min(math.dist(p, q) for p, q in itertools.combinations(points, 2))


def test_sixteen_robots_on_a_grid_do_not_fit_a_small_arena() -> None:
    """The issue's case: 16 robots in a 0.3 m arena were clamped onto 24 overlapping pairs."""
    problem = placement_problem(SMALL, _case((0.0, 0.0)), 16, 0.15)
    assert problem is not None
    assert "16 robots in a 4 x 4 grid" in problem and "start_spacing_m" in problem


@pytest.mark.parametrize("robots", [1, 2, 4, 9, 16, 64])
def test_every_grid_that_passes_starts_apart_inside(robots: int) -> None:
    """What passes the check is placed as given: apart by the spacing, in the arena, even
    with its start in a corner (the block shifts inwards as a whole)."""
    for start in ((0.0, 0.0), (-0.95, 0.95)):
        case = _case(start)
        assert placement_problem(PAPER, case, robots, 0.15) is None
        points = start_positions(PAPER, case, robots, 0.15, np.random.default_rng(0))
        assert all(PAPER.contains(x, y) for x, y in points)
        if robots > 1:
            assert _closest(points) >= 0.15 - 1e-9 > BODY_DIAMETER_M


def test_the_check_is_the_grid_that_fits_exactly() -> None:
    """4 robots 0.15 m apart (a 2 x 2 grid) need 0.15 m x 0.15 m; a fifth makes the grid
    3 x 2. The room inside the arena's 0.05 m margins decides."""
    tight = Arena(x_min=0.0, x_max=0.25, y_min=0.0, y_max=0.25)  # leaves 0.15 x 0.15
    assert placement_problem(tight, _case((0.1, 0.1)), 4, 0.15) is None
    assert placement_problem(tight, _case((0.1, 0.1)), 5, 0.15) is not None  # 3 x 2 grid


def test_random_starts_that_cannot_be_drawn_apart_are_refused() -> None:
    problem = placement_problem(SMALL, _case("random"), 16, 0.15)
    assert problem is not None and "at random" in problem
    assert placement_problem(SMALL, _case("random"), 1, 0.15) is None
    tiny = Arena(x_min=0.0, x_max=0.2, y_min=0.0, y_max=0.2)  # no room inside the margins
    assert placement_problem(tiny, _case("random"), 1, 0.15) is not None


@pytest.mark.parametrize(
    ("arena", "robots"),
    [(PAPER, 64), (Arena(x_min=0.0, x_max=0.6, y_min=0.0, y_max=0.6), 0)],
    ids=["paper arena, 64 robots", "0.6 m arena, the most it allows"],
)
def test_random_starts_that_pass_are_always_drawn(arena: Arena, robots: int) -> None:
    """The bound is conservative: at the most it allows, 20 seeds all place every robot."""
    case = _case("random")
    if robots == 0:  # the largest team the check lets through
        robots = next(n for n in range(1, 200) if placement_problem(arena, case, n + 1, 0.15))
    assert placement_problem(arena, case, robots, 0.15) is None
    for seed in range(20):
        points = start_positions(arena, case, robots, 0.15, np.random.default_rng(seed))
        assert len(points) == robots
        if robots > 1:
            assert _closest(points) >= RANDOM_MIN_SEPARATION_M
