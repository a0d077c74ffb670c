"""The Bayes-Swarm planners (``bayes-swarm``, ``bs-p``, ``naive-gp``), their acquisition pieces
and the coverage map (DESIGN section 7)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
from helpers import algorithm_context
from threadpoolctl import threadpool_limits

from sim.bench.data import DecisionData, generate, paper_mission
from sim.source import point_source_spl
from swarm_agent.algorithms import acquisition, registry
from swarm_agent.algorithms.base import Point, Proposal, Samples, SearchAlgorithm
from swarm_agent.algorithms.bayes_swarm import BayesSwarm, BayesSwarmParams, _Frame, arena_scale
from swarm_agent.algorithms.coverage import CoverageGrid
from swarm_agent.config import Arena
from swarm_agent.gp import FieldBelief

FloatArray = np.ndarray
ARENA = Arena()
MARGIN = 0.05
SOURCE: Point = (0.85, 0.85)
P0_PA = 0.00495  # the paper's source (examples/paper.toml)
PLANNERS = ["bayes-swarm", "bs-p", "naive-gp"]
FAST_PLANNERS = ["bayes-swarm", "bs-p"]


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread() -> Iterator[None]:
    """Multi-threaded BLAS is slower than one thread on a loaded two-core machine."""
    with threadpool_limits(limits=1):
        yield


def _planner(name: str, robot_id: int = 0, seed: int = 7) -> BayesSwarm:
    algorithm = registry.create(name, algorithm_context(robot_id, seed))
    assert isinstance(algorithm, BayesSwarm)
    return algorithm


def _level(x: FloatArray, y: FloatArray, source: Point = SOURCE) -> FloatArray:
    """The clean level of the paper's point source (sim.source)."""
    return point_source_spl(P0_PA, source, np.asarray(x, float), np.asarray(y, float))


def _rotate(x: FloatArray, y: FloatArray, quarter_turns: int) -> tuple[FloatArray, FloatArray]:
    """Rotate by quarter_turns * 90 degrees about the arena centre (0, 0)."""
    for _ in range(quarter_turns % 4):
        x, y = -y, x
    return x, y


def _rotate_point(point: Point, quarter_turns: int) -> Point:
    x, y = _rotate(np.array(point[0]), np.array(point[1]), quarter_turns)
    return float(x), float(y)


def _inside(point: Point, margin: float = MARGIN) -> bool:
    return ARENA.contains(point[0], point[1], margin - 1e-12)


def _angle_deg(a: Point, b: Point) -> float:
    """Angle between two vectors in degrees."""
    cos = (a[0] * b[0] + a[1] * b[1]) / (math.hypot(*a) * math.hypot(*b))
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def _first_move(algorithm: SearchAlgorithm, here: Point, t: float = 0.0) -> tuple[Proposal, float]:
    """Ask until the planner stops waiting (at most 40 asks); the move and its time."""
    for _ in range(40):
        proposal = algorithm.ask(here, t)
        if proposal.wait_s is None:
            return proposal, t
        assert proposal.waypoint == here
        t += proposal.wait_s
    raise AssertionError("the planner never stopped waiting")


# -- data ------------------------------------------------------------------------------

FORMATION: list[Point] = [(0.08, 0.0), (0.0, 0.08), (-0.08, 0.0), (0.0, -0.08)]


def _formation(quarter_turns: int = 0, samples: int = 12) -> dict[int, Samples]:
    """Four robots sampling small 3-cm circles around a formation about (0, 0), in the clean
    field of a source at SOURCE; everything (samples and source) rotated together."""
    out = {}
    source = _rotate_point(SOURCE, quarter_turns)
    for robot, (cx, cy) in enumerate(FORMATION):
        s = np.linspace(0.0, 1.0, samples)
        x0 = cx + 0.03 * np.cos(2.0 * np.pi * s + robot)
        y0 = cy + 0.03 * np.sin(2.0 * np.pi * s + robot)
        x, y = _rotate(x0, y0, quarter_turns)
        out[robot] = Samples(t=s, x=x, y=y, spl=_level(x, y, source))
    return out


def _tell_formation(algorithm: BayesSwarm, quarter_turns: int = 0) -> Point:
    """Tell the formation's samples; the planner's robot position (its last sample)."""
    for robot, samples in _formation(quarter_turns).items():
        algorithm.tell(robot, samples)
    last = _formation(quarter_turns)[algorithm.context.robot_id]
    return float(last.x[-1]), float(last.y[-1])


