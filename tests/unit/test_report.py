"""The paper-style table: grouping, statistics, failed runs at the time limit, formatting."""

from __future__ import annotations

import math

import pytest

from sim.harness.report import HEADERS, Row, format_markdown, format_table, summarise
from sim.harness.results import RunResult

LIMIT = 300.0


def _result(
    case: str = "C1",
    *,
    success: bool = True,
    mission_time_s: float = 60.0,
    ideal_time_s: float = 8.0,
    algorithm: str = "pso",
    noise: str = "clean",
    collisions: int = 0,
) -> RunResult:
    """One run as the harness writes it: a failed run carries the time limit."""
    reported = mission_time_s if success else LIMIT
    return RunResult(
        run_id=f"{case}-{algorithm}-{noise}-r0",
        case=case,
        algorithm=algorithm,
        noise=noise,
        run=0,
        seed=0,
        robots=4,
        success=success,
        outcome="found" if success else "timeout",
        mission_time_s=reported,
        ideal_time_s=ideal_time_s,
        time_ratio=reported / ideal_time_s if ideal_time_s > 0 else None,
        collisions=collisions,
    )


def test_one_group_statistics() -> None:
    results = [
        _result(mission_time_s=40.0, collisions=1),
        _result(mission_time_s=100.0),
        _result(success=False, mission_time_s=12.0, collisions=2),
        _result(mission_time_s=60.0),
    ]
    (row,) = summarise(results)
    assert (row.case, row.algorithm, row.noise) == ("C1", "pso", "clean")
    assert row.runs == 4
    assert row.successes == 3
    assert row.min_s == 40.0
    assert row.median_s == 80.0  # median of 40, 60, 100, 300
    assert row.max_s == LIMIT  # the failed run counts at the limit, not at 12 s
    assert row.ideal_s == 8.0
    assert row.median_ratio == pytest.approx(10.0)
    assert row.max_ratio == pytest.approx(LIMIT / 8.0)
    assert row.collisions == 3


def test_all_failed_runs_sit_at_the_limit() -> None:
    (row,) = summarise([_result(success=False), _result(success=False)])
    assert row.successes == 0
    assert row.min_s == row.median_s == row.max_s == LIMIT


def test_groups_by_case_algorithm_and_noise_in_first_seen_order() -> None:
    results = [
        _result("C2", mission_time_s=10.0),
        _result("C1", mission_time_s=20.0),
        _result("C2", mission_time_s=30.0),
        _result("C1", mission_time_s=40.0, noise="noisy"),
        _result("C1", mission_time_s=50.0, algorithm="random-walk"),
    ]
    rows = summarise(results)
    assert [(r.case, r.algorithm, r.noise, r.runs) for r in rows] == [
        ("C2", "pso", "clean", 2),
        ("C1", "pso", "clean", 1),
        ("C1", "pso", "noisy", 1),
        ("C1", "random-walk", "clean", 1),
    ]
    assert (rows[0].min_s, rows[0].median_s, rows[0].max_s) == (10.0, 20.0, 30.0)


def test_missing_ratios_and_ideals_are_left_out() -> None:
    nan_ideal = _result(mission_time_s=30.0)
    nan_ideal.ideal_time_s = math.nan
    nan_ideal.time_ratio = None
    (row,) = summarise([nan_ideal, _result(mission_time_s=50.0, ideal_time_s=10.0)])
    assert row.ideal_s == 10.0
    assert row.median_ratio == pytest.approx(5.0)
    (only_nan,) = summarise([nan_ideal])
    assert math.isnan(only_nan.ideal_s)
    assert only_nan.median_ratio is None and only_nan.max_ratio is None


def test_no_results_no_rows() -> None:
    assert summarise([]) == []


def _rows() -> list[Row]:
    return summarise(
        [
            _result("C1", mission_time_s=40.0),
            _result("C1", success=False),
            _result("C1", mission_time_s=60.0),
            _result("RW", algorithm="random-walk", mission_time_s=123.45, collisions=4),
        ]
    )


def test_format_table_lines_and_columns() -> None:
    text = format_table(_rows())
    lines = text.splitlines()
    assert len(lines) == 2 + 2  # header, rule, one line per row
    assert lines[0].split() == [w for h in HEADERS for w in h.split()]
    assert set(lines[1].replace(" ", "")) == {"-"}
    c1 = lines[2].split()
    assert c1[:4] == ["C1", "pso", "clean", "2/3"]
    assert c1[4:7] == ["40.0", "60.0", "300.0"]
    assert c1[7] == "8.0"
    assert c1[8:10] == ["7.50", "37.50"]
    assert c1[10] == "0"
    rw = lines[3].split()
    assert rw[:7] == ["RW", "random-walk", "clean", "1/1", "123.5", "123.5", "123.5"]
    assert rw[-1] == "4"


def test_format_table_columns_are_aligned() -> None:
    lines = format_table(_rows()).splitlines()
    # Every column starts where its rule segment starts.
    rule = lines[1]
    starts = [i for i, ch in enumerate(rule) if ch == "-" and (i == 0 or rule[i - 1] == " ")]
    assert len(starts) == len(HEADERS)
    for line in (lines[0], *lines[2:]):
        for start in starts:
            assert line[start] != " ", (line, start)
            assert start == 0 or line[start - 1] == " "


def test_format_table_shows_a_dash_for_no_ratio() -> None:
    result = _result(ideal_time_s=0.0)
    result.time_ratio = None
    line = format_table(summarise([result])).splitlines()[2].split()
    assert line[8:10] == ["-", "-"]


def test_format_table_without_rows_is_the_header() -> None:
    lines = format_table([]).splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("case")


def test_format_markdown() -> None:
    lines = format_markdown(_rows()).splitlines()
    assert lines[0] == "| " + " | ".join(HEADERS) + " |"
    assert lines[1] == "|" + "---|" * len(HEADERS)
    assert len(lines) == 4
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[:7] == ["C1", "pso", "clean", "2/3", "40.0", "60.0", "300.0"]
