"""The decision benchmark's outputs: a table for people, a JSON list for tools."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from sim.bench.decision import DecisionResult

NAIVE = "naive-gp"
"""The baseline each planner's p95 is compared with, where it was measured."""

HEADERS = ("planner", "n", "p50 ms", "p95 ms", "peak RSS MB", f"{NAIVE} p95 / p95")


def naive_ratio(result: DecisionResult, results: Sequence[DecisionResult]) -> float | None:
    """``naive-gp``'s p95 over this row's at the same n; None where there is no such pair."""
    if result.planner == NAIVE or result.p95_ms <= 0.0:
        return None
    for other in results:
        if other.planner == NAIVE and other.n == result.n:
            return other.p95_ms / result.p95_ms
    return None


def format_table(results: Sequence[DecisionResult]) -> str:
    """Aligned plain-text table, one row per result, in the order given."""
    rows = [HEADERS]
    for r in results:
        ratio = naive_ratio(r, results)
        rows.append(
            (
                r.planner,
                str(r.n),
                f"{r.p50_ms:.3f}",
                f"{r.p95_ms:.3f}",
                f"{r.peak_rss_mb:.1f}",
                "-" if ratio is None else f"{ratio:.1f}",
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(HEADERS))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in lines)


def write_json(results: Sequence[DecisionResult], path: Path) -> None:
    """Write ``results`` as a JSON list of row objects, creating the parent directory."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([r.to_json() for r in results], indent=2) + "\n")