def _tell_realistic(algorithm: BayesSwarm, data: DecisionData, quarter_turns: int = 0) -> Point:
    """Tell every robot's samples and peers' plans of ``data`` (robot 0's view), rotated;
    the planner's position (robot 0's last sample)."""
    for robot in range(data.robots):
        mine = data.robot == robot
        x, y = _rotate(data.x[mine], data.y[mine], quarter_turns)
        algorithm.tell(robot, Samples(t=data.t[mine], x=x, y=y, spl=data.spl[mine]))
    for peer in range(1, data.robots):
        wx, wy = data.peer_waypoints[-1, peer - 1]
        algorithm.tell_plan(peer, _rotate_point((float(wx), float(wy)), quarter_turns))
    mine = data.robot == 0
    return _rotate_point((float(data.x[mine][-1]), float(data.y[mine][-1])), quarter_turns)


def _line(start: Point, end: Point, n: int = 6, t0: float = 0.0) -> Samples:
    s = np.linspace(0.0, 1.0, n)
    x = start[0] + s * (end[0] - start[0])
    y = start[1] + s * (end[1] - start[1])
    return Samples(t=t0 + s, x=x, y=y, spl=_level(x, y))


# -- 1. construction through the registry, constraints on every answer -------------------


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize("name", PLANNERS)
def test_planner_answers_stay_in_the_arena_and_within_reach(name: str) -> None:
    """Realistic noisy samples of 4 robots and peers' plans: two decisions in a row, each a
    waypoint inside the arena minus the margin, at most V*T away, and an expected source
    inside the arena."""
    algorithm = _planner(name)
    assert type(algorithm).name == name
    data = generate(120, 3, paper_mission())
    here = _tell_realistic(algorithm, data)
    assert algorithm.belief.samples == 120
    reach = algorithm.context.max_step_m
    t = 10.0
    for _ in range(2):
        proposal, t = _first_move(algorithm, here, t)
        assert _inside(proposal.waypoint)
        assert math.dist(proposal.waypoint, here) <= reach + 1e-9
        assert proposal.expected_source is not None
        assert _inside(proposal.expected_source)
        assert algorithm.expected_source == proposal.expected_source
        algorithm.tell(0, _line(here, proposal.waypoint, n=20, t0=t))
        here = proposal.waypoint
        t += 4.0


def test_planner_ignores_empty_and_non_finite_batches() -> None:
    algorithm = _planner("bs-p")
    algorithm.tell(1, Samples.empty())
    nan = np.array([np.nan, 0.1])
    algorithm.tell(1, Samples(t=np.zeros(2), x=nan, y=np.array([0.0, np.nan]), spl=np.ones(2)))
    assert algorithm.count == {}
    assert algorithm.belief.samples == 0
    assert algorithm.belief_map(5, 5) is None


# -- 2. waiting for the team's first samples, then leaving in turn -------------------------


def _spread_starts(distances: list[float], lateral: float) -> list[Point]:
    """Start places at ``distances`` from SOURCE towards (-1, -1), alternately offset
    sideways by ``lateral``: robot 0 is the loudest, robot 3 the quietest."""
    u = (math.sqrt(0.5), math.sqrt(0.5))
    v = (-math.sqrt(0.5), math.sqrt(0.5))
    out = []
    for k, d in enumerate(distances):
        e = lateral if k % 2 == 0 else -lateral
        out.append((SOURCE[0] - d * u[0] + e * v[0], SOURCE[1] - d * u[1] + e * v[1]))
    return out


CLOSE_STARTS = _spread_starts([1.0, 1.1, 1.2, 1.3], 0.1)
"""Levels within 2.3 dB of each other: below ``clear_spread_db``, so the team waits."""
FAR_STARTS = _spread_starts([0.3, 0.9, 1.5, 2.1], 0.1)
"""Levels 17 dB apart: the start is informative with one sample per robot."""


def _start_samples(starts: list[Point], robot: int, n: int = 6) -> Samples:
    x, y = starts[robot]
    return _line((x, y), (x + 0.02, y - 0.01), n=n)


def test_start_places_are_ordered_by_loudness() -> None:
    """The premise of the waiting tests below."""
    for starts in (CLOSE_STARTS, FAR_STARTS):
        levels = [float(np.mean(_start_samples(starts, r).spl)) for r in range(4)]
        assert levels == sorted(levels, reverse=True)
    close = [float(np.mean(_start_samples(CLOSE_STARTS, r).spl)) for r in range(4)]
    far = [float(np.mean(_start_samples(FAR_STARTS, r).spl)) for r in range(4)]
    default = BayesSwarmParams().clear_spread_db
    assert close[0] - close[3] < default < far[0] - far[3]


