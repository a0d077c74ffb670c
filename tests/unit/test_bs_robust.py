"""BS-R: samples carry how fast the wheels turned, and the planner uses it."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
from helpers import algorithm_context, obs_fields

from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import Samples
from swarm_agent.algorithms.bs_robust import BayesSwarmRobust, DriveBias
from swarm_agent.config import Arena
from swarm_agent.protocol import ObsBatch


def _planner(**params: float) -> BayesSwarmRobust:
    algorithm = registry.create("bs-r", algorithm_context(0, 7), params or None)
    assert isinstance(algorithm, BayesSwarmRobust)
    return algorithm


def _samples(n: int, *, level: float, drive: float, x0: float = -0.5) -> Samples:
    x = np.linspace(x0, x0 + 0.3, n)
    return Samples(
        t=np.arange(n) * 0.1,
        x=x,
        y=np.zeros(n),
        spl=np.full(n, level) + 0.01 * np.arange(n),
        drive=np.full(n, drive),
    )


def test_obs_drive_is_empty_or_one_fraction_per_sample() -> None:
    fields = obs_fields()
    n = len(fields["t"])
    assert ObsBatch(**fields).drive == []
    assert ObsBatch(**fields, drive=[0.5] * n).drive == [0.5] * n
    with pytest.raises(ValueError, match="drive"):
        ObsBatch(**fields, drive=[0.5] * (n + 1))
    with pytest.raises(ValueError, match="drive"):
        ObsBatch(**fields, drive=[1.5] * n)
    wire = msgspec.msgpack.encode(ObsBatch(**fields))
    assert msgspec.msgpack.decode(wire, type=ObsBatch).drive == []  # old senders


def test_samples_without_drive_count_as_heard_standing_still() -> None:
    samples = Samples(t=[0.0, 1.0], x=[0.0, 0.1], y=[0.0, 0.0], spl=[40.0, 41.0])
    assert samples.drive.tolist() == [0.0, 0.0]
    obs = ObsBatch(**obs_fields())
    assert np.all(Samples.from_obs(obs).drive == 0.0)
    both = Samples.concatenate([samples, _samples(3, level=50.0, drive=0.8)])
    assert both.drive.tolist() == [0.0, 0.0, 0.8, 0.8, 0.8]


def test_drive_bias_compares_driving_with_standing_still_in_the_same_cell() -> None:
    bias = DriveBias(Arena(), pairs=5)
    still = _samples(10, level=44.0, drive=0.0)
    bias.add(still.x, still.y, still.spl, np.zeros(10, dtype=bool))
    assert bias.bias_db is None
    louder = _samples(10, level=50.0, drive=0.8)
    bias.add(louder.x, louder.y, louder.spl, np.ones(10, dtype=bool))
    assert bias.bias_db == pytest.approx(6.0, abs=0.1)
    elsewhere = _samples(10, level=90.0, drive=0.8, x0=0.5)  # no still samples there
    bias.add(elsewhere.x, elsewhere.y, elsewhere.spl, np.ones(10, dtype=bool))
    assert bias.bias_db == pytest.approx(6.0, abs=0.1)


def test_samples_heard_driving_stay_out_while_driving_is_louder() -> None:
    planner = _planner(bias_pairs=5)
    planner.tell(0, _samples(10, level=44.0, drive=0.0))
    planner.tell(0, _samples(10, level=50.0, drive=0.8))
    assert planner.belief.samples == 10
    assert not planner.driving_counts


def test_every_sample_counts_once_driving_is_shown_not_to_matter() -> None:
    planner = _planner(bias_pairs=15)
    planner.tell(0, _samples(10, level=44.0, drive=0.0))
    planner.tell(0, _samples(10, level=44.0, drive=0.8))  # held: 10 pairs of 15
    assert planner.belief.samples == 10
    planner.tell(0, _samples(10, level=44.0, drive=0.8))
    assert planner.driving_counts
    assert planner.belief.samples == 30  # the held ones too


def test_the_robot_listens_standing_still_at_each_arrival() -> None:
    planner = _planner(listen_s=0.45, min_samples=0)
    for robot in range(4):
        planner.tell(robot, _samples(12, level=44.0 + robot, drive=0.0, x0=-0.5 + 0.1 * robot))
    t = 10.0
    first = planner.ask((0.0, 0.0), t)
    assert first.wait_s is None  # the first move: the start was spent standing still
    arrived = (0.2, 0.1)
    listen = planner.ask(arrived, t + 4.0)
    assert listen.waypoint == arrived and listen.wait_s == 0.45
    move = planner.ask(arrived, t + 4.5)
    assert move.wait_s is None and move.waypoint != arrived


def test_bs_r_listens_only_while_driving_may_matter() -> None:
    planner = _planner(listen_s=0.45, min_samples=0, bias_pairs=5)
    for robot in range(4):
        planner.tell(robot, _samples(12, level=44.0 + robot, drive=0.0, x0=-0.5 + 0.1 * robot))
    planner.tell(0, _samples(12, level=44.0, drive=0.8, x0=-0.5))
    assert planner.driving_counts
    planner.ask((0.0, 0.0), 10.0)
    assert planner.ask((0.2, 0.1), 14.0).wait_s is None


def _peak_grid(planner: BayesSwarmRobust, peak: tuple[float, float]) -> np.ndarray:
    """A belief mean on the coverage grid with one sharp peak at ``peak``."""
    points = planner.coverage.points
    distance = np.hypot(points[:, 0] - peak[0], points[:, 1] - peak[1])
    return 45.0 - 20.0 * np.log10(np.maximum(distance, 0.01))


def _argmax(planner: BayesSwarmRobust, grid_mean: np.ndarray) -> tuple[float, float]:
    """The expected source as ``ask`` finds it (``belief_map`` skips the hook)."""
    planner._before_argmax(grid_mean)
    return planner._expected_source(grid_mean)


def test_a_peak_reached_twice_without_the_source_becomes_a_decoy() -> None:
    planner = _planner(decoy_radius_m=0.5, decoy_visits=2, decoy_surround=0.0)
    reflection = (0.3, -0.6)
    grid_mean = _peak_grid(planner, reflection)
    first = _argmax(planner, grid_mean)
    assert first == pytest.approx(reflection, abs=0.03)
    planner.coverage.stamp(np.array([first[0]]), np.array([first[1]]))  # a robot was there
    second = _argmax(planner, grid_mean)  # the next cell of the same peak
    assert np.hypot(second[0] - 0.3, second[1] + 0.6) < 0.3
    assert planner.decoys == []
    planner.coverage.stamp(np.array([second[0]]), np.array([second[1]]))
    for _ in range(3):  # the belief exported, as belief_map does: no change
        planner._expected_source(grid_mean)
    assert planner.decoys == []
    third = _argmax(planner, grid_mean)
    [decoy] = planner.decoys
    assert np.hypot(decoy[0] - 0.3, decoy[1] + 0.6) < 0.1
    assert np.hypot(third[0] - decoy[0], third[1] - decoy[1]) > 0.5  # the argmax left it


def test_a_peak_is_a_decoy_only_once_its_surroundings_are_covered() -> None:
    # Reached twice at its centre only, a peak may be the flank of the true source: the
    # field can rise on where no robot has been. Covered all round, it is a decoy.
    planner = _planner(decoy_radius_m=0.5, decoy_visits=2, decoy_surround=0.6)
    reflection = (0.3, -0.6)
    grid_mean = _peak_grid(planner, reflection)
    for _ in range(3):
        here = _argmax(planner, grid_mean)
        planner.coverage.stamp(np.array([here[0]]), np.array([here[1]]))
    assert planner.decoys == []
    angles = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    for r in (0.15, 0.3, 0.45):  # the robots circled it
        planner.coverage.stamp(0.3 + r * np.cos(angles), -0.6 + r * np.sin(angles))
    for _ in range(3):
        here = _argmax(planner, grid_mean)
        planner.coverage.stamp(np.array([here[0]]), np.array([here[1]]))
    [decoy] = planner.decoys
    assert np.hypot(decoy[0] - 0.3, decoy[1] + 0.6) < 0.15


def test_a_flat_belief_marks_no_decoy() -> None:
    planner = _planner(decoy_visits=1)
    flat = np.full(len(planner.coverage.points), 44.0)
    flat[7] = 44.5
    first = _argmax(planner, flat)
    planner.coverage.stamp(np.array([first[0]]), np.array([first[1]]))
    _argmax(planner, flat)
    assert planner.decoys == []


def test_samples_heard_driving_are_held_within_a_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("swarm_agent.algorithms.bs_robust.MAX_HELD_SAMPLES", 25)
    planner = _planner(bias_pairs=10_000)  # never decides
    for _ in range(5):
        planner.tell(0, _samples(10, level=50.0, drive=0.8))
    assert sum(len(held[0]) for held in planner._held) <= 25
