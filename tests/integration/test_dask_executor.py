"""``swarm-mission campaign --executor dask://`` on a real Dask cluster on loopback.

A scheduler and two workers run as OS processes (the ``dask`` console script of this
environment); the campaign submits its in-process runs to them and writes every run's
files itself. The same campaign in a local pool (``--jobs 1``) must make the same runs,
tick for tick.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest
from helpers import Proc, Processes, free_tcp_port, read_json, run_script, script, wait_for

from sim.harness import identity
from sim.harness.results import RunResult
from swarm_agent.summary import MissionSummary, read_summary

pytestmark = pytest.mark.slow

DASK = Path(sys.executable).parent / "dask"
ROBOTS = 4
RUN_IDS = ["C1-bs-p-clean-r0", "C1-pso-clean-r0", "C4-bs-p-clean-r0", "C4-pso-clean-r0"]

# examples/paper.toml, cut down: two cases, two algorithms, clean noise, one run each.
MISSION = f"""
[mission]
name = "dask"
robots = {ROBOTS}
time_limit_s = 60.0
success_radius_m = 0.2
algorithm = "pso"
seed = 1
runs = 1

[source]
p0_pa = 0.00495
noise = "clean"

[sim]
clock = "lockstep"
rate_hz = 50.0

[[cases]]
name = "C1"
start = [0.0, 0.0]
source = [0.85, 0.85]

[[cases]]
name = "C4"
start = [0.0, 0.0]
source = [-0.85, 0.85]

[campaign]
algorithms = ["bs-p", "pso"]
noise = ["clean"]
cases = ["C1", "C4"]
runs = 1
"""


@contextlib.contextmanager
def dask_cluster(tmp_path: Path, workers: int = 2) -> Iterator[tuple[str, Proc]]:
    """A scheduler and ``workers`` single-threaded workers; yields the scheduler's address
    and process.

    Every process is started in a session of its own, so killing its process group
    takes a worker's nanny and the worker process it spawned alike.
    """
    from distributed import Client  # noqa: PLC0415 (the dask extra)

    port = free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    with Processes(tmp_path / "logs") as procs:
        try:
            scheduler = procs.spawn(
                "dask-scheduler",
                [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                 "--no-dashboard"],
            )  # fmt: skip
            for index in range(workers):
                procs.spawn(
                    f"dask-worker-{index}",
                    [str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1",
                     "--no-dashboard", "--host", "127.0.0.1",
                     "--local-directory", str(tmp_path / f"dask-worker-{index}")],
                )  # fmt: skip
            with Client(address, timeout=30) as client:
                try:
                    client.wait_for_workers(workers, timeout=45)
                except TimeoutError:
                    pytest.fail(f"the Dask workers did not start:\n{procs.describe()}")
            yield address, scheduler
        finally:
            for child in procs.children:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(child.pid, signal.SIGKILL)


def _one_blas_thread_and_local_scratch(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """For every child (scheduler, workers, campaigns): one BLAS thread, and Dask's scratch
    files (the scheduler's too) under ``tmp_path`` rather than /tmp/dask-scratch-space."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")
    monkeypatch.setenv("DASK_TEMPORARY_DIRECTORY", str(tmp_path / "dask-scratch"))


def _dask_url(address: str) -> str:
    return "dask://" + address.removeprefix("tcp://")


def _rows(out: Path) -> list[dict[str, Any]]:
    try:
        return list(read_json(out / "results.json"))
    except (OSError, ValueError):
        return []


def _typed(row: dict[str, Any]) -> RunResult:
    return msgspec.convert(row, RunResult)


def _summary(row: dict[str, Any]) -> MissionSummary:
    summary = read_summary(Path(row["dir"]) / "sim.json")
    assert summary is not None, row["dir"]
    return summary


@pytest.fixture
def config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The mission file, with the environment every child of a Dask test gets."""
    pytest.importorskip("distributed")
    if not DASK.exists():
        pytest.skip(f"no dask console script next to {sys.executable}")
    _one_blas_thread_and_local_scratch(monkeypatch, tmp_path)
    path = tmp_path / "mission.toml"
    path.write_text(MISSION)
    return path


def test_a_campaign_on_a_dask_cluster_makes_the_same_runs_as_a_local_pool(
    tmp_path: Path, config: Path
) -> None:
    on_dask, local = tmp_path / "dask", tmp_path / "local"
    campaign = [script("swarm-mission"), "campaign", str(config), "--backend", "inprocess"]

    with dask_cluster(tmp_path) as (address, _):
        done = run_script([*campaign, "--executor", _dask_url(address), "--out", str(on_dask)],
                          timeout=120.0)  # fmt: skip
        assert done.returncode == 0, done.stdout + done.stderr
        from distributed import Client  # noqa: PLC0415

        with Client(address, timeout=30) as client:
            # Both workers ran missions: the engine is imported there, not only here.
            ran = client.run(lambda: "sim.engine" in sys.modules)
    assert len(ran) == 2 and all(ran.values()), ran
    assert "Traceback" not in done.stderr, done.stderr
    assert "(4 of 4 runs)" in done.stdout

    again = run_script([*campaign, "--jobs", "1", "--out", str(local)], timeout=120.0)
    assert again.returncode == 0, again.stdout + again.stderr

    rows, twins = _rows(on_dask), _rows(local)
    assert [r["run_id"] for r in rows] == RUN_IDS
    assert [r["run_id"] for r in twins] == RUN_IDS
    for row, twin in zip(rows, twins, strict=True):
        run_dir = Path(row["dir"])
        assert run_dir == on_dask / "runs" / row["run_id"]  # written by the submitter
        assert (run_dir / "sim.json").exists()
        for robot in range(ROBOTS):
            assert (run_dir / f"agent-{robot}.json").exists(), run_dir
        assert (run_dir / "trajectories.png").stat().st_size > 0
        assert row["plot"] == str(run_dir / "trajectories.png")
        for name in identity.ROW_FIELDS:
            assert row[name] == twin[name], (row["run_id"], name)
        summary = _summary(row)
        assert summary.trajectories, row["run_id"]
        found = identity.differences(_typed(row), summary, _typed(twin), _summary(twin))
        assert found == [], row["run_id"]
        assert row["spec"] == twin["spec"]


def test_losing_the_scheduler_ends_the_campaign_with_one_line_and_keeps_the_runs_made(
    tmp_path: Path, config: Path
) -> None:
    out = tmp_path / "out"
    planned = 3 * len(RUN_IDS)
    with Processes(tmp_path / "campaign") as procs, dask_cluster(tmp_path) as (address, scheduler):
        campaign = procs.spawn(
            "campaign",
            [script("swarm-mission"), "campaign", str(config), "--backend", "inprocess",
             "--runs", "3", "--executor", _dask_url(address), "--out", str(out)],
        )  # fmt: skip
        assert wait_for(lambda: _rows(out), 90.0), campaign.describe()
        os.killpg(scheduler.pid, signal.SIGKILL)
        assert campaign.wait(timeout=60.0) == 2, campaign.describe()
    lines = campaign.log().splitlines()
    errors = [line for line in lines if line.startswith("swarm-mission: error:")]
    assert errors == [
        f"swarm-mission: error: --executor: lost the Dask scheduler at {address}; start again "
        "with the same --out to make the runs that are missing"
    ], campaign.describe()
    rows = _rows(out)
    assert 1 <= len(rows) < planned  # what was made is kept, for the next session
    assert all(r["outcome"] == "found" for r in rows)
