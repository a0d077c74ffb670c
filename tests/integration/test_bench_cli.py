"""``swarm-bench`` as a user meets it: help, one-line errors, and a tiny real run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import run_script, script

from sim.bench.worker import BenchError, measure_in_subprocess

ROW_TYPES = {"planner": str, "n": int, "p50_ms": float, "peak_rss_mb": float, "p95_ms": float}


@pytest.mark.parametrize("argv", [["--help"], ["decision", "--help"]], ids=["bench", "decision"])
def test_help_exits_0_and_prints_usage(argv: list[str]) -> None:
    result = run_script([script("swarm-bench"), *argv], timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage: swarm-bench")


def test_decision_help_lists_its_options() -> None:
    result = run_script([script("swarm-bench"), "decision", "--help"], timeout=60)
    for option in ("--n", "--planners", "--naive-max-n", "--decisions", "--seed", "--out"):
        assert option in result.stdout


def test_a_tiny_decision_run_writes_one_row_per_planner_and_n(tmp_path: Path) -> None:
    out = tmp_path / "results" / "decision.json"
    argv = [
        script("swarm-bench"), "decision", "--n", "60,120", "--planners", "random-walk,pso",
        "--decisions", "3", "--out", str(out),
    ]  # fmt: skip
    result = run_script(argv, timeout=120)
    assert result.returncode == 0, result.stderr
    rows = json.loads(out.read_text())
    assert isinstance(rows, list)
    for row in rows:
        assert set(row) == set(ROW_TYPES)
        for key, kind in ROW_TYPES.items():
            assert type(row[key]) is kind, (key, row[key])
        assert 0.0 < row["p50_ms"] <= row["p95_ms"]
        assert row["peak_rss_mb"] > 0.0
    pairs = [(row["planner"], row["n"]) for row in rows]
    assert sorted(pairs) == sorted((p, n) for p in ("random-walk", "pso") for n in (60, 120))
    progress = [line for line in result.stderr.splitlines() if line.startswith("[")]
    assert len(progress) == 4
    table = result.stdout.splitlines()
    assert table[0].split()[:2] == ["planner", "n"]
    assert sum(line.split()[0] in ("random-walk", "pso") for line in table if line) == 4
    assert str(out) in result.stdout


def test_unknown_planner_fails_in_one_line_listing_the_registered_ones(tmp_path: Path) -> None:
    out = tmp_path / "decision.json"
    argv = [script("swarm-bench"), "decision", "--planners", "no-such-planner", "--out", str(out)]
    result = run_script(argv, timeout=60)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "unknown algorithm 'no-such-planner'" in lines[0]
    assert "pso" in lines[0] and "random-walk" in lines[0]
    assert not out.exists()


def test_a_failed_measurement_is_one_line_naming_it() -> None:
    with pytest.raises(BenchError, match=r"^pso at n = 10 failed \(exit 2\): error: n = 10 is too"):
        measure_in_subprocess("pso", 10, decisions=20, seed=1)
