"""``swarm-mission campaign`` and ``rerun``: every run of a study, unattended and resumable.

A campaign is the cross product the mission file's ``[campaign]`` names: cases x
algorithms x noise variants x runs. Results go to ``DIR/results.json`` after every run,
so an interrupted campaign started again with the same ``--out`` skips what is finished
(a run cut short by the interruption is not written, so it is run again). Every row keeps
its ``RunSpec`` (seed included), which is what ``rerun`` repeats.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import logging
import os
import platform
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sim.examples import resolve_mission_path
from sim.harness import identity
from sim.harness.executors import (
    check_jobs,
    dask_address,
    default_jobs,
    open_executor,
    scheduler_lost,
)
from sim.harness.outdir import claim, write_text
from sim.harness.report import format_csv, format_markdown, format_table, summarise
from sim.harness.results import RESULTS, RunResult, read_results, write_results
from sim.harness.resume import Fingerprints, resume
from sim.harness.runner import (
    BACKENDS,
    INPROCESS,
    LEGACY_BACKENDS,
    PROCESSES,
    RunOutcome,
    RunSpec,
    build_result,
    check_backend,
    check_room,
    resolve_run,
    run_mission,
    simulate,
    store_run,
)
from swarm_agent.algorithms import registry
from swarm_agent.config import Case, MissionFile, load_mission
from swarm_agent.console import LEVELS, stop_on_signals
from swarm_agent.errors import ConfigError, SwarmSearchError, UnknownAlgorithmError
from swarm_agent.summary import read_summary

log = logging.getLogger("swarm_mission")

# -- planning --------------------------------------------------------------------------------


def select_cases(mission: MissionFile, names: Sequence[str]) -> list[Case]:
    """The cases named (each must exist), else every case, else the file's default one."""
    if names:
        return [mission.case(name) for name in names]
    if mission.cases:
        return list(mission.cases)
    return [Case(name="default", start=(0.0, 0.0), source=mission.source.position)]


def check_algorithm(name: str, mission: MissionFile, field: str) -> None:
    """Unknown algorithms and bad parameters fail before any run, naming ``field``."""
    try:
        cls = registry.algorithm_class(name)  # loads only this one (naive-gp takes a second)
    except UnknownAlgorithmError as error:
        raise ConfigError(field, error.problem) from None
    registry.parse_params(name, cls, mission.algorithms.get(name, {}))


def plan_campaign(
    config: Path,
    mission: MissionFile,
    *,
    seed: int | None = None,
    runs: int | None = None,
    record: bool = True,
    backend: str = PROCESSES,
) -> list[RunSpec]:
    """Every run of the campaign, in the order they run: case, algorithm, noise, run."""
    campaign = mission.campaign
    algorithms = campaign.algorithms or [mission.mission.algorithm]
    for name in algorithms:
        check_algorithm(name, mission, "campaign.algorithms")
    noises = campaign.noise or [mission.source.noise]
    count = runs or campaign.runs or mission.mission.runs
    first_seed = mission.mission.seed if seed is None else seed
    return [
        RunSpec(
            config=config.resolve(),
            case=case.name,
            run=index,
            seed=first_seed + index,
            algorithm=algorithm,
            robots=case.robots or mission.mission.robots,
            noise=noise,
            time_limit_s=mission.mission.time_limit_s,
            case_in_file=bool(mission.cases),
            record=record,
            faults=tuple(mission.mission.faults),
            backend=backend,
        )
        for case in select_cases(mission, campaign.cases)
        for algorithm in algorithms
        for noise in noises
        for index in range(count)
    ]


# -- running ---------------------------------------------------------------------------------


