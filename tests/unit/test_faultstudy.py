"""The fault study's measures, from results rows and agent stats written as the harness does."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sim.harness.faultstudy import SCENARIOS, forget_delays, format_rows, scenario_row
from sim.harness.results import RunResult
from swarm_agent.faults import parse_fault


def _row(
    tmp_path: Path,
    name: str,
    *,
    success: bool,
    faults: list[dict[str, Any]],
    forgotten: dict[int, list[list[Any]]] | None = None,
    **extra: Any,
) -> RunResult:
    run_dir = tmp_path / name
    run_dir.mkdir()
    for robot, events in (forgotten or {}).items():
        (run_dir / f"agent-{robot}.json").write_text(json.dumps({"peers_forgotten": events}))
    return RunResult(
        run_id=name, case="C1", algorithm="bs-p", noise="clean", run=0, seed=0, robots=4,
        success=success, outcome="found" if success else "aborted",
        mission_time_s=9.0 if success else 300.0, dir=str(run_dir), faults=faults,
        wall_time_s=10.0, **extra,
    )  # fmt: skip


def _applied(fault: str, at_s: float | None, t: float | None, wall: float | None) -> dict[str, Any]:
    return {"fault": fault, "at_s": at_s, "applied_t": t, "applied_wall": wall, "note": ""}


def test_every_scenario_is_valid_fault_syntax_and_named_once() -> None:
    names = [name for name, *_ in SCENARIOS]
    assert len(names) == len(set(names))
    for _name, faults, clock, _long in SCENARIOS:
        assert clock in (None, "realtime")
        for fault in faults:
            parse_fault(fault)


def test_forget_delays_are_measured_from_the_kill_per_peer(tmp_path: Path) -> None:
    kill = _applied("kill:3@5", 5.0, 5.04, 100.0)
    row = _row(tmp_path, "r0", success=True, faults=[kill], forgotten={
        0: [[3, 5.10, "left"], [3, 7.0, "silent"]],  # the first counts
        1: [[2, 6.0, "left"]],  # another robot: not counted
        2: [[3, 5.54, "silent"]],
    })  # fmt: skip
    delays = forget_delays(row)
    assert [round(d, 2) for d in delays] == [0.06, 0.50]


def test_a_scenario_row_counts_successes_applied_faults_and_the_end_after_a_dead_sim(
    tmp_path: Path,
) -> None:
    rows = [
        _row(tmp_path, "a", success=False, faults=[_applied("kill:sim@5", 5.0, 5.02, 100.0)],
             ended_wall=102.5),
        _row(tmp_path, "b", success=False, faults=[_applied("kill:sim@5", 5.0, 5.03, 200.0)],
             ended_wall=201.0),
        _row(tmp_path, "c", success=True, faults=[_applied("kill:sim@5", 5.0, None, None)]),
    ]  # fmt: skip
    row = scenario_row("kill:sim@5", "C1", rows)
    assert (row["successes"], row["runs"]) == (1, 3)
    assert (row["applied"], row["process_faults"]) == (2, 3)
    assert row["max_end_after_fault_s"] == 2.5
    assert row["outcomes"] == ["aborted", "found"]
    table = format_rows([row])
    assert "| kill:sim@5 | C1 | 2/3 | 1/3 | aborted, found | 9.00 |" in table
    assert "| 2.50 |" in table


def test_network_faults_count_as_applied_throughout(tmp_path: Path) -> None:
    drop = _applied("drop:obs=0.2", None, None, None)
    row = scenario_row("drop", "C1", [_row(tmp_path, "a", success=True, faults=[drop])])
    assert row["process_faults"] == 0
    assert "| drop | C1 | all | 1/1 |" in format_rows([row])