@pytest.mark.parametrize("name", FAST_PLANNERS)
def test_planner_waits_until_every_robot_has_min_samples(name: str) -> None:
    algorithm = _planner(name, robot_id=0)
    settings = algorithm.settings
    for robot in range(3):
        algorithm.tell(robot, _start_samples(CLOSE_STARTS, robot, n=settings.min_samples + 1))
    algorithm.tell(3, _start_samples(CLOSE_STARTS, 3, n=settings.min_samples - 2))
    here = CLOSE_STARTS[0]
    waiting = algorithm.ask(here, 0.0)
    assert waiting.waypoint == here
    assert waiting.wait_s == settings.wait_step_s
    assert waiting.expected_source is None
    assert algorithm.ask(here, settings.wait_step_s).wait_s == settings.wait_step_s
    algorithm.tell(3, _start_samples(CLOSE_STARTS, 3, n=2))  # now min_samples from every robot
    moving = algorithm.ask(here, 2.0 * settings.wait_step_s)
    assert moving.wait_s is None
    assert math.dist(moving.waypoint, here) > 0.1
    assert algorithm.ask(here, 2.5 * settings.wait_step_s).wait_s is None  # never again


@pytest.mark.parametrize("name", FAST_PLANNERS)
def test_planner_waits_no_longer_than_max_wait(name: str) -> None:
    """Silent peers: the robot leaves at ``max_wait_s`` on its own (and one peer's) data."""
    algorithm = _planner(name, robot_id=0)
    algorithm.tell(0, _start_samples(FAR_STARTS, 0, n=8))
    algorithm.tell(1, _start_samples(FAR_STARTS, 1, n=8))
    here = FAR_STARTS[0]
    max_wait = algorithm.settings.max_wait_s
    for t in (0.0, 1.0, max_wait - 0.01):
        assert algorithm.ask(here, t).wait_s == algorithm.settings.wait_step_s
    assert algorithm.ask(here, max_wait).wait_s is None


@pytest.mark.parametrize("name", FAST_PLANNERS)
@pytest.mark.parametrize("robot", [0, 1, 2, 3])
def test_loudest_robot_leaves_first_and_the_others_stagger(name: str, robot: int) -> None:
    """Equal data counts: the robot hearing the loudest start leaves as soon as the team's
    data is in; the one of loudness rank k waits ``stagger_s * k`` more."""
    algorithm = _planner(name, robot_id=robot)
    for r in range(4):
        algorithm.tell(r, _start_samples(CLOSE_STARTS, r))
    here = CLOSE_STARTS[robot]
    ready, stagger = 1.0, algorithm.settings.stagger_s
    first = algorithm.ask(here, ready)
    if robot == 0:
        assert first.wait_s is None
        return
    assert first.wait_s == algorithm.settings.wait_step_s
    assert algorithm.ask(here, ready + robot * stagger - 0.01).wait_s is not None
    assert algorithm.ask(here, ready + robot * stagger + 0.01).wait_s is None


@pytest.mark.parametrize("name", FAST_PLANNERS)
def test_clearly_different_levels_end_the_wait_early(name: str) -> None:
    """Two samples per robot are enough when the levels differ by ``clear_spread_db``; with
    close levels the same counts make the robot wait. The stagger still applies."""
    n = 2  # 8 samples: the belief is ready, but nobody has min_samples
    far = _planner(name, robot_id=0)
    close = _planner(name, robot_id=0)
    quiet = _planner(name, robot_id=2)
    for r in range(4):
        far.tell(r, _start_samples(FAR_STARTS, r, n=n))
        quiet.tell(r, _start_samples(FAR_STARTS, r, n=n))
        close.tell(r, _start_samples(CLOSE_STARTS, r, n=n))
    assert far.ask(FAR_STARTS[0], 0.0).wait_s is None
    assert close.ask(CLOSE_STARTS[0], 0.0).wait_s is not None
    stagger = quiet.settings.stagger_s
    assert quiet.ask(FAR_STARTS[2], 0.0).wait_s is not None
    assert quiet.ask(FAR_STARTS[2], 2 * stagger + 0.01).wait_s is None


@pytest.mark.parametrize("name", FAST_PLANNERS)
def test_a_robot_that_joins_late_does_not_wait(name: str) -> None:
    """Asked first after ``max_wait_s + robots * stagger_s``: no wait, not even a stagger,
    although peers' data is missing and it is the quietest robot."""
    algorithm = _planner(name, robot_id=3)
    for r in (0, 3):
        algorithm.tell(r, _start_samples(CLOSE_STARTS, r, n=4))
    s = algorithm.settings
    late = s.max_wait_s + algorithm.context.robots * s.stagger_s + 0.01
    assert algorithm.ask(CLOSE_STARTS[3], late).wait_s is None


