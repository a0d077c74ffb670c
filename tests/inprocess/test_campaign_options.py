"""``swarm-mission campaign``: a bad ``--executor``, ``--jobs`` or ``--backend`` is one line
naming the option, exit code 2, no traceback, and no run is made. No Dask is started."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from helpers import free_tcp_port, run_script, script, write_mission

from sim.harness.executors import DASK_CONNECT_TIMEOUT_S

CAMPAIGN = """
[campaign]
algorithms = ["bs-p"]
noise = ["clean"]
runs = 1
"""


def _campaign(tmp_path: Path, *options: str) -> tuple[int, list[str]]:
    config = write_mission(tmp_path / "m.toml", algorithm="bs-p", extra=CAMPAIGN)
    out = tmp_path / "out"
    done = run_script(
        [script("swarm-mission"), "campaign", str(config), "--out", str(out), *options],
        timeout=60.0,
    )
    assert "Traceback" not in done.stderr, done.stderr
    assert not (out / "results.json").exists()
    return done.returncode, done.stderr.splitlines()


def _naming(lines: list[str], option: str) -> list[str]:
    return [line for line in lines if option in line]


def test_an_unreachable_dask_scheduler_is_one_line_naming_executor(tmp_path: Path) -> None:
    port = free_tcp_port()  # free: nobody listens there
    started = time.monotonic()
    code, lines = _campaign(
        tmp_path, "--backend", "inprocess", "--executor", f"dask://127.0.0.1:{port}"
    )
    took = time.monotonic() - started
    assert code == 2, lines
    (line,) = _naming(lines, "--executor")
    assert line.startswith("swarm-mission: error: --executor: cannot reach the Dask scheduler")
    assert f"127.0.0.1:{port}" in line
    assert took < DASK_CONNECT_TIMEOUT_S + 30.0  # gives up, does not hang


@pytest.mark.parametrize(
    ("options", "option", "problem"),
    [
        (["--backend", "inprocess", "--executor", "notdask://x:1"], "--executor",
         "is not dask://HOST:PORT"),
        (["--backend", "inprocess", "--executor", "dask://127.0.0.1"], "--executor",
         "is not dask://HOST:PORT"),
        (["--backend", "processes", "--executor", "dask://127.0.0.1:1"], "--executor",
         "needs --backend inprocess"),
        (["--backend", "inprocess", "--jobs", "0"], "--jobs", "must be 1 or more"),
    ],
    ids=["scheme", "no-port", "processes", "jobs-0"],
)  # fmt: skip
def test_a_bad_option_is_one_line_naming_it(
    tmp_path: Path, options: list[str], option: str, problem: str
) -> None:
    code, lines = _campaign(tmp_path, *options)
    assert code == 2, lines
    (line,) = _naming(lines, option)
    assert line.startswith(f"swarm-mission: error: {option}: "), line
    assert problem in line


def test_an_unknown_backend_is_a_usage_error_naming_backend(tmp_path: Path) -> None:
    code, lines = _campaign(tmp_path, "--backend", "nonsense")
    assert code == 2, lines
    errors = [line for line in lines if "error:" in line]
    assert len(errors) == 1, lines
    assert "--backend" in errors[0] and "nonsense" in errors[0]
