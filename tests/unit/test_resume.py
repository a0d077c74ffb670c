"""Resume keeps a row only if the plan would make it again; else one line says what changed."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
from helpers import write_mission

from sim.harness.results import RunResult
from sim.harness.resume import Fingerprints, ResumeError, resume
from sim.harness.runner import RunSpec


def _specs(config: Path, *, seed: int = 1, runs: int = 2, **changes: Any) -> list[RunSpec]:
    base = RunSpec(config=config, case="A", run=0, seed=seed, algorithm="bs-p", robots=4,
                   noise="noisy", time_limit_s=30.0)  # fmt: skip
    return [dataclasses.replace(base, run=i, seed=seed + i, **changes) for i in range(runs)]


def _rows(specs: list[RunSpec]) -> list[RunResult]:
    """Rows as ``execute`` records them: the spec and its fingerprint."""
    prints = Fingerprints()
    return [_row(s, fingerprint=prints.of(s)) for s in specs]


def _row(spec: RunSpec, **fields: Any) -> RunResult:
    return RunResult(run_id=spec.run_id, case=spec.case, algorithm=spec.algorithm,
                     noise=spec.noise, run=spec.run, seed=spec.seed, robots=spec.robots,
                     success=True, outcome="found", mission_time_s=10.0, spec=spec.to_dict(),
                     **fields)  # fmt: skip


def _refusal(specs: list[RunSpec], rows: list[RunResult], tmp_path: Path) -> str:
    with pytest.raises(ResumeError) as info:
        resume(specs, rows, Fingerprints(), where=tmp_path / "results.json")
    assert "\n" not in str(info.value)
    return str(info.value)


@pytest.fixture
def config(tmp_path: Path) -> Path:
    return write_mission(tmp_path / "m.toml", cases=(("A", (0.0, 0.0), (0.85, 0.85)),
                                                     ("B", (0.0, 0.0), (-0.85, 0.85))))  # fmt: skip


def test_the_same_plan_skips_every_finished_row(config: Path, tmp_path: Path) -> None:
    specs = _specs(config, runs=3)
    rows = _rows(specs[:2])
    plan = resume(specs, rows, Fingerprints(), where=tmp_path)
    assert plan.kept == rows
    assert [s.run_id for s in plan.todo] == [specs[2].run_id]
    assert plan.dropped == 0


def test_a_changed_seed_or_time_limit_is_refused_naming_it(config: Path, tmp_path: Path) -> None:
    rows = _rows(_specs(config))
    assert "seed 1 -> 5" in _refusal(_specs(config, seed=5), rows, tmp_path)
    message = _refusal(_specs(config, time_limit_s=60.0), rows, tmp_path)
    assert "2 of the 2 runs" in message and "time_limit_s 30.0 -> 60.0" in message
    assert "--force" in message


def test_a_changed_mission_file_is_refused(config: Path, tmp_path: Path) -> None:
    rows = _rows(_specs(config))
    config.write_text(config.read_text() + "\n[source]\np0_pa = 0.006\n")
    assert "the mission file's settings" in _refusal(_specs(config), rows, tmp_path)


def test_comments_other_cases_and_the_campaign_table_do_not_count(
    config: Path, tmp_path: Path
) -> None:
    rows = _rows(_specs(config))
    text = config.read_text().replace("[-0.85, 0.85]", "[-0.5, 0.5]")  # case B's source
    config.write_text("# a comment\n" + text + '\n[campaign]\nalgorithms = ["pso"]\n')
    assert resume(_specs(config), rows, Fingerprints(), where=tmp_path).kept == rows


def test_rows_of_other_code_or_of_no_plan_are_refused(config: Path, tmp_path: Path) -> None:
    specs = _specs(config)
    rows = _rows(specs)
    assert rows[1].fingerprint is not None
    rows[1].fingerprint["code"] = "0123456789abcdef"
    assert "swarm-search's code" in _refusal(specs, rows, tmp_path)
    assert "not in this plan" in _refusal(specs[:1], _rows(specs), tmp_path)
    legacy = [_row(specs[0])]  # no fingerprint
    assert "made before runs kept a fingerprint" in _refusal(specs, legacy, tmp_path)
    unreadable = [_row(specs[0], fingerprint={"mission": "", "code": "", "version": ""})]
    unreadable[0].spec = {"case": "A"}
    assert "its spec cannot be read" in _refusal(specs, unreadable, tmp_path)


def test_force_runs_again_what_differs_but_never_drops_rows_it_cannot_make(
    config: Path, tmp_path: Path
) -> None:
    old = _rows(_specs(config, runs=2))
    specs = _specs(config, runs=2)
    specs[1] = dataclasses.replace(specs[1], seed=99)
    plan = resume(specs, old, Fingerprints(), where=tmp_path, force=True)
    assert plan.kept == old[:1]
    assert plan.todo == [specs[1]]
    assert plan.dropped == 1
    more = _rows(_specs(config, runs=3))  # run 2 is not in a 2-run plan: nothing re-makes it
    with pytest.raises(ResumeError, match=r"not in this plan.*--force does not drop"):
        resume(_specs(config, runs=2), more, Fingerprints(), where=tmp_path, force=True)


def test_other_algorithms_tables_their_order_and_the_checkouts_place_do_not_count(
    tmp_path: Path,
) -> None:
    (tmp_path / "field.csv").write_text("x,y,spl\n0,0,60\n1,1,61\n0,1,60.5\n")
    body = '[source]\nkind = "measured"\nmeasured_csv = "field.csv"\n'
    tables = "[algorithms.pso]\ninertia = 0.5\n[algorithms.bs-p]\nfit_points = 80\n"
    first = write_mission(tmp_path / "m.toml", extra=body + tables)
    rows = _rows(_specs(first))
    # Elsewhere (another checkout), other algorithms' tables changed and reordered.
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    (moved / "field.csv").write_text((tmp_path / "field.csv").read_text())
    swapped = "[algorithms.bs-p]\nfit_points = 80\n[algorithms.pso]\ninertia = 0.9\n"
    second = write_mission(moved / "m.toml", extra=body + swapped)
    prints = Fingerprints()
    assert [prints.of(s) for s in _specs(second)] == [r.fingerprint for r in rows]
    (moved / "field.csv").write_text("x,y,spl\n0,0,70\n1,1,61\n0,1,60.5\n")
    assert Fingerprints().of(_specs(second)[0]) != rows[0].fingerprint  # its content counts