def _eta(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s"


def execute(
    specs: Sequence[RunSpec],
    mission: MissionFile,
    out: Path,
    stop: threading.Event,
    *,
    results: list[RunResult] | None = None,
    keep_interrupted: bool = False,
    jobs: int = 1,
    executor: str | None = None,
    force: bool = False,
) -> list[RunResult]:
    """Run every spec not in ``results`` yet; returns all results, old and new, in plan order.

    A row of ``results`` counts only if its fingerprint matches its spec
    (``sim.harness.resume``): else ``ResumeError``, or with ``force`` it runs again.
    A run cut short by ``stop`` is left out, so that a resumed campaign runs it again;
    ``keep_interrupted`` records it (as aborted) instead, for a one-off ``run``. With
    ``jobs`` > 1 or an ``executor`` (``dask://HOST:PORT``) runs go to a pool
    (``sim.harness.executors``); results are written as each one ends.

    Progress is logged after each run: runs done, successes so far, time left (from the
    mean wall time of the runs made in this session).
    """
    fingerprints = Fingerprints()
    plan = resume(specs, results or [], fingerprints, where=out / RESULTS, force=force)
    done, todo = plan.kept, plan.todo
    if plan.dropped:
        log.warning("--force: %d rows of %s differ from this plan: running them again",
                    plan.dropped, out / RESULTS)  # fmt: skip
    if done:
        log.info("%d of %d runs already in %s: skipping them", len(done), len(specs),
                 out / RESULTS)  # fmt: skip
    order = {spec.run_id: index for index, spec in enumerate(specs)}
    progress = _Progress(len(specs), len(todo))

    def record(outcome: RunOutcome) -> None:
        result = outcome.result
        result.fingerprint = fingerprints.of(outcome.spec)
        if outcome.summary is not None:
            from sim.harness.plotting import plot_trajectories  # noqa: PLC0415 (matplotlib)

            png = plot_trajectories(
                outcome.summary, result, mission, Path(str(result.dir)) / "trajectories.png"
            )
            result.plot = str(png)
        done.append(result)
        done.sort(key=lambda r: order.get(r.run_id, len(order)))
        write_results(out, done)
        progress.log(outcome.spec, result, done)

    if jobs == 1 and executor is None:
        for spec in todo:
            if stop.is_set():
                break
            outcome = run_mission(spec, out, stop)
            if stop.is_set() and not keep_interrupted:
                log.warning(
                    "run %s interrupted: not recorded, it runs again next time", spec.run_id
                )
                break
            record(outcome)
        return done
    if todo:
        _execute_pooled(todo, out, stop, record, jobs=jobs, executor=executor)
    return done


def _execute_pooled(
    todo: Sequence[RunSpec],
    out: Path,
    stop: threading.Event,
    record: Callable[[RunOutcome], None],
    *,
    jobs: int,
    executor: str | None,
) -> None:
    """Submit every run to the pool; record each as it ends, until done or ``stop``."""
    backend = todo[0].backend
    with open_executor(backend, jobs, executor) as pool:
        pending: dict[concurrent.futures.Future[RunOutcome], RunSpec] = {}
        for spec in todo:
            if backend == INPROCESS:
                future = pool.submit(simulate, spec, resolve_run(spec))
            else:
                future = pool.submit(run_mission, spec, out, stop)
            pending[future] = spec
        while pending:
            done, _ = concurrent.futures.wait(
                pending, timeout=0.2, return_when=concurrent.futures.FIRST_COMPLETED
            )
            # A lost scheduler: what is in flight may never end, and what ended with an
            # error ended for that reason, not the run's; open_executor says why.
            lost = scheduler_lost(pool)
            if stop.is_set():
                for future in pending:
                    future.cancel()  # runs under way finish; the rest run next time
            for future in done:
                spec = pending.pop(future)
                if lost and (future.cancelled() or future.exception() is not None):
                    continue
                if future.cancelled():
                    if stop.is_set():
                        continue
                    raise SwarmSearchError(
                        f"--executor: the executor cancelled run {spec.run_id}; start again "
                        "with the same --out to make the runs that are missing"
                    )
                outcome = _outcome_of(future, spec)
                if backend == INPROCESS:
                    outcome = store_run(outcome, out)
                elif stop.is_set():
                    continue  # cut short: it runs again next time
                record(outcome)
            if lost:
                return
            pending = {f: s for f, s in pending.items() if not f.cancelled()}


def _outcome_of(future: concurrent.futures.Future[RunOutcome], spec: RunSpec) -> RunOutcome:
    """The run's outcome; a run the executor failed (a worker lost, swarm-search missing on
    it) is an aborted row saying why, and the campaign goes on."""
    try:
        return future.result()
    except Exception as error:
        reason = f"the executor failed: {type(error).__name__}: {error}"
        log.error("run %s: %s", spec.run_id, reason)
        result = build_result(
            spec, None, [], wall=0.0, exit_codes={}, namespace="", run_dir=None,
            phase="aborted", reason=reason,
        )  # fmt: skip
        return RunOutcome(spec, result)


class _Progress:
    """One log line per finished run, with an estimate of the time left."""

    def __init__(self, planned: int, todo: int) -> None:
        self.planned = planned
        self.todo = todo
        self.done = 0
        self.started = time.monotonic()

    def log(self, spec: RunSpec, result: RunResult, results: list[RunResult]) -> None:
        self.done += 1
        successes = sum(r.success for r in results)
        left = (time.monotonic() - self.started) / self.done * (self.todo - self.done)
        log.info(
            "[%d/%d] %s: %s in %.1f s (ideal %.1f s), wall %.1f s | %d/%d found so far, "
            "about %s left",
            len(results), self.planned, spec.run_id, result.outcome, result.mission_time_s,
            result.ideal_time_s, result.wall_time_s, successes, len(results), _eta(left),
        )  # fmt: skip


def write_reports(out: Path, results: list[RunResult], mission: MissionFile) -> list[Path]:
    """The paper-style table (Markdown and CSV) and the box plots of mission times."""
    rows = summarise(results)
    written = []
    if rows:
        write_text(out / "results.md", format_markdown(rows) + "\n")
        write_text(out / "results.csv", format_csv(rows))
        written += [out / "results.md", out / "results.csv"]
        from sim.harness.boxplots import plot_mission_times  # noqa: PLC0415 (matplotlib)

        written += plot_mission_times(results, out / "mission-times", mission)
    return written


def _machine() -> dict[str, Any]:
    """Where a campaign ran, for the record next to its tables."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        commit = ""
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "commit": commit,
    }


# -- commands -------------------------------------------------------------------------------


def add_backend_argument(parser: argparse.ArgumentParser) -> None:
    """``--backend``, shared by ``run`` and ``campaign``."""
    parser.add_argument(
        "--backend",
        type=_backend,
        default=PROCESSES,
        metavar="{" + ",".join(BACKENDS) + "}",
        help=(
            "processes: swarm-sim and one swarm-agent process per robot over Zenoh (default); "
            "inprocess: the same world and agent cores in one Python process, lockstep only, "
            "the same outcome and trajectories (docs/architecture.md); fake-epuck: the lab's "
            "stack on fake robots, in real time: swarm-fake-epuck (TCP, the e-puck2 "
            "protocol), swarm-epuck-bridge, swarm-supervisor, agents on the wall clock"
        ),
    )


def _backend(text: str) -> str:
    name = LEGACY_BACKENDS.get(text, text)
    if name not in BACKENDS:
        raise argparse.ArgumentTypeError(f"unknown backend {text!r}; one of {', '.join(BACKENDS)}")
    return name


def campaign_command(args: argparse.Namespace) -> int:
    args.config = resolve_mission_path(args.config)
    mission = load_mission(args.config)
    specs = plan_campaign(
        args.config,
        mission,
        seed=args.seed,
        runs=args.runs,
        record=not args.no_record and args.backend != INPROCESS,
        backend=args.backend,
    )
    for spec in specs:
        check_backend(spec)
        check_room(spec, mission)
    if args.check and args.backend != INPROCESS:
        raise ConfigError("--check", "compares an --backend inprocess campaign with processes")
    if args.check < 0:
        raise ConfigError("--check", "must be 0 or more")
    if args.executor is not None:
        dask_address(args.executor)  # a bad address fails before anything is written
        if args.backend != INPROCESS:
            raise ConfigError("--executor", "needs --backend inprocess")
    jobs = check_jobs(args.jobs if args.jobs is not None else default_jobs(args.backend))
    out: Path = args.out or Path("runs") / f"{mission.mission.name}-campaign"
    with claim(out, "campaign"):
        return _campaign(args, mission, specs, out, jobs)


def _campaign(
    args: argparse.Namespace, mission: MissionFile, specs: list[RunSpec], out: Path, jobs: int
) -> int:
    """The campaign in its claimed folder: run what is missing, then the reports."""
    previous = read_results(out)
    stop = threading.Event()
    stop_on_signals(stop, log, "stopping the current run; start again with the same --out")
    log.info("campaign: %d runs (%s) -> %s", len(specs), _describe(specs), out)
    began = time.strftime("%Y-%m-%d %H:%M:%S")
    results = execute(
        specs, mission, out, stop, results=previous, jobs=jobs, executor=args.executor,
        force=args.force,
    )  # fmt: skip
    written = write_reports(out, results, mission)
    record = {
        "command": " ".join(["swarm-mission", *sys.argv[1:]]),
        "config": str(args.config),
        "runs_planned": len(specs),
        "runs_recorded": len(results),
        "last_session": {"began": began, "ended": time.strftime("%Y-%m-%d %H:%M:%S")},
        "machine": _machine(),
    }
    write_text(out / "campaign.json", json.dumps(record, indent=2) + "\n")
    mismatched = 0
    if args.check and not stop.is_set():
        mismatched = check_against_processes(specs, results, out, stop, args.check)
    rows = summarise(results)
    if rows:
        print()
        print(format_table(rows))
    print()
    print(f"results: {out / RESULTS} ({len(results)} of {len(specs)} runs)")
    for path in written:
        print(f"         {path}")
    if stop.is_set():
        return 130
    if mismatched:
        return 1
    return 0 if not any(r.aborted for r in results) else 1


def check_against_processes(
    specs: Sequence[RunSpec],
    results: Sequence[RunResult],
    out: Path,
    stop: threading.Event,
    count: int,
) -> int:
    """Run ``count`` of an in-process campaign's runs again as processes and compare.

    Writes ``DIR/check.json`` and the process runs under ``DIR/check/``; returns how many
    differ (each difference is logged).
    """
    rows = {r.run_id: r for r in results}
    chosen = [specs[i] for i in identity.sample(count, len(specs)) if specs[i].run_id in rows]
    checks: list[dict[str, Any]] = []
    for spec in chosen:
        if stop.is_set():
            break
        twin = dataclasses.replace(spec, backend=PROCESSES, record=False)
        outcome = run_mission(twin, out / "check", stop)
        row = rows[spec.run_id]
        summary = read_summary(Path(str(row.dir)) / "sim.json")
        found = identity.differences(row, summary, outcome.result, outcome.summary)
        checks.append({"run_id": spec.run_id, "identical": not found, "differences": found})
        if found:
            log.error("check %s: the processes differ: %s", spec.run_id, "; ".join(found))
        else:
            log.info("check %s: identical as processes", spec.run_id)
    write_text(out / "check.json", json.dumps(checks, indent=2) + "\n")
    same = sum(bool(c["identical"]) for c in checks)
    where = out / "check.json"
    print(f"check:   {same} of {len(checks)} sampled runs identical as processes ({where})")
    return len(checks) - same


def _describe(specs: Sequence[RunSpec]) -> str:
    def names(values: Sequence[str]) -> str:
        return ", ".join(dict.fromkeys(values))

    return (
        f"cases {names([s.case for s in specs])}; algorithms {names([s.algorithm for s in specs])}"
        f"; noise {names([s.noise for s in specs])}"
    )


def rerun_command(args: argparse.Namespace) -> int:
    results = read_results(args.dir)
    row = next((r for r in results if r.run_id == args.run_id), None)
    if row is None:
        known = ", ".join(r.run_id for r in results[:5]) or "none"
        raise ConfigError("RUN_ID", f"no run {args.run_id!r} in {args.dir / RESULTS} ({known}...)")
    if not row.spec:
        raise ConfigError("RUN_ID", f"{args.run_id} was recorded before runs kept their spec")
    try:
        spec = RunSpec.from_dict(row.spec)
    except (KeyError, TypeError, ValueError) as error:
        raise ConfigError("RUN_ID", f"{args.run_id}: its spec cannot be read ({error})") from None
    mission = load_mission(spec.config)
    out: Path = args.out or args.dir / "reruns" / time.strftime("%Y%m%d-%H%M%S")
    stop = threading.Event()
    stop_on_signals(stop, log, "stopping the rerun")
    with claim(out, "rerun"):
        rerun = execute([spec], mission, out, stop)
    if not rerun:
        return 130
    result = rerun[0]
    same = result.outcome == row.outcome and abs(result.mission_time_s - row.mission_time_s) < 1e-9
    print(
        f"{args.run_id} (seed {spec.seed}): {row.outcome} in {row.mission_time_s:.2f} s "
        f"before, {result.outcome} in {result.mission_time_s:.2f} s now "
        f"({'identical' if same else 'different'})"
    )
    print(f"rerun: {out / RESULTS}")
    return 0


def add_parsers(commands: Any) -> None:
    campaign = commands.add_parser(
        "campaign",
        help="run a whole study: every case x algorithm x noise x run of [campaign]",
        description=(
            "Run every case x algorithm x noise variant x run that the mission file's "
            "[campaign] names (defaults: every case, mission.algorithm, source.noise, "
            "mission.runs). Resumable: runs already in DIR/results.json are skipped when made "
            "from the same spec, mission settings and code (else refused; see --force). Writes "
            "results.json, results.md and results.csv (the paper-style table), box plots "
            "of mission times (mission-times-CASE.png/.pdf) and campaign.json (the command "
            "and the machine)."
        ),
    )
    campaign.set_defaults(func=campaign_command)
    campaign.add_argument(
        "config", type=Path, help="mission file (TOML), or a built-in name such as paper"
    )
    campaign.add_argument("--out", type=Path, help="output directory (default: runs/NAME-campaign)")
    campaign.add_argument("--runs", type=int, help="runs per combination (overrides the file)")
    campaign.add_argument("--seed", type=int, help="seed of run 0; run i uses seed + i")
    campaign.add_argument(
        "--no-record", action="store_true", help="do not record runs (MCAP; about 30 %% faster)"
    )
    campaign.add_argument(
        "--force",
        action="store_true",
        help=(
            "run again the rows of DIR/results.json that this plan would not make (another "
            "seed, mission file, time limit or code version) and drop the old ones; without "
            "it such a folder is refused"
        ),
    )
    add_backend_argument(campaign)
    campaign.add_argument(
        "--jobs",
        type=int,
        help=(
            "runs at once (default: the core count with --backend inprocess, one run at a "
            "time otherwise); in-process runs go to worker processes with one BLAS thread each"
        ),
    )
    campaign.add_argument(
        "--check",
        type=int,
        default=0,
        metavar="N",
        help=(
            "with --backend inprocess: afterwards run N of the runs (spread over the plan) "
            "again as processes and compare outcome, time, finder, collisions and "
            "trajectories; exit 1 if any differ (DIR/check.json)"
        ),
    )
    campaign.add_argument(
        "--executor",
        metavar="dask://HOST:PORT",
        help=(
            "submit the runs to a running Dask scheduler instead (--backend inprocess; needs "
            "the dask extra); see docs/campaigns.md"
        ),
    )
    campaign.add_argument("--log-level", choices=LEVELS, default="info")

    rerun = commands.add_parser(
        "rerun",
        help="repeat one run of a results directory exactly (same spec and seed)",
        description=(
            "Repeat run RUN_ID of DIR/results.json with its recorded spec and seed, into "
            "DIR/reruns/TIME (or --out), and say whether the outcome is identical. Lockstep "
            "runs are repeatable from their seed."
        ),
    )
    rerun.set_defaults(func=rerun_command)
    rerun.add_argument("dir", type=Path, help="a directory written by run or campaign")
    rerun.add_argument("run_id", metavar="RUN_ID", help="e.g. C1-bs-p-noisy-r3")
    rerun.add_argument("--out", type=Path, help="output directory")
    rerun.add_argument("--log-level", choices=LEVELS, default="info")