# -- 3. gradient following ---------------------------------------------------------------


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize("name", PLANNERS)
@pytest.mark.parametrize("robot", [0, 2])
def test_first_move_follows_the_gradient(name: str, robot: int) -> None:
    """A 16-cm formation around (0, 0) in a clean field: the first real waypoint, and the
    expected source, lie within 45 degrees of the direction to the source."""
    algorithm = _planner(name, robot_id=robot)
    here = _tell_formation(algorithm)
    proposal, _ = _first_move(algorithm, here)
    towards = (SOURCE[0] - here[0], SOURCE[1] - here[1])
    step = (proposal.waypoint[0] - here[0], proposal.waypoint[1] - here[1])
    assert math.hypot(*step) > 0.5 * algorithm.context.max_step_m
    assert _angle_deg(step, towards) < 45.0
    assert proposal.expected_source is not None
    expected = (proposal.expected_source[0] - here[0], proposal.expected_source[1] - here[1])
    assert _angle_deg(expected, towards) < 45.0


# -- 4. coverage ------------------------------------------------------------------------


def _brute_force_visited(grid: CoverageGrid, x: FloatArray, y: FloatArray) -> FloatArray:
    gx, gy = np.meshgrid(grid.xs, grid.ys, indexing="ij")
    d2 = (gx[..., None] - x) ** 2 + (gy[..., None] - y) ** 2
    return np.asarray(np.any(d2 <= grid.radius**2, axis=-1))


@pytest.mark.parametrize("step", [0.05, 0.03])
def test_coverage_marks_exactly_the_points_within_radius(step: float) -> None:
    """Also for a step that does not divide the arena, and for samples at and past a wall."""
    grid = CoverageGrid(ARENA, step, 0.18)
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.uniform(-1.0, 1.0, 30), [-1.0, 1.0, 1.02, 0.0]])
    y = np.concatenate([rng.uniform(-1.0, 1.0, 30), [-1.0, 1.0, 0.3, -1.03]])
    grid.stamp(x[:10], y[:10])
    grid.stamp(x[10:], y[10:])
    np.testing.assert_array_equal(grid.visited, _brute_force_visited(grid, x, y))
    assert 0 < int(grid.visited.sum()) < grid.visited.size
    assert grid.shape == grid.visited.shape
    mask = grid.open_mask(MARGIN)
    assert not np.any(mask & grid.visited.ravel())
    open_points = grid.points[mask]
    assert np.all(np.abs(open_points) <= 1.0 - MARGIN + 1e-9)


def test_coverage_with_zero_radius_marks_nothing() -> None:
    grid = CoverageGrid(ARENA, 0.1, 0.0)
    grid.stamp(np.array([0.0]), np.array([0.0]))
    assert not grid.visited.any()
    with pytest.raises(ValueError):
        CoverageGrid(ARENA, 0.0, 0.1)


def test_coverage_open_region_is_symmetric() -> None:
    """The arena minus the margin is symmetric, so its open grid points must be too."""
    grid = CoverageGrid(ARENA, 0.05, 0.18)
    mask = grid.open_mask(MARGIN).reshape(grid.shape)
    assert mask[1, 20] and mask[20, 1]  # (-0.95, 0) and (0, -0.95)
    np.testing.assert_array_equal(mask, mask[::-1, :])
    np.testing.assert_array_equal(mask, np.rot90(mask))


@pytest.mark.parametrize("name", FAST_PLANNERS)
def test_expected_source_is_never_where_robots_have_sampled(name: str) -> None:
    """Robots drive right over the source: the belief's plain argmax is there, but the
    expected source stays beyond ``exclusion_fraction * success_radius`` of every sample."""
    algorithm = _planner(name)
    paths = [
        _line((0.2, 0.2), (0.95, 0.95), n=40),
        _line((0.2, 0.85), (0.95, 0.85), n=40),
        _line((0.85, 0.2), (0.85, 0.95), n=40),
        _line((0.4, 0.95), (0.95, 0.4), n=40),
    ]
    for robot, samples in enumerate(paths):
        algorithm.tell(robot, samples)
    here = (float(paths[0].x[-1]), float(paths[0].y[-1]))
    proposal, _ = _first_move(algorithm, here, 5.0)
    assert proposal.expected_source is not None
    exclusion = algorithm.settings.exclusion_fraction * algorithm.context.success_radius_m
    x = np.concatenate([p.x for p in paths])
    y = np.concatenate([p.y for p in paths])
    gaps = np.hypot(x - proposal.expected_source[0], y - proposal.expected_source[1])
    assert float(np.min(gaps)) > exclusion - 1e-9
    plain = algorithm.coverage.points[int(np.argmax(algorithm.belief.fixed_mean()))]
    assert float(np.min(np.hypot(x - plain[0], y - plain[1]))) <= exclusion


