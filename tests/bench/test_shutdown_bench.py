"""Shutdown under load, five times (issue 14, item 8): ``make bench`` runs it.

Each run SIGINTs a 4-robot mission (``shutdown.toml``: bs-r, lockstep, unable to end
early) 3 s after it starts running, while four CPU-bound processes load the machine, and
times every agent from the SIGINT to its exit (``shutdown_under_load.py``). Writes
``bench-results/shutdown-under-load.json``. Target: every agent of every run leaves by
itself within the harness's grace (3 s), 5 of 5.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from shutdown_under_load import GRACE_S, measure, report

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "bench-results"
RUNS = 5


@pytest.mark.bench
def test_shutdown_under_load(tmp_path: Path) -> None:
    records = measure(tmp_path, runs=RUNS)
    summary = report(records)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "shutdown-under-load.json").write_text(json.dumps(summary, indent=2) + "\n")
    slowest = summary["max_agent_exit_s"]
    shown = f"{slowest:.2f}" if isinstance(slowest, float) else "-"
    print(
        f"\nshutdown under load: {summary['runs_all_by_themselves']} of {RUNS} runs with every "
        f"agent gone by itself, slowest agent {shown} s after the SIGINT (grace {GRACE_S} s)"
        f" -> {RESULTS / 'shutdown-under-load.json'}"
    )
    assert summary["runs_all_by_themselves"] == RUNS, summary
    assert isinstance(slowest, float) and slowest < GRACE_S, summary
