"""``swarm-mission faults``: the same mission under each fault in turn, side by side.

Every scenario is N runs of one case and algorithm with one set of faults (the first,
``none``, has no fault: the yardstick). The table gives, per scenario, successes, the
median mission time, and what the issue asks of each fault: how long peers kept counting
a dead or hung robot's plan, how long a restarted agent took to hold what its peers
held, how long the harness took to end a run whose simulator died.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from sim.examples import resolve_mission_path
from sim.harness import campaign
from sim.harness.faults import applied_process_faults
from sim.harness.outdir import claim, write_text
from sim.harness.results import RESULTS, RunResult, read_results
from sim.harness.resume import Fingerprints, resume
from sim.harness.runner import RunSpec, check_room
from swarm_agent.config import Case, MissionFile, load_mission
from swarm_agent.console import LEVELS, stop_on_signals
from swarm_agent.errors import ConfigError
from swarm_agent.faults import SIM_TARGET

log = logging.getLogger("swarm_mission")

# (name, faults, clock, long case): "kill the finder" targets robot 3, which finds the
# source in most fault-free C1 runs of the paper's mission file. Scenarios marked for the
# long case (--long-case, C3 by default) need a mission that lasts past the fault, or, in
# real time, past a new agent's start-up.
SCENARIOS: tuple[tuple[str, tuple[str, ...], str | None, bool], ...] = (
    ("none", (), None, False),
    ("kill:1@10", ("kill:1@10",), None, False),
    ("kill:1@10 long case", ("kill:1@10",), None, True),
    ("kill:3@5", ("kill:3@5",), None, False),
    ("stop:3@5", ("stop:3@5",), None, False),
    ("restart:1@5", ("restart:1@5",), None, False),
    ("restart:1@5 realtime long case", ("restart:1@5",), "realtime", True),
    ("drop:obs=0.2", ("drop:obs=0.2",), None, False),
    ("drop:obs=0.5", ("drop:obs=0.5",), None, False),
    ("drop:plan=0.2", ("drop:plan=0.2",), None, False),
    ("drop:pose=0.2", ("drop:pose=0.2",), None, False),
    ("drop:mic=0.2", ("drop:mic=0.2",), None, False),
    ("drop:cmd=0.2", ("drop:cmd=0.2",), None, False),
    ("delay:obs=100", ("delay:obs=100",), None, False),
    ("delay:pose=20", ("delay:pose=20",), None, False),
    ("kill:sim@5", ("kill:sim@5",), None, False),
    ("stop:sim@5", ("stop:sim@5",), None, False),
)


def add_parsers(commands: Any) -> None:
    study = commands.add_parser(
        "faults",
        help="run one mission under each fault in turn and tabulate the outcomes",
        description=(
            "Run CONFIG's CASE with ALGORITHM --runs times per fault scenario (none, kill, "
            "stop, restart, drop, delay, dead simulator) and write DIR/faults.md and "
            "DIR/faults.json. Scenarios: " + ", ".join(name for name, *_ in SCENARIOS)
        ),
    )
    study.set_defaults(func=faults_command)
    study.add_argument("config", type=Path, help="mission file (TOML)")
    study.add_argument("--case", default="C1", help="case to run (default: C1)")
    study.add_argument(
        "--long-case", default="C3", help="case of the scenarios that need a long mission (C3)"
    )
    study.add_argument("--algorithm", default="bs-p", help="algorithm (default: bs-p)")
    study.add_argument("--noise", help="noise variant (default: the file's)")
    study.add_argument("--runs", type=int, default=5, help="runs per scenario (default: 5)")
    study.add_argument(
        "--only", action="append", default=[], metavar="NAME", help="run only this scenario"
    )
    study.add_argument("--out", type=Path, required=True, help="output directory")
    study.add_argument(
        "--force",
        action="store_true",
        help="run again the rows of a scenario's folder that this plan would not make",
    )
    study.add_argument("--log-level", choices=LEVELS, default="info")


def faults_command(args: argparse.Namespace) -> int:
    args.config = resolve_mission_path(args.config)
    mission = load_mission(args.config)
    campaign.check_algorithm(args.algorithm, mission, "--algorithm")
    cases = {c: mission.case(c) if mission.cases else None for c in (args.case, args.long_case)}
    known = {name for name, *_ in SCENARIOS}
    for name in args.only:
        if name not in known:
            raise ConfigError("--only", f"no scenario {name!r}; known: {', '.join(sorted(known))}")
    if args.runs < 1:
        raise ConfigError("--runs", "must be 1 or more")
    stop = threading.Event()
    stop_on_signals(stop, log, "stopping the current run and every process")
    with claim(args.out, "faults"):
        rows = _scenarios(args, mission, cases, stop)
    print(format_rows(rows))
    print(f"\nresults: {args.out / 'faults.md'}")
    return 130 if stop.is_set() else 0


def _scenarios(
    args: argparse.Namespace,
    mission: MissionFile,
    cases: dict[str, Case | None],
    stop: threading.Event,
) -> list[dict[str, Any]]:
    """Every scenario's runs in its own folder under the claimed ``--out``; the rows.

    Every scenario is planned and checked (starts, rows to resume) before the first runs,
    so a bad one is refused at once, not after the others have run.
    """
    planned = []
    for name, faults, clock, long_case in SCENARIOS:
        if args.only and name not in args.only:
            continue
        case_name = args.long_case if long_case else args.case
        case = cases[case_name]
        specs = [
            RunSpec(
                config=args.config.resolve(),
                case=case_name,
                run=index,
                seed=mission.mission.seed + index,
                algorithm=args.algorithm,
                robots=(case.robots if case else None) or mission.mission.robots,
                noise=args.noise or mission.source.noise,
                time_limit_s=mission.mission.time_limit_s,
                clock=clock,
                case_in_file=bool(mission.cases),
                faults=faults,
                record=clock == "realtime",  # the catch-up time is read from the recording
            )
            for index in range(args.runs)
        ]
        for spec in specs:
            check_room(spec, mission)
        out = args.out / name.replace(" ", "-").replace(":", "-").replace("@", "-at-")
        previous = read_results(out)
        resume(specs, previous, Fingerprints(), where=out / RESULTS, force=args.force)
        planned.append((name, case_name, specs, out, previous))
    rows = []
    for name, case_name, specs, out, previous in planned:
        if stop.is_set():
            break
        with claim(out, "faults"):  # a scenario's folder is the study's, not a run's
            results = campaign.execute(
                specs, mission, out, stop, results=previous, force=args.force
            )
        rows.append(scenario_row(name, case_name, results))
    write_text(args.out / "faults.json", json.dumps(rows, indent=2) + "\n")
    write_text(args.out / "faults.md", format_rows(rows) + "\n")
    return rows


# -- measures ------------------------------------------------------------------------------


def _stats(result: RunResult, robot: int) -> dict[str, Any]:
    try:
        data = json.loads((Path(str(result.dir)) / f"agent-{robot}.json").read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def forget_delays(result: RunResult) -> list[float]:
    """Per peer, mission seconds from a kill or stop of robot R to dropping R's plan."""
    delays = []
    for fault, applied in applied_process_faults(result.faults):
        if fault.action not in ("kill", "stop") or not isinstance(fault.target, int):
            continue
        robot = fault.target
        for peer in range(result.robots):
            if peer == robot:
                continue
            events = [
                t for r, t, _ in _stats(result, peer).get("peers_forgotten", []) if r == robot
            ]
            if events:
                delays.append(min(events) - applied["applied_t"])
    return delays


