"""The decision benchmark's parts: its data, its protocol and its report (no timing claims)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from sim.bench import cli
from sim.bench.data import DecisionData, generate, paper_mission
from sim.bench.decision import (
    DecisionResult,
    batch_size,
    build_planner,
    default_decisions,
    measure,
    run_decisions,
    warm_samples,
)
from sim.bench.report import format_table, naive_ratio, write_json
from sim.source import SoundField
from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import Proposal, Samples, SearchAlgorithm
from swarm_agent.algorithms.pso import ParticleSwarm
from swarm_agent.config import MissionFile, Source
from swarm_agent.errors import ConfigError

MISSION = paper_mission()
SPEED = 0.12
RATE_HZ = 10.0
MARGIN = 0.05


@pytest.fixture(scope="module")
def noisy() -> DecisionData:
    return generate(4001, seed=3, mission=MISSION)


def _by_robot(data: DecisionData, robot: int) -> np.ndarray:
    return np.flatnonzero(data.robot == robot)


# -- the paper file gives the agent's settings ----------------------------------------------


def test_the_paper_file_gives_the_settings_the_protocol_names() -> None:
    agent = MISSION.agent
    assert (agent.nominal_speed_mps, agent.sample_rate_hz) == (SPEED, RATE_HZ)
    assert (agent.arena_margin_m, agent.decision_horizon_s, agent.obs_flush_s) == (MARGIN, 4.0, 0.5)
    arena = MISSION.arena
    assert (arena.x_min, arena.x_max, arena.y_min, arena.y_max) == (-1.0, 1.0, -1.0, 1.0)


# -- data ------------------------------------------------------------------------------------


def test_shapes_and_robot_interleaving(noisy: DecisionData) -> None:
    n = 4001  # not a multiple of the team size: the last tick is cut
    assert len(noisy) == n and noisy.robots == 4
    for column in (noisy.t, noisy.robot, noisy.x, noisy.y, noisy.spl):
        assert column.shape == (n,)
    assert noisy.peer_waypoints.shape == (n, 3, 2)
    assert noisy.robot[:8].tolist() == [0, 1, 2, 3, 0, 1, 2, 3]
    assert noisy.robot[-1] == 0


def test_samples_are_in_time_order_at_ten_hertz_per_robot(noisy: DecisionData) -> None:
    assert np.all(np.diff(noisy.t) >= 0)
    assert noisy.t[0] == 0.0
    for robot in range(4):
        assert np.allclose(np.diff(noisy.t[_by_robot(noisy, robot)]), 1.0 / RATE_HZ)
    assert np.count_nonzero(noisy.t < 10.0) == 400  # 40 samples per second of mission


def test_every_position_and_waypoint_is_inside_the_arena_minus_the_margin(
    noisy: DecisionData,
) -> None:
    arena = MISSION.arena
    tol = 1e-12
    for x, y in ((noisy.x, noisy.y), (noisy.peer_waypoints[..., 0], noisy.peer_waypoints[..., 1])):
        assert np.all(x >= arena.x_min + MARGIN - tol) and np.all(x <= arena.x_max - MARGIN + tol)
        assert np.all(y >= arena.y_min + MARGIN - tol) and np.all(y <= arena.y_max - MARGIN + tol)


def test_robots_drive_at_most_at_the_nominal_speed_and_mostly_at_it(noisy: DecisionData) -> None:
    for robot in range(4):
        pick = _by_robot(noisy, robot)
        speed = np.hypot(np.diff(noisy.x[pick]), np.diff(noisy.y[pick])) * RATE_HZ
        assert speed.max() <= SPEED + 1e-9
        assert np.median(speed) == pytest.approx(SPEED)  # only corners are cut


def test_peers_drive_towards_their_planned_waypoint(noisy: DecisionData) -> None:
    for peer in (1, 2, 3):
        pick = _by_robot(noisy, peer)
        waypoint = noisy.peer_waypoints[pick, peer - 1]
        gap = np.hypot(waypoint[:, 0] - noisy.x[pick], waypoint[:, 1] - noisy.y[pick])
        same = np.all(waypoint[1:] == waypoint[:-1], axis=1)
        step = SPEED / RATE_HZ
        assert np.allclose(gap[:-1][same] - gap[1:][same], step)
        assert np.all(gap[:-1][~same] <= step + 1e-9)  # a new waypoint once the old is reached
        assert np.count_nonzero(~same) >= 5


def test_noisy_level_is_the_simulator_model_plus_1_5_db_gaussian(noisy: DecisionData) -> None:
    field = SoundField(Source(p0_pa=MISSION.source.p0_pa), position=(0.85, 0.85))
    residual = noisy.spl - field.true_spl(noisy.x, noisy.y)
    assert residual.std() == pytest.approx(1.5, abs=0.1)
    assert residual.mean() == pytest.approx(0.0, abs=0.1)
    assert MISSION.source.p0_pa == 0.00495


def test_clean_level_is_the_simulator_model_exactly() -> None:
    data = generate(400, seed=3, mission=MISSION, noise="clean")
    field = SoundField(MISSION.source, position=(0.85, 0.85))
    assert np.allclose(data.spl, field.true_spl(data.x, data.y), rtol=0.0, atol=1e-9)


def test_same_seed_same_data_other_seed_other_data_and_smaller_n_is_a_prefix() -> None:
    a, b = generate(800, 5, MISSION), generate(800, 5, MISSION)
    fields = ("t", "robot", "x", "y", "spl", "peer_waypoints")
    for name in fields:
        assert np.array_equal(getattr(a, name), getattr(b, name))
    other = generate(800, 6, MISSION)
    assert not np.array_equal(a.x, other.x)
    assert not np.array_equal(a.spl - other.spl, np.zeros(800))
    small = generate(301, 5, MISSION)
    for name in fields:
        assert np.array_equal(getattr(small, name), getattr(a, name)[:301])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"n": 0}, "n must"), ({"seed": -1}, "seed"), ({"noise": "lab-like"}, "noise")],
)
def test_generate_rejects_bad_arguments(kwargs: dict[str, Any], message: str) -> None:
    args: dict[str, Any] = {"n": 10, "seed": 1, "mission": MISSION, **kwargs}
    with pytest.raises(ValueError, match=message):
        generate(**args)


# -- protocol sizes ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "b"), [(60, 4), (249, 4), (250, 5), (1000, 20), (2000, 40), (8000, 40), (32000, 40)]
)
def test_batch_size_is_n_over_50_clipped_to_4_40(n: int, b: int) -> None:
    assert batch_size(n) == b


def test_warm_samples_and_too_small_n() -> None:
    assert warm_samples(250, 20) == 150
    assert warm_samples(32000, 20) == 31200
    assert warm_samples(2000, 5) == 1800
    with pytest.raises(ValueError, match="needs at least 81"):
        warm_samples(80, 20)
    assert default_decisions("naive-gp") == 5
    assert default_decisions("bs-p") == 20


def test_the_planner_gets_the_agents_context_for_robot_0() -> None:
    context = build_planner("random-walk", MISSION, seed=9, robots=4).context  # draws nothing
    assert (context.robot_id, context.robots, context.arena) == (0, 4, MISSION.arena)
    assert context.success_radius_m == MISSION.mission.success_radius_m
    assert (context.margin_m, context.nominal_speed_mps, context.decision_horizon_s) == (
        MARGIN,
        SPEED,
        4.0,
    )
    assert context.rng.random() == registry.context_seed(9, 0).random()


# -- the measurement -------------------------------------------------------------------------------


class CountingPlanner(SearchAlgorithm):
    """Records what it was told and what it held at each ``ask``."""

    name: ClassVar[str] = "counting"
    uses_peer_data: ClassVar[bool] = True

    def __init__(self) -> None:
        super().__init__(build_planner("random-walk", MISSION, seed=1, robots=4).context)
        self.told: list[tuple[int, Samples]] = []
        self.asks: list[dict[str, Any]] = []

    def tell(self, robot: int, samples: Samples) -> None:
        self.told.append((robot, samples))

    def ask(self, position: tuple[float, float], t: float) -> Proposal:
        self.asks.append(
            {
                "held": sum(len(s) for _, s in self.told),
                "own": sum(len(s) for r, s in self.told if r == 0),
                "tells": len(self.told),
                "position": position,
                "t": t,
                "plans": dict(self.peer_plans),
            }
        )
        return Proposal(waypoint=position)


class OwnOnlyPlanner(CountingPlanner):
    uses_peer_data: ClassVar[bool] = False


def test_the_planner_holds_exactly_n_samples_at_the_last_decision() -> None:
    n, decisions = 300, 5
    data = generate(n, seed=2, mission=MISSION)
    planner = CountingPlanner()
    seconds = run_decisions(planner, data, decisions)
    assert seconds.shape == (decisions,) and np.all(seconds > 0)
    b, warm = batch_size(n), warm_samples(n, decisions)
    assert [a["held"] for a in planner.asks] == [warm + k * b for k in range(decisions + 1)]
    last = planner.asks[-1]
    assert last["held"] == n
    assert last["own"] == np.count_nonzero(data.robot == 0)
    assert last["t"] == data.t[-1]
    own_last = np.flatnonzero(data.robot == 0)[-1]
    assert last["position"] == (data.x[own_last], data.y[own_last])
    assert last["plans"] == {r: tuple(data.peer_waypoints[-1, r - 1]) for r in (1, 2, 3)}


def test_samples_arrive_in_one_second_batches_then_one_batch_per_robot_per_decision() -> None:
    n, decisions = 300, 5
    data = generate(n, seed=2, mission=MISSION)
    planner = CountingPlanner()
    run_decisions(planner, data, decisions)
    warm_tells = planner.asks[0]["tells"]
    for _, samples in planner.told[:warm_tells]:
        assert len(set(np.floor(samples.t))) == 1  # one flush period
        assert np.all(np.diff(samples.t) > 0)
    assert [r for r, _ in planner.told[:4]] == [0, 1, 2, 3]  # own batch first, as the runtime
    for k in range(decisions):
        tells = planner.told[planner.asks[k]["tells"] : planner.asks[k + 1]["tells"]]
        assert [r for r, _ in tells] == [0, 1, 2, 3]
        assert sum(len(s) for _, s in tells) == batch_size(n)
    told = Samples.concatenate(s for _, s in planner.told)
    order = np.lexsort((np.concatenate([np.full(len(s), r) for r, s in planner.told]), told.t))
    assert np.array_equal(told.spl[order], data.spl)  # every sample once, none invented


def test_peer_samples_are_left_out_when_the_planner_does_not_use_them() -> None:
    data = generate(300, seed=2, mission=MISSION)
    planner = OwnOnlyPlanner()
    run_decisions(planner, data, 5)
    assert {r for r, _ in planner.told} == {0}
    assert planner.asks[-1]["held"] == np.count_nonzero(data.robot == 0)


@pytest.mark.parametrize("planner", ["random-walk", "pso"])
def test_measure_in_process_at_tiny_n(planner: str) -> None:
    result = measure(planner, 80, decisions=3, seed=1, mission=MISSION)
    assert (result.planner, result.n) == (planner, 80)
    assert 0.0 < result.p50_ms <= result.p95_ms
    assert result.peak_rss_mb > 1.0


def test_the_planner_gets_the_mission_files_params() -> None:
    mission = MissionFile(algorithms={"pso": {"inertia": 2.0}})
    planner = build_planner("pso", mission, seed=1, robots=4)
    assert isinstance(planner, ParticleSwarm)
    assert planner.settings.inertia == 2.0
    with pytest.raises(ConfigError, match=r"algorithms\.pso\.inertia"):
        build_planner("pso", MissionFile(algorithms={"pso": {"inertia": -1.0}}), 1, 4)


# -- report and command line ---------------------------------------------------------------------


def _row(planner: str, n: int, p95: float) -> DecisionResult:
    return DecisionResult(planner=planner, n=n, p50_ms=p95 / 2, p95_ms=p95, peak_rss_mb=50.0)


def test_ratio_is_naive_p95_over_planner_p95_where_both_were_measured() -> None:
    rows = [_row("bs-p", 250, 2.0), _row("bs-p", 8000, 4.0), _row("naive-gp", 250, 30.0)]
    assert naive_ratio(rows[0], rows) == pytest.approx(15.0)
    assert naive_ratio(rows[1], rows) is None
    assert naive_ratio(rows[2], rows) is None
    table = format_table(rows).splitlines()
    assert table[0].split()[:2] == ["planner", "n"]
    assert table[2].split() == ["bs-p", "250", "1.000", "2.000", "50.0", "15.0"]
    assert table[3].split()[-1] == "-"


def test_json_is_a_list_of_rows_and_its_directory_is_made(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "decision.json"
    write_json([_row("bs-p", 250, 2.0)], path)
    assert json.loads(path.read_text()) == [
        {"planner": "bs-p", "n": 250, "p50_ms": 1.0, "p95_ms": 2.0, "peak_rss_mb": 50.0}
    ]


def test_naive_gp_is_planned_only_up_to_naive_max_n_with_fewer_decisions(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(cli.registry, "algorithm_class", lambda name: SearchAlgorithm)
    args = cli.build_parser().parse_args(
        ["decision", "--planners", "pso,naive-gp", "--n", "4000,250,1000", "--naive-max-n", "1000"]
    )
    assert cli._plan(args) == [
        ("pso", 250, 20),
        ("pso", 1000, 20),
        ("pso", 4000, 20),
        ("naive-gp", 250, 5),
        ("naive-gp", 1000, 5),
    ]
    args = cli.build_parser().parse_args(["decision", "--planners", "naive-gp", "--decisions", "3"])
    assert [k for _, _, k in cli._plan(args)] == [3, 3, 3]


def test_unknown_planner_is_one_line_naming_the_registered_ones(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "decision.json"
    code = cli.main(["decision", "--planners", "pso,no-such-planner", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == [
        "swarm-bench: error: --planners: unknown algorithm 'no-such-planner'; installed: "
        + ", ".join(sorted(registry.available()))
    ]
    assert not out.exists()


def test_n_too_small_for_the_decisions_is_a_one_line_error(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = cli.main(["decision", "--planners", "pso", "--n", "40"])
    assert code == 2
    assert capsys.readouterr().err.strip() == (
        "swarm-bench: error: --n: n = 40 is too small for 20 decisions of 4 samples "
        "(needs at least 81)"
    )