# -- 5. rotation equivariance (DESIGN section 7) -----------------------------------------


def _decide_rotated(name: str, quarter_turns: int, data: DecisionData | None) -> Proposal:
    """A fresh planner (same seed) on rotated data: realistic ``data`` or the formation."""
    algorithm = _planner(name)
    if data is None:
        here = _tell_formation(algorithm, quarter_turns)
    else:
        here = _tell_realistic(algorithm, data, quarter_turns)
    proposal, _ = _first_move(algorithm, here, 10.0)
    return proposal


def _assert_equivariant(name: str, quarter_turns: int, data: DecisionData | None) -> None:
    reference = _decide_rotated(name, 0, data)
    rotated = _decide_rotated(name, quarter_turns, data)
    back = _rotate_point(rotated.waypoint, -quarter_turns)
    assert math.dist(back, reference.waypoint) < 0.03
    assert rotated.expected_source is not None and reference.expected_source is not None
    back_expected = _rotate_point(rotated.expected_source, -quarter_turns)
    assert math.dist(back_expected, reference.expected_source) < 0.01


@pytest.fixture(scope="module")
def realistic_200() -> DecisionData:
    """200 noisy samples (seed 3); the expected source lies inside, away from the walls."""
    return generate(200, 3, paper_mission())


@pytest.mark.parametrize("quarter_turns", [1, 2])
@pytest.mark.parametrize("name", FAST_PLANNERS)
def test_decisions_turn_with_the_arena_on_realistic_data(
    name: str, quarter_turns: int, realistic_200: DecisionData
) -> None:
    """24 rays per turn map onto themselves under 90 and 180 degrees, so a planner with the
    same seed on rotated samples, plans and position proposes the rotated waypoint."""
    _assert_equivariant(name, quarter_turns, realistic_200)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize("quarter_turns", [1, 2])
@pytest.mark.parametrize("name", PLANNERS)
def test_decisions_turn_with_the_arena_in_the_formation(name: str, quarter_turns: int) -> None:
    _assert_equivariant(name, quarter_turns, None)


def test_decisions_turn_with_the_arena_when_the_argmax_is_near_a_corner() -> None:
    """The paper's source is near the (+1, +1) corner, where the belief's argmax lies."""
    _assert_equivariant("bs-p", 1, generate(200, 7, paper_mission()))


# -- 6. acquisition pieces -----------------------------------------------------------------


def _std_is_x(points: FloatArray) -> FloatArray:
    """A std that depends on position: the x coordinate."""
    return np.asarray(points[:, 0], dtype=np.float64)


def test_path_sigma_integrates_from_the_robot_not_from_the_origin() -> None:
    """From (0.5, 0.2) to (0.9, 0.2) with std = x: the integral is 0.28. Without the start
    offset (the public implementation's defect) the samples lie on the segment from (0, 0)
    to target - start = (0.4, 0), which gives 0.08."""
    value = acquisition.path_sigma((0.5, 0.2), np.array([[0.9, 0.2]]), _std_is_x, 64)
    assert value.shape == (1,)
    assert float(value[0]) == pytest.approx(0.28, abs=2e-3)
    assert abs(float(value[0]) - 0.08) > 0.1
    several = acquisition.path_sigma(
        (0.5, 0.2), np.array([[0.9, 0.2], [0.5, 0.6], [0.5, 0.2]]), _std_is_x, 64
    )
    assert several == pytest.approx([0.28, 0.5 * 0.4, 0.0], abs=2e-3)
    assert acquisition.path_sigma((0.5, 0.2), np.empty((0, 2)), _std_is_x, 8).shape == (0,)


