"""The plugin interface, the registry and the built-in algorithms (random walk, PSO)."""

from __future__ import annotations

import logging
import math
from importlib.metadata import EntryPoint

import msgspec
import numpy as np
import pytest
from helpers import algorithm_context

from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import (
    AlgorithmContext,
    NoParams,
    Proposal,
    Samples,
    SearchAlgorithm,
)
from swarm_agent.algorithms.pso import ParticleSwarm, PsoParams
from swarm_agent.algorithms.random_walk import RandomWalk
from swarm_agent.config import Arena
from swarm_agent.errors import ConfigError, UnknownAlgorithmError
from swarm_agent.protocol import ObsBatch

ARENA = Arena()
MARGIN = 0.05
SOURCE = (0.85, 0.85)


def _field(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A clean point-source level: higher near SOURCE."""
    r = np.maximum(np.hypot(x - SOURCE[0], y - SOURCE[1]), 0.01)
    return 40.0 - 20.0 * np.log10(r)


def _path(start: tuple[float, float], end: tuple[float, float], t0: float = 0.0) -> Samples:
    """Samples every few centimetres along the straight path from start to end."""
    s = np.linspace(0.0, 1.0, 25)
    x = start[0] + s * (end[0] - start[0])
    y = start[1] + s * (end[1] - start[1])
    return Samples(t=t0 + 4.0 * s, x=x, y=y, spl=_field(x, y))


def _inside(point: tuple[float, float]) -> bool:
    return ARENA.contains(point[0], point[1], MARGIN - 1e-12)


# -- context and samples ---------------------------------------------------------------


def test_context_max_step_is_speed_times_horizon() -> None:
    assert algorithm_context().max_step_m == pytest.approx(0.48)


def test_context_rejects_a_margin_that_leaves_no_arena() -> None:
    with pytest.raises(ValueError):
        AlgorithmContext(0, 1, ARENA, 1.0, 0.12, 4.0, np.random.default_rng(0))


def test_samples_columns_are_checked_and_read_only() -> None:
    s = Samples(t=[0.0, 1.0], x=[0.1, 0.2], y=[0.3, 0.4], spl=[50.0, 51.0])  # type: ignore[arg-type]
    assert len(s) == 2
    assert s.spl.dtype == np.float64
    with pytest.raises(ValueError):
        s.x[0] = 5.0
    with pytest.raises(ValueError):
        Samples(t=np.zeros(2), x=np.zeros(2), y=np.zeros(3), spl=np.zeros(2))
    mine = np.array([1.0, 2.0])
    Samples(t=mine, x=mine, y=mine, spl=mine)
    mine[0] = 3.0  # the caller's array stays writable


def test_samples_from_obs_and_concatenate() -> None:
    batch = ObsBatch(
        robot=2, seq=0, stamp=0.5, t=[0.0, 0.5], x=[0.1, 0.2], y=[0.0, 0.1], spl=[50.0, 52.0]
    )
    a = Samples.from_obs(batch)
    assert a.t.tolist() == [0.0, 0.5]
    assert a.spl.tolist() == [50.0, 52.0]
    b = _path((0.0, 0.0), (0.1, 0.0))
    both = Samples.concatenate([a, b])
    assert len(both) == len(a) + len(b)
    assert both.x[: len(a)].tolist() == a.x.tolist()
    assert len(Samples.concatenate([])) == 0


# -- base class bookkeeping ----------------------------------------------------------


def test_plans_are_tracked_and_forgotten() -> None:
    algorithm = RandomWalk(algorithm_context(robot_id=0))
    algorithm.tell_plan(1, (0.2, 0.3))
    algorithm.tell_plan(2, (0.5, 0.5))
    algorithm.tell_plan(0, (0.9, 0.9))  # our own plan is not a peer's
    assert algorithm.peer_plans == {1: (0.2, 0.3), 2: (0.5, 0.5)}
    algorithm.tell_plan(1, None)
    algorithm.forget(2)
    algorithm.forget(3)  # unknown peers are fine
    assert algorithm.peer_plans == {}


def test_clip_keeps_points_inside_the_arena_minus_margin() -> None:
    algorithm = RandomWalk(algorithm_context())
    assert algorithm.clip(5.0, -5.0) == (1.0 - MARGIN, -1.0 + MARGIN)
    assert algorithm.clip(0.2, 0.3) == (0.2, 0.3)


def test_wrong_params_type_is_refused() -> None:
    with pytest.raises(TypeError):
        ParticleSwarm(algorithm_context(), NoParams())


def test_a_plugin_needs_tell_and_ask() -> None:
    class Incomplete(SearchAlgorithm):
        name = "incomplete"

    with pytest.raises(TypeError):
        Incomplete(algorithm_context())  # type: ignore[abstract]


# -- random walk -----------------------------------------------------------------------


def _walk(robot_id: int, seed: int, n: int = 20) -> list[tuple[float, float]]:
    algorithm = registry.create("random-walk", algorithm_context(robot_id, seed), {})
    return [algorithm.ask((0.0, 0.0), float(k)).waypoint for k in range(n)]


def test_random_walk_is_seeded_per_robot() -> None:
    assert _walk(0, 11) == _walk(0, 11)
    assert _walk(0, 11) != _walk(1, 11)
    assert _walk(0, 11) != _walk(0, 12)


def test_random_walk_stays_in_the_arena_and_covers_it() -> None:
    points = np.array(_walk(3, 5, n=2000))
    assert all(_inside((float(x), float(y))) for x, y in points)
    assert points[:, 0].min() < -0.8 < 0.8 < points[:, 0].max()
    assert points[:, 1].min() < -0.8 < 0.8 < points[:, 1].max()


def test_random_walk_ignores_data() -> None:
    assert RandomWalk.uses_peer_data is False
    a = RandomWalk(algorithm_context(seed=3))
    b = RandomWalk(algorithm_context(seed=3))
    a.tell(0, _path((0.0, 0.0), (0.5, 0.5)))
    a.tell(1, _path((0.5, 0.0), (0.5, 0.5)))
    assert a.ask((0.0, 0.0), 0.0) == b.ask((0.0, 0.0), 0.0)


# -- PSO -------------------------------------------------------------------------------


def test_pso_without_samples_keeps_its_initial_velocity() -> None:
    context = algorithm_context(seed=1)
    pso = ParticleSwarm(context, PsoParams(inertia=1.0))
    speed = math.hypot(*pso.velocity)
    assert speed == pytest.approx(0.5 * context.max_step_m)
    # p_best = g_best = position before any sample, so only inertia moves the particle.
    vx, vy = pso.velocity
    proposal = pso.ask((0.0, 0.0), 0.0)
    assert proposal.waypoint == pytest.approx((vx, vy))
    assert proposal.expected_source is None


def test_pso_moves_towards_a_better_global_best() -> None:
    pso = ParticleSwarm(algorithm_context(robot_id=0, seed=2), PsoParams(inertia=0.0))
    here = (-0.5, -0.5)
    pso.tell(0, Samples(t=[0.0], x=[here[0]], y=[here[1]], spl=[40.0]))  # type: ignore[arg-type]
    pso.tell(1, _path((0.3, 0.3), (0.6, 0.6)))  # a peer found louder places
    assert pso.p_best == here
    assert pso.g_best == pytest.approx((0.6, 0.6))
    for _ in range(20):
        waypoint = pso.ask(here, 0.0).waypoint
        step = (waypoint[0] - here[0], waypoint[1] - here[1])
        length = math.hypot(*step)
        assert 0.0 < length <= pso.context.max_step_m + 1e-12
        # With no inertia and p_best == position the step points straight at g_best.
        direction = math.atan2(step[1], step[0])
        assert direction == pytest.approx(math.radians(45.0))


def test_pso_bests_come_from_samples_along_trajectories() -> None:
    pso = ParticleSwarm(algorithm_context(robot_id=0))
    # Own path passes closest to the source in its middle, not at either end (waypoint).
    own = _path((0.2, 0.9), (0.9, 0.2))
    pso.tell(0, own)
    middle = int(np.argmax(own.spl))
    assert 0 < middle < len(own) - 1
    assert pso.p_best == pytest.approx((own.x[middle], own.y[middle]))
    # A worse peer path does not change either best; a better one moves only g_best.
    pso.tell(2, _path((-0.9, -0.9), (-0.5, -0.9)))
    assert pso.g_best == pso.p_best
    better = _path((0.6, 0.6), (0.84, 0.84))
    pso.tell(3, better)
    assert pso.g_best == pytest.approx((0.84, 0.84))
    assert pso.p_best == pytest.approx((own.x[middle], own.y[middle]))
    assert pso.ask((0.5, 0.5), 10.0).expected_source == pytest.approx((0.84, 0.84))


def test_pso_respects_max_step_and_arena() -> None:
    rng = np.random.default_rng(4)
    context = algorithm_context(seed=9)
    pso = ParticleSwarm(context, PsoParams(inertia=1.0, local=2.0, social=2.0))
    for k in range(300):
        hx, hy, fx, fy = (float(v) for v in rng.uniform(-1, 1, 4))
        here = ARENA.clamp(hx, hy, MARGIN)
        pso.tell(int(rng.integers(0, 4)), _path(here, ARENA.clamp(fx, fy, MARGIN), float(k)))
        waypoint = pso.ask(here, float(k)).waypoint
        assert _inside(waypoint)
        assert math.dist(waypoint, here) <= context.max_step_m + 1e-9


def test_pso_finds_a_clean_source() -> None:
    """Four particles sharing samples along their paths converge near the source."""
    robots = 4
    algorithms = [
        registry.create("pso", algorithm_context(i, seed=5, robots=robots), {})
        for i in range(robots)
    ]
    positions = [(0.1 * i - 0.15, 0.0) for i in range(robots)]
    closest = math.inf
    for k in range(40):
        for i, algorithm in enumerate(algorithms):
            waypoint = algorithm.ask(positions[i], 4.0 * k).waypoint
            samples = _path(positions[i], waypoint, 4.0 * k)
            for other in algorithms:
                other.tell(i, samples)
            positions[i] = waypoint
            closest = min(closest, math.dist(waypoint, SOURCE))
    assert closest < 0.2


def test_pso_ignores_empty_batches() -> None:
    pso = ParticleSwarm(algorithm_context())
    pso.tell(0, Samples.empty())
    assert pso.p_best is None
    assert pso.g_best is None


# -- registry ----------------------------------------------------------------------------


def test_registry_lists_the_built_ins_through_entry_points() -> None:
    found = registry.available()
    assert found["random-walk"] is RandomWalk
    assert found["pso"] is ParticleSwarm
    assert RandomWalk.name == "random-walk"
    assert ParticleSwarm.name == "pso"


def test_registry_creates_with_validated_params() -> None:
    pso = registry.create("pso", algorithm_context(), {"social": 2, "inertia": 0.4})
    assert isinstance(pso, ParticleSwarm)
    assert pso.settings == PsoParams(inertia=0.4, social=2.0)
    assert isinstance(registry.create("random-walk", algorithm_context(), {}), RandomWalk)
    assert isinstance(registry.create("random-walk", algorithm_context(), None), RandomWalk)
    assert isinstance(pso.ask((0.0, 0.0), 0.0), Proposal)


def test_registry_rejects_unknown_names() -> None:
    with pytest.raises(UnknownAlgorithmError) as caught:
        registry.create("simulated-annealing", algorithm_context(), {})
    assert "simulated-annealing" in str(caught.value)
    assert "pso" in str(caught.value)
    assert "random-walk" in str(caught.value)


@pytest.mark.parametrize(
    ("name", "params", "field"),
    [
        ("pso", {"inertia": "high"}, "algorithms.pso.inertia"),
        ("pso", {"social": -1.0}, "algorithms.pso.social"),
        ("pso", {"initial_speed_fraction": 1.5}, "algorithms.pso.initial_speed_fraction"),
        ("pso", {"global_": 1.0}, "algorithms.pso.global_"),
        ("random-walk", {"step": 0.3}, "algorithms.random-walk.step"),
        ("bayes-swarm", {"rays": 10}, "algorithms.bayes-swarm.rays"),
        ("bayes-swarm", {"rays": 4}, "algorithms.bayes-swarm.rays"),
        ("bs-p", {"alpha_start": 2}, "algorithms.bs-p.alpha_start"),
        ("bs-p", {"explore_alpha": -0.1}, "algorithms.bs-p.explore_alpha"),
        ("naive-gp", {"rings": 1}, "algorithms.naive-gp.rings"),
        ("bayes-swarm", {"refit_growth": 1.0}, "algorithms.bayes-swarm.refit_growth"),
        ("bayes-swarm", {"alpha_tau_s": 0.0}, "algorithms.bayes-swarm.alpha_tau_s"),
        ("bs-p", {"grid_step_m": 0.0}, "algorithms.bs-p.grid_step_m"),
        ("bs-p", {"beta": "much"}, "algorithms.bs-p.beta"),
        ("bs-p", {"no_such": 1}, "algorithms.bs-p.no_such"),
    ],
)
def test_registry_rejects_bad_params_naming_the_field(
    name: str, params: dict[str, object], field: str
) -> None:
    with pytest.raises(ConfigError) as caught:
        registry.create(name, algorithm_context(), params)
    assert caught.value.field == field
    assert str(caught.value).startswith(field + ": ")
    assert "\n" not in str(caught.value)


def _with_extra_entry_points(monkeypatch: pytest.MonkeyPatch, *extra: EntryPoint) -> None:
    real = registry.entry_points

    def fake(*, group: str) -> list[EntryPoint]:
        return [*real(group=group), *extra]

    monkeypatch.setattr(registry, "entry_points", fake)


def test_a_broken_plugin_is_logged_and_named_when_requested(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    broken = EntryPoint(
        "broken", "no_such_module_for_swarm_tests:Thing", registry.ENTRY_POINT_GROUP
    )
    not_an_algorithm = EntryPoint("not-one", "math:pi", registry.ENTRY_POINT_GROUP)
    _with_extra_entry_points(monkeypatch, broken, not_an_algorithm)
    with caplog.at_level(logging.WARNING, logger=registry.__name__):
        found = registry.available()
    assert set(found) == {
        "bayes-swarm",
        "bs-p",
        "bs-r",
        "lawnmower",
        "naive-gp",
        "pso",
        "random-walk",
    }
    assert "broken" in caplog.text
    assert "not-one" in caplog.text
    with pytest.raises(ConfigError) as caught:
        registry.create("broken", algorithm_context(), {})
    assert not isinstance(caught.value, UnknownAlgorithmError)
    assert "broken" in str(caught.value)
    assert "no_such_module_for_swarm_tests" in str(caught.value)
    with pytest.raises(ConfigError, match="not-one"):
        registry.create("not-one", algorithm_context(), {})


def test_a_third_party_plugin_is_found(monkeypatch: pytest.MonkeyPatch) -> None:
    point = EntryPoint("toy", f"{__name__}:Toy", registry.ENTRY_POINT_GROUP)
    _with_extra_entry_points(monkeypatch, point)
    toy = registry.create("toy", algorithm_context(), {"target": [0.5, -0.5]})
    assert isinstance(toy, Toy)
    assert toy.ask((0.0, 0.0), 0.0).waypoint == (0.5, -0.5)
    with pytest.raises(ConfigError) as caught:
        registry.create("toy", algorithm_context(), {"target": [0.5]})
    assert caught.value.field == "algorithms.toy.target"


class ToyParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    target: tuple[float, float] = (0.0, 0.0)


class Toy(SearchAlgorithm):
    """The smallest useful plugin: always the same waypoint."""

    name = "toy"
    Params = ToyParams

    def tell(self, robot: int, samples: Samples) -> None:
        pass

    def ask(self, position: tuple[float, float], t: float) -> Proposal:
        return Proposal(waypoint=self.clip(*self.params.target))


def test_context_seed_gives_independent_reproducible_streams() -> None:
    a = registry.context_seed(42, 0).random(5)
    assert np.array_equal(a, registry.context_seed(42, 0).random(5))
    assert not np.array_equal(a, registry.context_seed(42, 1).random(5))
    assert not np.array_equal(a, registry.context_seed(43, 0).random(5))
    with pytest.raises(ValueError):
        registry.context_seed(-1, 0)