def catch_up_s(recording: Path, robot: int, after_wall: float) -> float | None:
    """Seconds from a restarted ``robot``'s liveliness token appearing (after
    ``after_wall``, epoch s) to its first plan holding as many observations as every
    peer held at that moment; None if it never did."""
    joined: int | None = None
    held: dict[int, int] = {}
    with recording.open("rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            topic = channel.topic
            if joined is None and message.log_time > after_wall * 1e9:
                alive = topic.endswith(f"/robot/{robot}/alive")
                if alive and json.loads(message.data).get("kind") == "put":
                    joined = message.log_time
                    continue
            if not topic.endswith("/plan"):
                continue
            plan = json.loads(message.data)
            if joined is None:
                if plan["robot"] != robot:
                    held[plan["robot"]] = plan["samples"]
            elif plan["robot"] == robot and plan["samples"] >= max(held.values(), default=0):
                return (message.log_time - joined) / 1e9
    return None


def scenario_row(name: str, case: str, results: Sequence[RunResult]) -> dict[str, Any]:
    times = [r.mission_time_s for r in results if r.success]
    forgets = [d for r in results for d in forget_delays(r)]
    catch_ups = []
    ends = []
    for result in results:
        for fault, applied in applied_process_faults(result.faults):
            if applied["applied_wall"] is None:
                continue
            if fault.action == "restart" and result.recording:
                value = catch_up_s(
                    Path(result.recording), int(fault.target), applied["applied_wall"]
                )
                catch_ups.append(value if value is not None else float("inf"))
            if fault.target == SIM_TARGET and result.ended_wall:
                ends.append(result.ended_wall - applied["applied_wall"])
    process_faults = [a for r in results for a in r.faults if a.get("at_s") is not None]
    return {
        "scenario": name,
        "case": case,
        "applied": sum(a["applied_t"] is not None for a in process_faults),
        "process_faults": len(process_faults),
        "faults": sum(len(r.faults) for r in results),
        "runs": len(results),
        "successes": sum(r.success for r in results),
        "outcomes": sorted({r.outcome for r in results}),
        "median_s": statistics.median(times) if times else None,
        "max_forget_s": max(forgets) if forgets else None,
        "max_catch_up_s": max(catch_ups) if catch_ups else None,
        "max_end_after_fault_s": max(ends) if ends else None,
        "tick_timeouts": sum(r.tick_timeouts for r in results),
        "wall_s": sum(r.wall_time_s for r in results),
    }


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def format_rows(rows: Sequence[dict[str, Any]]) -> str:
    lines = [
        "| scenario | case | applied | found | outcomes | median s "
        "| peers drop plan after (max, s) "
        "| restarted agent caught up after (max, s) | run ended after fault (max, s) "
        "| tick timeouts | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        total = row["process_faults"]
        network_only = "all" if row.get("faults") else "-"  # applied from the start, or none
        applied = f"{row['applied']}/{total}" if total else network_only
        lines.append(
            f"| {row['scenario']} | {row['case']} | {applied} "
            f"| {row['successes']}/{row['runs']} "
            f"| {', '.join(row['outcomes'])} "
            f"| {_cell(row['median_s'])} | {_cell(row['max_forget_s'])} "
            f"| {_cell(row['max_catch_up_s'])} | {_cell(row['max_end_after_fault_s'])} "
            f"| {row['tick_timeouts']} | {row['wall_s']:.0f} |"
        )
    return "\n".join(lines)