def test_ray_sigma_equals_path_sigma_at_every_ring() -> None:
    """The running sum along a ray is the path integral to each ring point."""
    origin, reach, rays, rings = (0.3, -0.4), 0.48, 8, 6
    points = acquisition.polar_candidates(origin, reach, rays, rings, 0.1)
    std = _std_is_x(points.reshape(-1, 2)).reshape(rays, rings) + 2.0
    along = acquisition.ray_sigma(std, reach / rings)
    for ray in range(rays):
        for ring in range(rings):

            def shifted(p: FloatArray) -> FloatArray:
                return _std_is_x(p) + 2.0

            direct = acquisition.path_sigma(origin, points[ray, ring][None, :], shifted, ring + 1)
            assert float(along[ray, ring]) == pytest.approx(float(direct[0]), rel=1e-10)


def test_polar_candidates_turn_onto_themselves() -> None:
    """Rays equally spaced from the offset, rings equally spaced up to reach; with a ray count
    that is a multiple of 4 a 90-degree turn maps the set onto itself."""
    origin, reach = (0.0, 0.0), 0.48
    points = acquisition.polar_candidates(origin, reach, 24, 8, 0.05)
    assert points.shape == (24, 8, 2)
    radii = np.hypot(points[..., 0], points[..., 1])
    np.testing.assert_allclose(radii, np.tile(reach * np.arange(1, 9) / 8, (24, 1)))
    angles = np.arctan2(points[:, 0, 1], points[:, 0, 0])
    assert angles[0] == pytest.approx(0.05)
    flat = points.reshape(-1, 2)
    turned = np.column_stack([-flat[:, 1], flat[:, 0]])
    nearest = np.min(np.hypot(*(turned[:, None, :] - flat[None, :, :]).transpose(2, 0, 1)), axis=1)
    assert float(np.max(nearest)) < 1e-12


def _penalty(points: FloatArray, peers: FloatArray, mean: float = 45.0) -> FloatArray:
    """The factor itself (``local_penalty`` returns its log)."""
    return np.exp(_log_penalty(points, peers, mean))


def _log_penalty(points: FloatArray, peers: FloatArray, mean: float = 45.0) -> FloatArray:
    return acquisition.local_penalty(
        points,
        peers,
        peer_mean=np.full(len(peers), mean),
        peer_std=np.full(len(peers), 1.0),
        lipschitz=10.0,
        best=50.0,
    )


def test_local_penalty_is_low_at_a_peer_and_rises_to_one_away_from_it() -> None:
    """Gonzalez's factor with M entering with a minus sign: below 0.5 at the peer's point,
    increasing with distance, 1 far away (the flipped sign makes it ~1 everywhere)."""
    peer = np.array([[0.2, 0.1]])
    distances = np.linspace(0.0, 2.0, 41)
    points = np.column_stack([0.2 + distances, np.full(41, 0.1)])
    values = _penalty(points, peer)
    assert float(values[0]) < 0.5
    assert float(values[0]) < 1e-3  # mean 5 dB below the best, std 1 dB: hardly possible
    assert np.all(np.diff(values) >= 0.0)
    assert float(values[20]) > float(values[0]) + 0.5
    assert float(values[-1]) == pytest.approx(1.0, abs=1e-9)
    at_best = _penalty(peer, peer, mean=50.0)
    assert float(at_best[0]) == pytest.approx(0.5)
    two = _penalty(points, np.array([[0.2, 0.1], [2.2, 0.1]]))
    np.testing.assert_allclose(two, values * values[::-1])
    assert _penalty(points, np.empty((0, 2))) == pytest.approx(np.ones(41))


def test_local_penalty_still_ranks_where_the_factor_underflows() -> None:
    """A confident belief puts the factor below 1e-300 near a peer; its log still orders
    the candidates by distance (the linear factor was exactly 0 for all of them)."""
    peer = np.array([[0.0, 0.0]])
    points = np.array([[0.0, 0.0], [0.05, 0.0], [0.1, 0.0]])
    logs = acquisition.local_penalty(
        points, peer, peer_mean=np.array([40.0]), peer_std=np.array([0.1]), lipschitz=10.0,
        best=52.0,
    )  # fmt: skip
    assert np.all(np.isfinite(logs))
    assert float(np.max(logs)) < math.log(1e-300)
    assert logs[0] < logs[1] < logs[2]


