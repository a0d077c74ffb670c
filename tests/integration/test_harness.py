"""``swarm-mission run`` end to end: every case and run as real processes, then the reports."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from helpers import (
    Processes,
    agents_by_id,
    cleanup_namespace,
    processes_with,
    read_json,
    wait_for,
    write_mission,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RESULT_KEYS = {
    "case", "algorithm", "run", "seed", "robots", "success", "mission_time_s", "ideal_time_s",
    "collisions", "wall_time_s",
}  # fmt: skip


def _harness(config: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "sim.harness.cli", "run", str(config), "--out", str(out), *extra]


def test_two_cases_two_runs(tmp_path: Path) -> None:
    limit = 20.0
    config = write_mission(
        tmp_path / "mission.toml",
        robots=2,
        time_limit_s=limit,
        seed=5,
        cases=(("A", (0.0, 0.0), (0.85, 0.85)), ("B", (0.5, -0.5), (-0.6, 0.6))),
    )
    out = tmp_path / "out"
    with Processes(tmp_path / "logs") as procs:
        harness = procs.spawn(
            "swarm-mission", _harness(config, out, "--runs", "2", "--algorithm", "random-walk")
        )
        code = harness.wait(timeout=240.0)
        stdout = harness.log()
    assert code == 0, harness.describe(60)

    results = read_json(out / "results.json")
    assert isinstance(results, list) and len(results) == 4
    assert [(r["case"], r["run"]) for r in results] == [("A", 0), ("A", 1), ("B", 0), ("B", 1)]
    for result in results:
        missing = RESULT_KEYS - set(result)
        assert not missing, f"result lacks {missing}"
        assert result["algorithm"] == "random-walk"
        assert result["robots"] == 2
        assert result["seed"] == 5 + result["run"]
        assert isinstance(result["success"], bool)
        summary = read_json(Path(result["dir"]) / "sim.json")
        assert result["success"] == (summary["phase"] == "found")
        if result["success"]:
            assert result["mission_time_s"] == summary["mission_time_s"] <= limit
        else:
            assert summary["phase"] == "timeout", summary.get("reason")
            assert result["mission_time_s"] == limit
        assert math.isfinite(result["ideal_time_s"]) and result["ideal_time_s"] > 0
        assert result["ideal_time_s"] == summary["ideal_time_s"]
        assert isinstance(result["collisions"], int) and result["collisions"] >= 0
        assert result["wall_time_s"] > 0
        png = Path(result["dir"]) / "trajectories.png"
        assert png.read_bytes()[:8] == PNG_MAGIC
        assert png.stat().st_size > 1000
    # Each run has its own directory and namespace, and nothing of any run is left.
    assert len({r["dir"] for r in results}) == 4
    assert len({r["namespace"] for r in results}) == 4
    for result in results:
        assert processes_with(result["namespace"]) == {}
    # Ideal times differ by case, not by run.
    ideal = {r["case"]: r["ideal_time_s"] for r in results}
    assert ideal["A"] != ideal["B"]

    markdown = (out / "results.md").read_text()
    table_lines = [line for line in markdown.splitlines() if line.startswith("|")]
    assert len(table_lines) == 2 + 2
    assert table_lines[0].startswith("| case | algorithm")
    for case in ("A", "B"):
        successes = sum(r["success"] for r in results if r["case"] == case)
        row = next(line for line in table_lines if line.startswith(f"| {case} |"))
        assert f"| {successes}/2 |" in row
    lines = stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.split()[:2] == ["case", "algorithm"])
    printed = [line.split() for line in lines[header + 2 : header + 4]]
    assert [row[0] for row in printed] == ["A", "B"]
    assert all(row[1] == "random-walk" for row in printed)
    assert str(out / "results.json") in stdout


def test_sixteen_robots(tmp_path: Path, namespace: str) -> None:
    robots = 16
    config = write_mission(tmp_path / "mission.toml", robots=4, time_limit_s=20.0, seed=2)
    out = tmp_path / "out"
    started = time.monotonic()
    with cleanup_namespace(namespace), Processes(tmp_path / "logs") as procs:
        harness = procs.spawn(
            "swarm-mission",
            _harness(config, out, "--robots", str(robots), "--namespace", namespace,
                     "--algorithm", "random-walk"),
        )  # fmt: skip

        def all_agents() -> dict[int, int] | None:
            agents = agents_by_id(processes_with(namespace))
            return agents if len(agents) == robots else None

        seen = wait_for(all_agents, timeout=120.0, interval=0.2)
        assert seen, f"never saw {robots} agents\n{procs.describe()}"
        assert sorted(seen) == list(range(robots))
        assert len(set(seen.values())) == robots
        code = harness.wait(timeout=300.0)
        assert processes_with(namespace) == {}
    wall = time.monotonic() - started
    print(f"16-robot mission: {wall:.1f} s wall")
    assert code == 0, harness.describe(60)
    (result,) = read_json(out / "results.json")
    assert result["robots"] == robots
    assert result["outcome"] in ("found", "timeout"), result["reason"]
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    assert len(result["exit_codes"]) == 1 + 1 + robots  # sim, recorder, agents
    summary = read_json(Path(result["dir"]) / "sim.json")
    assert summary["robots"] == robots
    assert len(summary["trajectories"]) == robots
    for robot in range(robots):
        stats = read_json(Path(result["dir"]) / f"agent-{robot}.json")
        assert stats["robot"] == robot
        assert stats["decisions"] >= 1


def test_a_stale_summary_is_never_read_as_this_runs_outcome(tmp_path: Path) -> None:
    """An --out reused (as make demo does) keeps an old sim.json; a simulator that fails at
    once (here: a measured field it cannot read, which only the simulator reads) must give
    an aborted run with its error, never the old outcome."""
    (tmp_path / "field.csv").write_text("x,y,spl\n0,0,loud\n")
    config = write_mission(
        tmp_path / "mission.toml",
        robots=2,
        cases=(("A", (0.0, 0.0), (0.85, 0.85)),),
        extra='[source]\nkind = "measured"\nmeasured_csv = "field.csv"\n',
    )
    out = tmp_path / "out"
    run_dir = out / "runs" / "A-random-walk-clean-r0"
    run_dir.mkdir(parents=True)
    stale = {"phase": "found", "who": 0, "mission_time_s": 10.2, "ideal_time_s": 7.5}
    (run_dir / "sim.json").write_text(json.dumps(stale))
    with Processes(tmp_path / "logs") as procs:
        harness = procs.spawn("swarm-mission", _harness(config, out, "--no-record"))
        code = harness.wait(timeout=120.0)
    assert code == 1, harness.describe(40)
    [result] = read_json(out / "results.json")
    assert result["outcome"] == "aborted"
    assert not result["success"]
    assert result["reason"].startswith("swarm-sim failed: source.measured_csv: ")
    assert "not a number in '0,0,loud'" in result["reason"]
    assert not (run_dir / "sim.json").exists()
