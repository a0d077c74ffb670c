"""Missions on the in-process engine: the world and every agent core in this process.

Planning and judging are the same code as in the processes (tests/integration/
test_backends_identical.py proves the two agree), so what they decide is tested here,
in seconds.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sim.engine import EngineRun, InProcessMission, run_inprocess
from swarm_agent.config import Case, load_mission, replace
from swarm_agent.protocol import MissionPhase

ROOT = Path(__file__).resolve().parents[2]
PAPER = load_mission(ROOT / "examples" / "paper.toml")


def _run(case: str = "C1", *, algorithm: str = "bs-p", seed: int = 1, robots: int = 4) -> EngineRun:
    return run_inprocess(PAPER, PAPER.case(case), robots=robots, seed=seed, algorithm=algorithm)


def test_the_same_seed_makes_the_same_mission() -> None:
    first, second = _run(seed=5), _run(seed=5)
    assert first.summary.trajectories == second.summary.trajectories
    assert first.summary.mission_time_s == second.summary.mission_time_s


def test_another_seed_makes_another_mission() -> None:
    assert _run(seed=5).summary.trajectories != _run(seed=6).summary.trajectories


@pytest.mark.parametrize("case", ["C1", "C3"])
def test_bs_p_finds_the_source_of_the_paper_cases(case: str) -> None:
    summary = _run(case).summary
    assert summary.phase == "found"
    assert summary.who in range(4)
    assert summary.ideal_time_s is not None
    assert summary.mission_time_s < 4 * summary.ideal_time_s
    assert summary.ticks == round(summary.mission_time_s * PAPER.sim.rate_hz)


def test_a_mission_that_finds_nothing_ends_at_its_time_limit() -> None:
    short = replace(PAPER, mission=replace(PAPER.mission, time_limit_s=5.0))
    run = run_inprocess(short, short.case("C3"), robots=4, seed=1, algorithm="random-walk")
    assert run.summary.phase == "timeout"
    assert run.summary.who is None
    assert run.summary.mission_time_s == pytest.approx(5.0)


def test_robots_stand_still_for_the_first_lag_ticks() -> None:
    engine = InProcessMission(PAPER, PAPER.case("C1"), robots=4, seed=1, algorithm="bs-p")
    engine.run()
    lag = PAPER.sim.lag_ticks
    for track in engine.world.trajectories:
        start = track[0][1:]
        assert all(point[1:] == start for point in track[: lag + 1])


def test_every_agent_holds_what_its_peers_sent_up_to_the_last_barrier() -> None:
    engine = InProcessMission(PAPER, PAPER.case("C1"), robots=4, seed=2, algorithm="bs-p")
    phase: MissionPhase = engine.run()
    assert phase == "found"
    barrier = {robot: obs for robot, obs, _ in engine.scheduler.barrier()}
    for core in engine.cores:
        assert core.phase == "found"
        for peer, obs_sent in barrier.items():
            if peer == core.robot_id:
                continue
            held = core.archive.batches.get(peer, {})
            assert set(range(obs_sent)) <= set(held), (core.robot_id, peer)


def test_a_world_that_cannot_be_built_is_an_error_before_any_tick() -> None:
    crowded = Case(name="crowd", start="random", source=(0.85, 0.85))
    tiny = replace(PAPER, arena=replace(PAPER.arena, x_min=-0.1, x_max=0.1, y_min=-0.1, y_max=0.1))
    with pytest.raises(ValueError, match="cannot place"):
        run_inprocess(tiny, crowded, robots=16, seed=1, algorithm="random-walk")


FIRST_AND_SECOND = """
from pathlib import Path
from sim.harness.runner import RunSpec, resolve_run, simulate
spec = RunSpec(config=Path({paper!r}), case="C1", run=0, seed=3, algorithm="bs-p", robots=4,
               noise="noisy", time_limit_s=300.0, record=False, backend="inprocess")
runs = [simulate(spec, resolve_run(spec)) for _ in range(2)]
print(runs[0].summary.trajectories == runs[1].summary.trajectories)
"""


def test_the_first_run_of_a_fresh_process_is_the_same_as_the_next() -> None:
    """threadpoolctl limits only the BLAS libraries loaded: a first run that loaded scipy's
    after the limit planned on two BLAS threads and rounded differently (by 1e-18 m)."""
    script = FIRST_AND_SECOND.format(paper=str(ROOT / "examples" / "paper.toml"))
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"
