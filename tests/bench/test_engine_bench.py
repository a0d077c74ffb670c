"""The two transports side by side, in one run on one machine (``make bench``).

Writes ``bench-results/engine.json``:

* lockstep throughput on ``tests/bench/lockstep.toml`` (4 robots, 300 s, random walk), both
  backends pinned to one core; target: in-process at least 5x the processes;
* the process backend's start-up, from spawning the first process to ``running``, for 4
  agents (median of 3 runs of the demo mission);
* the whole paper campaign (200 runs) with ``--backend inprocess --jobs 2``; target 4 min;
* 16 robots in a 10 m x 10 m arena for 1500 s in-process; target 3 min, no tick skipped.
  With random-walk, so that this measures the engine: with bs-p the planner's GP refits
  dominate (docs/architecture.md, "Speed").

Each case runs as its own ``swarm-mission`` command, as a user would run it.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "bench-results"
LOCKSTEP = ROOT / "tests" / "bench" / "lockstep.toml"
DEMO = ROOT / "examples" / "demo.toml"
PAPER = ROOT / "examples" / "paper.toml"
REPORT = RESULTS / "engine.json"


def _mission(*args: str, cwd: Path = ROOT, pin: bool = False) -> float:
    """Run ``swarm-mission ARGS``; returns its wall time. ``pin``: on core 0 only."""
    command = [sys.executable, "-m", "sim.harness.cli", *args]
    if pin and shutil.which("taskset"):
        command = ["taskset", "-c", "0", *command]
    started = time.monotonic()
    done = subprocess.run(
        command, cwd=cwd, capture_output=True, text=True, timeout=1800, check=False
    )
    wall = time.monotonic() - started
    assert done.returncode == 0, done.stderr[-3000:]
    return wall


def _rows(out: Path) -> list[dict[str, Any]]:
    return list(json.loads((out / "results.json").read_text()))


def _summary(row: dict[str, Any]) -> dict[str, Any]:
    return dict(json.loads((Path(row["dir"]) / "sim.json").read_text()))


def _record(name: str, entry: dict[str, Any]) -> None:
    RESULTS.mkdir(exist_ok=True)
    report = json.loads(REPORT.read_text()) if REPORT.exists() else {}
    report[name] = {**entry, "cores": os.cpu_count(), "when": time.strftime("%Y-%m-%d %H:%M")}
    REPORT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"\n{name}: {json.dumps(entry)}")


@pytest.mark.bench
def test_lockstep_throughput_of_both_backends_on_one_core(tmp_path: Path) -> None:
    speeds = {}
    for backend in ("processes", "inprocess"):
        out = tmp_path / backend
        wall = _mission(
            "run", str(LOCKSTEP), "--backend", backend, "--no-record", "--out", str(out), pin=True
        )
        [row] = _rows(out)
        summary = _summary(row)
        assert summary["mission_time_s"] >= 299.0, "the benchmark mission ended early"
        speeds[backend] = {
            "sim_seconds_per_wall_second": summary["mission_time_s"] / summary["sim_wall_time_s"],
            "ticks_per_wall_second": summary["ticks"] / summary["sim_wall_time_s"],
            "tick_timeouts": summary["tick_timeouts"],
            "command_wall_s": wall,
        }
    ratio = (
        speeds["inprocess"]["sim_seconds_per_wall_second"]
        / speeds["processes"]["sim_seconds_per_wall_second"]
    )
    _record("lockstep_one_core", {**speeds, "inprocess_over_processes": ratio, "target": 5.0})
    assert ratio >= 5.0


@pytest.mark.bench
def test_start_up_of_the_process_backend(tmp_path: Path) -> None:
    startups, walls = [], []
    for index in range(3):
        out = tmp_path / f"run-{index}"
        _mission("run", str(DEMO), "--no-record", "--out", str(out))
        [row] = _rows(out)
        startups.append(row["startup_s"])
        walls.append(row["wall_time_s"] - row["sim_wall_time_s"])
    _record(
        "process_start_up",
        {
            "robots": 4,
            "spawn_to_running_s": startups,
            "median_spawn_to_running_s": statistics.median(startups),
            "run_wall_minus_mission_wall_s": walls,
        },
    )


@pytest.mark.bench
def test_the_paper_campaign_in_process_on_two_jobs(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    wall = _mission(
        "campaign", str(PAPER), "--backend", "inprocess", "--jobs", "2", "--out", str(out)
    )
    rows = _rows(out)
    found = sum(bool(r["success"]) for r in rows)
    _record(
        "paper_campaign_inprocess_jobs2",
        {"runs": len(rows), "found": found, "wall_s": wall, "target_s": 240.0},
    )
    assert len(rows) == 200
    assert wall < 240.0


@pytest.mark.bench
def test_sixteen_robots_in_a_ten_metre_arena_for_1500_s(tmp_path: Path) -> None:
    config = tmp_path / "big.toml"
    config.write_text(
        '[mission]\nname = "big"\nrobots = 16\ntime_limit_s = 1500.0\n'
        'success_radius_m = 0.001\nalgorithm = "random-walk"\nseed = 1\n\n'
        "[arena]\nx_min = -5.0\nx_max = 5.0\ny_min = -5.0\ny_max = 5.0\n\n"
        '[source]\nnoise = "noisy"\n\n[sim]\nclock = "lockstep"\n\n'
        '[[cases]]\nname = "far"\nstart = [-4.0, -4.0]\nsource = [4.0, 4.0]\n'
    )
    out = tmp_path / "big"
    wall = _mission("run", str(config), "--backend", "inprocess", "--out", str(out))
    [row] = _rows(out)
    summary = _summary(row)
    # Every step of the world is a tick (the judge ends at the first t >= 1500 s, which
    # float steps of 0.02 s reach at step 75,000 or 75,001).
    expected_ticks = round(summary["mission_time_s"] * 50.0)
    _record(
        "sixteen_robots_10m_1500s_inprocess",
        {
            "wall_s": wall,
            "outcome": row["outcome"],
            "ticks": summary["ticks"],
            "expected_ticks": expected_ticks,
            "decisions": row["decisions"],
            "target_s": 180.0,
        },
    )
    assert summary["ticks"] == expected_ticks
    assert wall < 180.0