def test_bayes_swarm_scores_separate_the_candidates_on_realistic_data(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    algorithm = _planner("bayes-swarm")
    here = _tell_realistic(algorithm, generate(1200, 3, paper_mission()))
    scores: list[FloatArray] = []
    original = algorithm._score

    def recording(frame: _Frame, points: FloatArray, sigma: FloatArray) -> FloatArray:
        result = original(frame, points, sigma)
        scores.append(result)
        return result

    monkeypatch.setattr(algorithm, "_score", recording)
    _first_move(algorithm, here, 10.0)
    assert float(np.ptp(scores[0])) > 0.0  # not all candidates tie


def test_bsp_penalty_is_one_at_the_peer_and_linear_in_distance() -> None:
    diagonal = ARENA.diagonal
    peer = np.array([[0.1, -0.2]])
    d = np.array([0.0, 0.3, 1.0, 2.5])
    points = np.column_stack([0.1 + d * math.cos(1.0), -0.2 + d * math.sin(1.0)])
    values = np.exp(acquisition.bsp_penalty(points, peer, diagonal))
    np.testing.assert_allclose(values, 1.0 + d / (1.0 + diagonal))
    assert float(values[0]) == 1.0
    both = np.exp(acquisition.bsp_penalty(points, np.vstack([peer, peer]), diagonal))
    np.testing.assert_allclose(both, values**2)
    assert acquisition.bsp_penalty(points, np.empty((0, 2)), diagonal) == pytest.approx(0.0)


def test_omega_spans_zero_to_one_over_the_reachable_disc() -> None:
    """1 at the reachable point nearest x*, 0 at the farthest, whether x* is out of reach
    (the pull must not fade when x* is far) or within it (then 1 at x* itself)."""
    here, expected, reach = (0.0, 0.0), (0.6, 0.8), 0.48  # |here - expected| = 1
    towards, away = (0.48 * 0.6, 0.48 * 0.8), (-0.48 * 0.6, -0.48 * 0.8)
    values = acquisition.omega(np.array([towards, here, away]), expected, here, reach)
    np.testing.assert_allclose(values, [1.0, 0.5, 0.0], atol=1e-12)
    near = (0.18, 0.24)  # 0.3 m away, within reach
    farthest = (-0.48 * 0.6, -0.48 * 0.8)
    values = acquisition.omega(np.array([near, farthest]), near, here, reach)
    np.testing.assert_allclose(values, [1.0, 0.0], atol=1e-12)


def test_log_score_is_the_log_of_the_bayes_swarm_formula() -> None:
    omega = np.array([0.2, 1.0, 0.0])
    sigma = np.array([0.5, 0.0, 0.0])
    gamma = np.array([1.0, 0.5, 1.0])
    values = acquisition.log_score(0.7, 2.0, omega, sigma, np.log(gamma))
    np.testing.assert_allclose(np.exp(values), [(0.14 + 0.3) * 1.0, 0.7 * 0.5, 0.0])
    assert values[2] == -math.inf


def test_alpha_moves_from_start_to_end() -> None:
    algorithm = _planner("bayes-swarm")
    s = algorithm.settings
    assert algorithm.alpha(0.0) == pytest.approx(s.alpha_start)
    assert algorithm.alpha(-5.0) == pytest.approx(s.alpha_start)
    assert algorithm.alpha(s.alpha_tau_s) == pytest.approx(
        s.alpha_end + (s.alpha_start - s.alpha_end) / math.e
    )
    assert algorithm.alpha(1e6) == pytest.approx(s.alpha_end)


# -- 7. BS-P's exploration trigger ---------------------------------------------------------


def _trap_first_choice(
    monkeypatch: pytest.MonkeyPatch, algorithm: BayesSwarm, offset: float
) -> list[float]:
    """Make the first ``_best_point`` of a decision return ``here + (offset, 0)``; later
    calls are real. Returns the alphas it was called with."""
    alphas: list[float] = []
    original = algorithm._best_point

    def trapped(frame: _Frame) -> Point:
        alphas.append(frame.alpha)
        if len(alphas) == 1:
            return frame.here[0] + offset, frame.here[1]
        return original(frame)

    monkeypatch.setattr(algorithm, "_best_point", trapped)
    return alphas


def test_bsp_replans_with_explore_alpha_when_the_step_is_short(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    algorithm = _planner("bs-p")
    here = _tell_formation(algorithm)
    alphas = _trap_first_choice(monkeypatch, algorithm, 0.0)
    proposal, t = _first_move(algorithm, here)
    s = algorithm.settings
    assert alphas == [pytest.approx(algorithm.alpha(t)), s.explore_alpha]
    assert math.dist(proposal.waypoint, here) > s.explore_epsilon_m


@pytest.mark.parametrize(("offset", "replans"), [(0.09, True), (0.11, False)])
def test_bsp_trigger_threshold_is_explore_epsilon(
    monkeypatch: pytest.MonkeyPatch, offset: float, replans: bool
) -> None:
    algorithm = _planner("bs-p")
    here = _tell_formation(algorithm)
    alphas = _trap_first_choice(monkeypatch, algorithm, offset)
    proposal, _ = _first_move(algorithm, here)
    assert len(alphas) == (2 if replans else 1)
    if not replans:
        assert proposal.waypoint == pytest.approx((here[0] + offset, here[1]))


def test_bayes_swarm_has_no_exploration_trigger(monkeypatch: pytest.MonkeyPatch) -> None:
    algorithm = _planner("bayes-swarm")
    here = _tell_formation(algorithm)
    alphas = _trap_first_choice(monkeypatch, algorithm, 0.0)
    proposal, _ = _first_move(algorithm, here)
    assert len(alphas) == 1
    assert proposal.waypoint == pytest.approx(here)


# -- 8. belief map ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", FAST_PLANNERS)
def test_belief_map_has_the_grid_shape_and_peaks_at_a_clean_source(name: str) -> None:
    algorithm = _planner(name)
    assert algorithm.belief_map(7, 5) is None
    paths = [
        _line((-0.9, -0.9), (0.95, 0.95), n=60),
        _line((-0.9, 0.85), (0.95, 0.85), n=60),
        _line((0.85, -0.9), (0.85, 0.95), n=60),
        _line((0.3, 0.95), (0.95, 0.3), n=60),
    ]
    for robot, samples in enumerate(paths):
        algorithm.tell(robot, samples)
    assert algorithm.belief_map(7, 5) is None  # before the first decision: nothing fitted
    algorithm.ask((0.0, 0.0), 30.0)
    small = algorithm.belief_map(7, 5)
    assert small is not None
    assert small.mean_db.shape == small.std_db.shape == (5, 7)
    assert np.all(np.isfinite(small.mean_db)) and np.all(np.isfinite(small.std_db))
    assert np.all(small.std_db >= 0.0)
    assert small.samples == 240
    assert small.expected_source is not None and _inside(small.expected_source)
    full = algorithm.belief_map(41, 41)
    assert full is not None
    iy, ix = np.unravel_index(int(np.argmax(full.mean_db)), full.mean_db.shape)
    axis = np.linspace(-1.0, 1.0, 41)
    assert math.dist((axis[ix], axis[iy]), SOURCE) <= 0.1
    proposal, _ = _first_move(algorithm, (0.95, 0.95), 5.0)
    after = algorithm.belief_map(3, 3)
    assert after is not None
    assert after.expected_source == proposal.expected_source


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize(("name", "fits_after_two"), [("bs-p", 1), ("naive-gp", 2)])
def test_only_the_naive_planner_refits_at_every_decision(name: str, fits_after_two: int) -> None:
    """The fast belief refits on its growth schedule; the baseline at every decision."""
    algorithm = _planner(name)
    here = _tell_formation(algorithm)
    proposal, t = _first_move(algorithm, here)
    assert algorithm.belief.fits == 1
    algorithm.ask(proposal.waypoint, t + 4.0)
    assert algorithm.belief.fits == fits_after_two


# -- 9. parameters -----------------------------------------------------------------------------


def test_registry_accepts_valid_params() -> None:
    algorithm = registry.create(
        "bs-p", algorithm_context(), {"rays": 36, "alpha_start": 0.2, "beta": 2}
    )
    assert isinstance(algorithm, BayesSwarm)
    assert algorithm.settings == BayesSwarmParams(rays=36, alpha_start=0.2, beta=2.0)


# -- 9. the arena's size ---------------------------------------------------------------------


def test_the_belief_scales_with_the_arena_and_keeps_the_papers_defaults() -> None:
    paper = _planner("bs-p")
    assert arena_scale(Arena()) == 1.0
    assert arena_scale(Arena(x_min=-0.5, x_max=0.5, y_min=-0.5, y_max=0.5)) == 1.0
    assert isinstance(paper.belief, FieldBelief)
    assert paper.belief.bounds.lengthscale == (0.2, 3.0)
    assert paper.coverage.step == pytest.approx(0.05)
    big_arena = Arena(x_min=-5.0, x_max=5.0, y_min=-5.0, y_max=5.0)
    context = replace(algorithm_context(0, 7), arena=big_arena)
    big = registry.create("bs-p", context)
    assert isinstance(big, BayesSwarm) and isinstance(big.belief, FieldBelief)
    assert arena_scale(big_arena) == 5.0
    assert big.belief.bounds.lengthscale == pytest.approx((1.0, 15.0))
    assert big.belief.prior.lengthscale[0] == pytest.approx(3.0)
    assert big.belief.cells.cell_m == pytest.approx(0.1)
    assert big.coverage.step == pytest.approx(0.25)
