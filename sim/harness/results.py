"""A run's results row, typed, and the ``results.json`` file that holds a study's rows.

Every backend makes the same row (``runner.build_result``); the tables, box plots, the
resume check and the backend comparison read its fields, not keys of a dict. The file
stays plain JSON, one object per row, so any tool reads it; rows written by older
versions load with the fields they lack at their defaults.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import msgspec

from sim.harness.outdir import write_text
from swarm_agent.errors import ConfigError

RESULTS = "results.json"


class RunResult(msgspec.Struct, kw_only=True):
    """One run: what it was (``spec``, ``fingerprint``), what happened, where its files are."""

    run_id: str
    case: str
    algorithm: str
    noise: str
    run: int
    seed: int
    robots: int
    success: bool
    outcome: str  # found, timeout or aborted
    reason: str = ""
    found_by: int | None = None
    mission_time_s: float  # the time limit unless found
    ideal_time_s: float = math.nan
    time_ratio: float | None = None
    collisions: int = 0
    wall_time_s: float = 0.0
    sim_wall_time_s: float = 0.0
    startup_s: float | None = None  # spawning the first process to the mission running
    tick_timeouts: int = 0
    decisions: int = 0
    samples: int = 0
    dropped_messages: dict[str, int] = {}
    exit_codes: dict[str, int | None] = {}
    namespace: str = ""
    dir: str | None = None
    recording: str | None = None
    plot: str | None = None
    faults: list[dict[str, Any]] = []
    ended_wall: float = 0.0
    spec: dict[str, Any] = {}  # runner.RunSpec.to_dict(): everything to run it again
    fingerprint: dict[str, str] | None = None  # resume.Fingerprints.of

    @property
    def aborted(self) -> bool:
        return self.outcome == "aborted"


def read_results(out: Path) -> list[RunResult]:
    """The rows of ``out/results.json`` (none if there is no such file)."""
    path = out / RESULTS
    if not path.exists():
        return []
    try:
        rows = json.loads(path.read_text())
    except ValueError as error:
        raise ConfigError("--out", f"{path} is not a results file: {error}") from None
    if not isinstance(rows, list):
        raise ConfigError("--out", f"{path} is not a results file (not a list)")
    try:
        return [msgspec.convert(row, RunResult) for row in rows]
    except msgspec.ValidationError as error:
        raise ConfigError("--out", f"{path} is not a results file: {error}") from None


def write_results(out: Path, results: list[RunResult]) -> None:
    """Atomically: an interruption or a full disk never leaves half a file."""
    rows = [msgspec.to_builtins(result) for result in results]
    write_text(out / RESULTS, json.dumps(rows, indent=2) + "\n")
