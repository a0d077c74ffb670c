"""The swarm's observation history: which sequence numbers are in (SeqWindow), every batch
held (ObsArchive), an agent's own recent plans (PlanHistory) and history query ranges."""

from __future__ import annotations

import itertools
import math
from typing import Any

import pytest

from swarm_agent.history import (
    ObsArchive,
    PlanHistory,
    SeqWindow,
    parse_range,
    range_parameters,
)
from swarm_agent.protocol import ObsBatch, Plan


def _obs(robot: int, seq: int, n: int = 3) -> ObsBatch:
    return ObsBatch(
        robot=robot,
        seq=seq,
        stamp=float(seq),
        t=[seq + 0.1 * i for i in range(n)],
        x=[0.1 * i for i in range(n)],
        y=[0.0] * n,
        spl=[60.0 + i for i in range(n)],
    )


def _plan(seq: int, robot: int = 0) -> Plan:
    return Plan(
        robot=robot,
        seq=seq,
        t=float(seq),
        x=0.0,
        y=0.0,
        yaw=math.pi,
        waypoint=(0.5, 0.5),
        activity="driving",
        algorithm="pso",
    )


def _window(*seqs: int) -> SeqWindow:
    window = SeqWindow()
    for seq in seqs:
        assert window.add(seq), seq
    return window


# -- SeqWindow ----------------------------------------------------------------------------------


def test_an_empty_window_holds_nothing_and_misses_everything() -> None:
    window = SeqWindow()
    assert window.highest == -1
    assert 0 not in window
    assert window.missing(0) == []
    assert window.missing(3) == [(0, 3)]
    assert window.count_missing(3) == 3
    assert window.count_missing(0) == 0


def test_in_order_seqs_are_contiguous_and_repeats_are_duplicates() -> None:
    window = _window(0, 1, 2)
    assert window.contiguous == 3
    assert window.highest == 2
    assert all(seq in window for seq in (0, 1, 2))
    assert 3 not in window
    assert not window.add(1)
    assert not window.add(2)
    assert window.missing(3) == []
    assert window.missing(5) == [(3, 5)]


def test_a_negative_seq_is_refused() -> None:
    window = SeqWindow()
    assert not window.add(-1)
    assert window.highest == -1
    assert window.missing(1) == [(0, 1)]


def test_seqs_beyond_a_gap_are_in_and_the_gaps_are_missing() -> None:
    window = _window(0, 1, 4, 5, 8)
    assert window.contiguous == 2
    assert window.highest == 8
    assert [seq for seq in range(10) if seq in window] == [0, 1, 4, 5, 8]
    assert not window.add(5), "a duplicate beyond the gap"
    assert window.missing(10) == [(2, 4), (6, 8), (9, 10)]
    # ``end`` cuts the ranges: only seqs below it count.
    assert window.missing(7) == [(2, 4), (6, 7)]
    assert window.missing(3) == [(2, 3)]
    assert window.missing(2) == []
    assert window.count_missing(10) == 2 + 2 + 1


def test_a_late_fill_merges_the_contiguous_run() -> None:
    window = _window(0, 3, 4, 6)
    assert window.contiguous == 1
    assert window.add(2)
    assert window.contiguous == 1, "1 is still missing"
    assert window.add(1)
    assert window.contiguous == 5, "1 joins 0 with 2, 3 and 4"
    assert window.highest == 6
    assert window.missing(7) == [(5, 6)]
    assert window.add(5)
    assert window.contiguous == 7
    assert window.missing(7) == []


def test_any_arrival_order_ends_contiguous() -> None:
    for order in itertools.permutations(range(5)):
        window = SeqWindow()
        for i, seq in enumerate(order):
            assert window.add(seq), order
            got = set(order[: i + 1])
            assert window.highest == max(got), order
            assert [s for s in range(6) if s in window] == sorted(got), order
            missing = [s for first, stop in window.missing(5) for s in range(first, stop)]
            assert missing == sorted(set(range(5)) - got), order
            assert window.count_missing(5) == 5 - len(got), order
        assert window.contiguous == 5, order


def test_count_missing_does_not_count_held_seqs() -> None:
    window = _window(0, 4)
    held: dict[int, object] = {1: "b1", 3: "b3", 9: "beyond end"}
    assert window.count_missing(6) == 4  # 1, 2, 3, 5
    assert window.count_missing(6, held) == 2  # 2, 5
    assert window.count_missing(6, {}) == 4
    assert window.count_missing(1, held) == 0, "nothing below the contiguous run is missing"
    full: dict[int, object] = dict.fromkeys(range(1, 6))
    assert window.count_missing(6, full) == 0


