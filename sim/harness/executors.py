"""Where the runs of a campaign run: here one after another, in a local pool, or on Dask.

A run is a function of its spec, so distribution is an executor's job and we write no
queue of our own: ``concurrent.futures`` pools on one machine, ``distributed.Client``
(``--executor dask://HOST:PORT``) on a cluster, ``dask-jobqueue`` for SLURM or PBS.

In-process runs go to worker processes (one BLAS thread each: every worker already keeps
a core busy). Process runs are OS processes of their own, so threads suffice to start
several at once.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
from collections.abc import Iterator
from concurrent.futures import Executor
from typing import Any
from urllib.parse import urlsplit

from threadpoolctl import threadpool_limits

from swarm_agent.errors import ConfigError, SwarmSearchError

DASK_CONNECT_TIMEOUT_S = 5.0  # a scheduler on the network answers in well under 1 s


def default_jobs(backend: str) -> int:
    """The core count for in-process runs; one at a time for runs of N + 2 processes."""
    return (os.cpu_count() or 1) if backend == "inprocess" else 1


def check_jobs(jobs: int) -> int:
    if jobs < 1:
        raise ConfigError("--jobs", f"must be 1 or more, not {jobs}")
    return jobs


def dask_address(executor: str) -> str:
    """``dask://HOST:PORT`` as the scheduler address ``tcp://HOST:PORT``."""
    parts = urlsplit(executor)
    if parts.scheme != "dask" or not parts.hostname or parts.port is None:
        raise ConfigError("--executor", f"{executor!r} is not dask://HOST:PORT")
    return f"tcp://{parts.hostname}:{parts.port}"


def _quiet_worker() -> None:
    """A pool worker: SIGINT is the parent's to handle, and BLAS gets one thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threadpool_limits(limits=1)


@contextlib.contextmanager
def open_executor(backend: str, jobs: int, executor: str | None = None) -> Iterator[Executor]:
    """The executor for a campaign's runs (see the module docstring)."""
    if executor is not None:
        if backend != "inprocess":
            raise ConfigError("--executor", "needs --backend inprocess")
        with _dask_executor(dask_address(executor)) as pool:
            yield pool
        return
    if backend == "inprocess":
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=jobs, mp_context=context, initializer=_quiet_worker
        ) as pool:
            yield pool
        return
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as threads:
        yield threads


class DaskPool(Executor):
    """A Dask cluster as an executor that can tell when its scheduler is gone.

    Once the client gives up reconnecting it closes, and the futures of runs in flight
    may then never end: a campaign waited for ever after losing its scheduler (seen
    once in `.ci/run`). So the campaign's loop asks ``lost`` instead of waiting on them.
    """

    def __init__(self, client: Any) -> None:
        self._client = client
        self._executor = client.get_executor()

    def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> concurrent.futures.Future[Any]:
        return self._executor.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._executor.shutdown(wait=wait)

    @property
    def lost(self) -> bool:
        return self._client.status in ("closing", "closed")


def scheduler_lost(pool: Executor) -> bool:
    """Whether ``pool`` is a Dask cluster whose scheduler went away."""
    return isinstance(pool, DaskPool) and pool.lost


@contextlib.contextmanager
def _dask_executor(address: str) -> Iterator[Executor]:
    try:
        from distributed import Client  # noqa: PLC0415 (an optional extra)
    except ImportError:
        raise ConfigError(
            "--executor", "needs the dask extra: pip install 'swarm-search[dask]'"
        ) from None
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as error:
        raise ConfigError(
            "--executor", f"cannot reach the Dask scheduler at {address}: {error}"
        ) from None
    with client:
        yield DaskPool(client)
        if client.status != "running":
            # The scheduler went away: the client cancelled every run it had not returned.
            raise SwarmSearchError(
                f"--executor: lost the Dask scheduler at {address}; start again with the "
                "same --out to make the runs that are missing"
            )
