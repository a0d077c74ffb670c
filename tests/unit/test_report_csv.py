"""``results.csv`` is written by the csv module: a comma, a quote or a line break in a
name stays inside its field, so every row has as many fields as the header."""

from __future__ import annotations

import csv
import io
import math

from sim.harness.report import CSV_HEADERS, Row, format_csv


def _row(case: str, algorithm: str, noise: str, median_ratio: float | None) -> Row:
    return Row(case=case, algorithm=algorithm, noise=noise, runs=5, successes=4, aborted=1,
               min_s=10.0, median_s=12.5, max_s=math.nan, ideal_s=7.5,
               median_ratio=median_ratio, max_ratio=None, collisions=2)  # fmt: skip


def test_names_with_commas_quotes_and_newlines_round_trip() -> None:
    rows = [
        _row("C1", "bs-p", "noisy", 1.25),
        _row("C1, hard", 'my "pso", tuned', "lab\nlike", None),
    ]
    parsed = list(csv.reader(io.StringIO(format_csv(rows))))
    assert parsed[0] == list(CSV_HEADERS)
    assert all(len(fields) == len(CSV_HEADERS) == 13 for fields in parsed)
    assert parsed[1] == ["C1", "bs-p", "noisy", "5", "4", "1", "10.000", "12.500", "",
                         "7.500", "1.250", "", "2"]  # fmt: skip
    assert parsed[2][:3] == ["C1, hard", 'my "pso", tuned', "lab\nlike"]


def test_plain_rows_are_as_before() -> None:
    text = format_csv([_row("C1", "pso", "clean", 1.5)])
    assert text == (",".join(CSV_HEADERS) + "\n"
                    "C1,pso,clean,5,4,1,10.000,12.500,,7.500,1.500,,2\n")  # fmt: skip
