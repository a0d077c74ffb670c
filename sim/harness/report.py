"""The paper-style table of a set of runs.

Per case (and algorithm and noise variant): successes, min / median / max mission time,
and the median ratio to the ideal time. A failed run (timeout) counts at the time limit,
as in the paper's tables. An aborted run (a process crashed or the run was stopped) says
nothing about the algorithm: it is counted apart and left out of the times.
"""

from __future__ import annotations

import csv
import io
import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from sim.harness.results import RunResult


@dataclass(frozen=True)
class Row:
    case: str
    algorithm: str
    noise: str
    runs: int
    successes: int
    aborted: int
    min_s: float
    median_s: float
    max_s: float
    ideal_s: float
    median_ratio: float | None
    max_ratio: float | None
    collisions: int


def summarise(results: Iterable[RunResult]) -> list[Row]:
    groups: dict[tuple[str, str, str], list[RunResult]] = {}
    for result in results:
        key = (result.case, result.algorithm, result.noise)
        groups.setdefault(key, []).append(result)
    rows = []
    for (case, algorithm, noise), everything in groups.items():
        runs = [r for r in everything if not r.aborted]
        aborted = len(everything) - len(runs)
        times = [float(r.mission_time_s) for r in runs] or [float("nan")]
        ratios = [r.time_ratio for r in runs if r.time_ratio is not None]
        ideals = [r.ideal_time_s for r in runs if not math.isnan(r.ideal_time_s)]
        rows.append(
            Row(
                case=case,
                algorithm=algorithm,
                noise=noise,
                runs=len(everything),
                successes=sum(bool(r.success) for r in runs),
                aborted=aborted,
                min_s=min(times),
                median_s=statistics.median(times),
                max_s=max(times),
                ideal_s=statistics.median(ideals) if ideals else float("nan"),
                median_ratio=statistics.median(ratios) if ratios else None,
                max_ratio=max(ratios) if ratios else None,
                collisions=sum(int(r.collisions) for r in runs),
            )
        )
    return rows


HEADERS = ("case", "algorithm", "noise", "success", "min s", "median s", "max s", "ideal s",
           "median/ideal", "max/ideal", "collisions")  # fmt: skip


def _cells(row: Row) -> Sequence[str]:
    def ratio(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f}"

    return (
        row.case,
        row.algorithm,
        row.noise,
        f"{row.successes}/{row.runs}" + (f" ({row.aborted} aborted)" if row.aborted else ""),
        f"{row.min_s:.1f}",
        f"{row.median_s:.1f}",
        f"{row.max_s:.1f}",
        f"{row.ideal_s:.1f}",
        ratio(row.median_ratio),
        ratio(row.max_ratio),
        str(row.collisions),
    )


def format_table(rows: Sequence[Row]) -> str:
    """A plain-text table for the terminal."""
    cells = [HEADERS, *(_cells(r) for r in rows)]
    widths = [max(len(c[i]) for c in cells) for i in range(len(HEADERS))]
    lines = ["  ".join(c[i].ljust(widths[i]) for i in range(len(HEADERS))) for c in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_markdown(rows: Sequence[Row]) -> str:
    lines = ["| " + " | ".join(HEADERS) + " |", "|" + "---|" * len(HEADERS)]
    lines += ["| " + " | ".join(_cells(r)) + " |" for r in rows]
    return "\n".join(lines)


CSV_HEADERS = (
    "case", "algorithm", "noise", "runs", "successes", "aborted", "min_s", "median_s",
    "max_s", "ideal_s", "median_ratio", "max_ratio", "collisions",
)  # fmt: skip


def format_csv(rows: Sequence[Row]) -> str:
    """The table as CSV with plain numbers (empty where there is none), for other tools.

    Written by the csv module, so a field with a comma, a quote or a line break (an
    algorithm or noise name is free text) stays one quoted field."""

    def number(value: float | None) -> str:
        return "" if value is None or math.isnan(value) else f"{value:.3f}"

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_HEADERS)
    for r in rows:
        writer.writerow([
            r.case, r.algorithm, r.noise, str(r.runs), str(r.successes), str(r.aborted),
            number(r.min_s), number(r.median_s), number(r.max_s), number(r.ideal_s),
            number(r.median_ratio), number(r.max_ratio), str(r.collisions),
        ])  # fmt: skip
    return buffer.getvalue()
