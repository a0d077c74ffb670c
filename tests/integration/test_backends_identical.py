"""The proof of the engine: the same spec on both backends makes the same mission.

One case per algorithm, as OS processes over Zenoh and in one process: the outcome,
mission time, finder, collisions and every robot's trajectory must be identical.
"""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from sim.harness.identity import differences
from sim.harness.runner import INPROCESS, PROCESSES, RunSpec, run_mission

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "examples" / "paper.toml"

# A short case per algorithm; random-walk and pso take long to find on C1, so they run
# with a time limit that ends them first (a timeout must be identical too).
CASES = [
    pytest.param("bs-p", "C1", "noisy", 300.0, marks=pytest.mark.smoke),
    ("bayes-swarm", "C4", "clean", 300.0),
    ("pso", "C2", "noisy", 15.0),
    ("random-walk", "RW", "clean", 15.0),
]


@pytest.mark.parametrize(("algorithm", "case", "noise", "limit"), CASES)
def test_both_backends_make_the_same_mission(
    tmp_path: Path, algorithm: str, case: str, noise: str, limit: float
) -> None:
    config = tmp_path / "paper.toml"
    text = PAPER.read_text()
    assert "time_limit_s = 300.0" in text
    config.write_text(text.replace("time_limit_s = 300.0", f"time_limit_s = {limit}"))
    outcomes = {}
    for backend in (PROCESSES, INPROCESS):
        spec = RunSpec(
            config=config,
            case=case,
            run=0,
            seed=3,
            algorithm=algorithm,
            robots=4,
            noise=noise,
            time_limit_s=limit,
            record=False,
            backend=backend,
        )
        outcomes[backend] = run_mission(spec, tmp_path / backend, threading.Event())
    processes, inprocess = outcomes[PROCESSES], outcomes[INPROCESS]
    assert processes.result.tick_timeouts == 0, "a tick timeout makes no run repeatable"
    assert processes.result.outcome in ("found", "timeout"), processes.result.reason
    found = differences(processes.result, processes.summary, inprocess.result, inprocess.summary)
    assert not found, found
    assert inprocess.summary is not None and len(inprocess.summary.trajectories) == 4