# -- ObsArchive ---------------------------------------------------------------------------------


def test_the_archive_keeps_each_batch_once_and_counts_its_samples() -> None:
    archive = ObsArchive()
    assert archive.add(_obs(1, 0, n=3))
    assert archive.add(_obs(1, 1, n=2))
    assert archive.add(_obs(2, 0, n=4))
    assert archive.samples == 9
    assert not archive.add(_obs(1, 1, n=5)), "the same robot and seq: a duplicate"
    assert archive.samples == 9
    assert archive.batches[1][1].t == _obs(1, 1, n=2).t, "the first one is kept"


def test_the_archive_selects_by_robot_and_seq_range() -> None:
    archive = ObsArchive()
    for robot, seq in [(1, 0), (1, 1), (1, 2), (1, 5), (2, 0), (2, 3)]:
        archive.add(_obs(robot, seq))

    def keys(robot: int | None, *args: Any) -> list[tuple[int, int]]:
        return sorted((b.robot, b.seq) for b in archive.select(robot, *args))

    assert keys(1) == [(1, 0), (1, 1), (1, 2), (1, 5)]
    assert keys(1, 1) == [(1, 1), (1, 2), (1, 5)]
    assert keys(1, 1, 5) == [(1, 1), (1, 2)], "stop is exclusive"
    assert keys(1, 3, 5) == []
    assert keys(2, 0, 1) == [(2, 0)]
    assert keys(7) == [], "a robot never heard of"
    assert keys(None) == [(1, 0), (1, 1), (1, 2), (1, 5), (2, 0), (2, 3)]
    assert keys(None, 2, 4) == [(1, 2), (2, 3)]


def test_selecting_while_adding_does_not_break_the_iteration() -> None:
    archive = ObsArchive()
    archive.add(_obs(1, 0))
    archive.add(_obs(1, 1))
    seen = []
    for batch in archive.select(1):
        seen.append(batch.seq)
        archive.add(_obs(1, batch.seq + 10))
    assert seen == [0, 1]


# -- PlanHistory --------------------------------------------------------------------------------


def test_plan_history_keeps_the_newest_plans() -> None:
    history = PlanHistory(size=3)
    for seq in range(1, 7):
        history.add(_plan(seq))
    assert sorted(history.plans) == [4, 5, 6]
    assert [p.seq for p in history.select()] == [4, 5, 6]


def test_plan_history_selects_a_seq_range_in_order() -> None:
    history = PlanHistory()
    for seq in (3, 1, 2, 5):
        history.add(_plan(seq))
    assert [p.seq for p in history.select()] == [1, 2, 3, 5]
    assert [p.seq for p in history.select(2)] == [2, 3, 5]
    assert [p.seq for p in history.select(2, 5)] == [2, 3]
    assert [p.seq for p in history.select(4, 5)] == []
    assert history.select(6) == []


def test_plan_history_of_the_default_size_is_bounded() -> None:
    history = PlanHistory()
    for seq in range(1, 101):
        history.add(_plan(seq))
    assert len(history.plans) == history.size
    assert min(history.plans) == 101 - history.size


# -- query ranges -------------------------------------------------------------------------------


@pytest.mark.parametrize(("first", "stop"), [(0, None), (3, None), (0, 0), (2, 7), (5, 5)])
def test_range_parameters_parse_back(first: int, stop: int | None) -> None:
    text = range_parameters(first, stop)
    params = dict(item.split("=") for item in text.split(";"))
    assert set(params) <= {"from", "to"}
    assert parse_range(params.get("from"), params.get("to")) == (first, stop)


def test_range_parameters_text() -> None:
    assert range_parameters(4, None) == "from=4"
    assert range_parameters(4, 9) == "from=4;to=9"


def test_missing_range_parameters_mean_everything() -> None:
    assert parse_range(None, None) == (0, None)
    assert parse_range("", "") == (0, None)
    assert parse_range(None, "4") == (0, 4)


@pytest.mark.parametrize(
    ("first", "stop"),
    [("x", None), ("1.5", None), ("-1", None), ("0", "-1"), ("5", "4"), ("0", "ten"), ("1e3", "")],
)
def test_a_malformed_range_is_none(first: str | None, stop: str | None) -> None:
    assert parse_range(first, stop) is None
