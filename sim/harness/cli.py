"""``swarm-mission``: run missions as real OS processes over Zenoh, with no Docker."""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sim import examples
from sim.harness import campaign, faultstudy
from sim.harness.campaign import add_backend_argument
from sim.harness.export import add_export_parser
from sim.harness.faults import parse_run_faults
from sim.harness.hosts import load_hosts
from sim.harness.outdir import claim, write_text
from sim.harness.replay import add_parsers as add_replay_parser
from sim.harness.report import format_markdown, format_table, summarise
from sim.harness.runner import FAKE_EPUCK, RunSpec, check_backend, check_room
from sim.harness.scan import add_scan_parser
from swarm_agent import __version__
from swarm_agent.config import NOISE_VARIANTS, MissionFile, load_mission
from swarm_agent.console import LEVELS, console_main, setup_logging, stop_on_signals
from swarm_agent.errors import ConfigError

log = logging.getLogger("swarm_mission")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-mission",
        description=(
            "Run search missions headless: one swarm-sim and one swarm-agent process per robot."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add_parsers in SUBCOMMANDS:
        add_parsers(commands)
    return parser


def add_run_parser(commands: Any) -> None:
    run = commands.add_parser(
        "run",
        help="run every case of a mission file, N times each",
        description=(
            "Run every case of CONFIG (or those named with --case) --runs times. Writes "
            "DIR/results.json, DIR/results.md, one trajectory PNG per run and every "
            "process's log under DIR/runs/."
        ),
    )
    run.set_defaults(func=run_command)
    run.add_argument(
        "config", type=Path, help="mission file (TOML), or a built-in name such as paper"
    )
    run.add_argument("--runs", type=int, help="runs per case (default: mission.runs)")
    run.add_argument("--seed", type=int, help="seed of the first run; run i uses seed + i")
    run.add_argument("--out", type=Path, help="output directory (default: runs/NAME-TIME)")
    run.add_argument("--algorithm", help="search algorithm (default: mission.algorithm)")
    run.add_argument("--robots", type=int, help="robots per mission (default: the file's)")
    run.add_argument("--noise", choices=NOISE_VARIANTS, help="noise variant (default: the file's)")
    run.add_argument("--case", action="append", default=[], help="run only this case (repeatable)")
    run.add_argument("--clock", choices=("lockstep", "realtime"), help="override sim.clock")
    add_backend_argument(run)
    run.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="FAULT",
        help=(
            "inject a fault into every run (repeatable; adds to mission.faults): "
            "kill|stop|restart:ROBOT@T, kill|stop:sim@T (T: mission time, s), "
            "drop:KEY=P, delay:KEY=MS (KEY: obs, plan, pose, mic, cmd); see docs/reliability.md"
        ),
    )
    run.add_argument("--namespace", help="Zenoh namespace (default: a fresh one per run)")
    run.add_argument(
        "--hosts",
        type=Path,
        metavar="HOSTS.toml",
        help=(
            "place the world, the recorder and the agents on several hosts "
            "(local, netns NAME or ssh USER@HOST; see docs/scaling.md)"
        ),
    )
    run.add_argument(
        "--no-record",
        action="store_true",
        help="do not record the runs (default: swarm-record writes DIR/runs/RUN/recording.mcap)",
    )
    run.add_argument("--log-level", choices=LEVELS, default="info")


SUBCOMMANDS: tuple[Callable[[Any], None], ...] = (
    add_run_parser,
    campaign.add_parsers,
    faultstudy.add_parsers,
    add_scan_parser,
    add_replay_parser,
    add_export_parser,
    examples.add_parsers,
)


def _check(args: argparse.Namespace, mission: MissionFile) -> tuple[str, int, str, int]:
    algorithm = args.algorithm or mission.mission.algorithm
    campaign.check_algorithm(algorithm, mission, "--algorithm")
    runs = mission.mission.runs if args.runs is None else args.runs
    if runs < 1:
        raise ConfigError("--runs", "must be 1 or more")
    if args.robots is not None and not 1 <= args.robots <= 64:
        raise ConfigError("--robots", "must be between 1 and 64")
    noise = args.noise or mission.source.noise
    seed = mission.mission.seed if args.seed is None else args.seed
    if seed < 0:
        raise ConfigError("--seed", "must be 0 or more")
    if args.backend == FAKE_EPUCK and args.clock is not None:
        raise ConfigError("--clock", "fake robots run on the wall clock; drop --clock")
    return algorithm, runs, noise, seed


def run_command(args: argparse.Namespace) -> int:
    args.config = examples.resolve_mission_path(args.config)
    mission = load_mission(args.config)
    algorithm, runs, noise, seed = _check(args, mission)
    cases = campaign.select_cases(mission, args.case)
    out = args.out or Path("runs") / f"{mission.mission.name}-{time.strftime('%Y%m%d-%H%M%S')}"

    specs = [
        RunSpec(
            config=args.config.resolve(),
            case=case.name,
            run=index,
            seed=seed + index,
            algorithm=algorithm,
            robots=args.robots or case.robots or mission.mission.robots,
            noise=noise,
            time_limit_s=mission.mission.time_limit_s,
            clock=args.clock,
            namespace=args.namespace,
            case_in_file=bool(mission.cases),
            backend=args.backend,
            record=not args.no_record,
            faults=(*mission.mission.faults, *args.fault),
            hosts=str(args.hosts.resolve()) if args.hosts else None,
        )
        for case in cases
        for index in range(runs)
    ]
    if args.hosts:
        load_hosts(args.hosts)  # a bad hosts file is one line before any run
    for spec in specs:
        check_backend(spec)
        check_room(spec, mission, field="--robots" if args.robots else None)
        try:
            parse_run_faults(spec.faults, spec.robots, spec.backend)
        except ValueError as error:
            raise ConfigError("--fault", f"{spec.run_id}: {error}") from None
    log.info("%d runs: %s x %d, algorithm %s, noise %s -> %s", len(specs),
             ", ".join(c.name for c in cases), runs, algorithm, noise, out)  # fmt: skip
    stop = threading.Event()
    stop_on_signals(stop, log, "stopping the current run and every process")
    with claim(out, "run"):
        results = campaign.execute(specs, mission, out, stop, keep_interrupted=True)
        rows = summarise(results)
        if rows:
            write_text(out / "results.md", format_markdown(rows) + "\n")
    if rows:
        print()
        print(format_table(rows))
    print()
    print(f"results: {out / 'results.json'}")
    plots = [r.plot for r in results if r.plot]
    if plots:
        print(f"plots:   {Path(plots[0]).parent.parent}/*/trajectories.png ({len(plots)} files)")
    recordings = [r.recording for r in results if r.recording]
    if recordings:
        print(f"records: {Path(recordings[0]).parent.parent}/*/recording.mcap "
              f"({len(recordings)} files)")  # fmt: skip
    print(f"logs:    {out / 'runs'}")
    if stop.is_set():
        return 130
    aborted = [r.run_id for r in results if r.aborted]
    if aborted:
        print(f"aborted runs (see their logs): {', '.join(aborted)}", file=sys.stderr)
        return 1
    return 0


@console_main("swarm-mission")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(getattr(args, "log_level", "info"), "mission")
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
