"""``swarm-supervisor``: start, judge and end a mission on real (or fake) robots."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from bridges.supervisor.judge import MissionJudge
from bridges.supervisor.node import Supervisor
from swarm_agent import __version__
from swarm_agent.config import MissionFile, load_mission
from swarm_agent.console import LEVELS, console_main, setup_logging, stop_on_signals
from swarm_agent.errors import ConfigError
from swarm_agent.protocol import Keys
from swarm_agent.transport import DEFAULT_NAMESPACE, add_zenoh_arguments, zenoh_config

log = logging.getLogger("supervisor")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-supervisor",
        description=(
            "Supervise a lab mission: wait until every agent is up, tracked and sees its "
            "peers, start the mission, and end it when a robot comes within the success "
            "radius of the source (from tracked poses), at the time limit, or on Ctrl-C "
            "(aborted: every robot stops)."
        ),
    )
    parser.add_argument("--config", metavar="FILE", help="mission file (TOML)")
    parser.add_argument("--case", metavar="NAME", help="case whose source position is used")
    parser.add_argument("--source", metavar="X,Y", help="source position in metres (overrides)")
    parser.add_argument(
        "--robots",
        metavar="IDS",
        help="robot ids, e.g. 0,1,2,3 (default: [[lab.robots]], else 0..mission.robots-1)",
    )
    parser.add_argument(
        "--wait", type=float, default=120.0, metavar="S", help="give up after S s waiting"
    )
    parser.add_argument("--summary", metavar="FILE", type=Path, help="write the outcome as JSON")
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_zenoh_arguments(parser)
    return parser


def _floats(text: str, option: str, count: int) -> list[float]:
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        raise ConfigError(option, f"{text!r} is not {count} comma-separated numbers")
    return values


def resolve(args: argparse.Namespace) -> tuple[MissionFile, MissionJudge, str]:
    mission = load_mission(args.config) if args.config else MissionFile()
    case_name = ""
    source = mission.source.position
    if args.case:
        case = mission.case(args.case)
        source, case_name = case.source, case.name
    if args.source:
        x, y = _floats(args.source, "--source", 2)
        source = (x, y)
    if args.robots:
        parts = args.robots.split(",")
        if not all(part.strip().isdigit() for part in parts):
            raise ConfigError("--robots", f"{args.robots!r} is not a list of ids like 0,1,2")
        robots = [int(part) for part in parts]
    elif mission.lab.robots:
        robots = [robot.id for robot in mission.lab.robots]
    else:
        robots = list(range(mission.mission.robots))
    if len(set(robots)) != len(robots):
        raise ConfigError("--robots", f"ids repeat: {robots}")
    if args.wait <= 0:
        raise ConfigError("--wait", "must be positive")
    judge = MissionJudge(
        robots=robots,
        source=(float(source[0]), float(source[1])),
        success_radius_m=mission.mission.success_radius_m,
        time_limit_s=mission.mission.time_limit_s,
    )
    return mission, judge, case_name


@console_main("swarm-supervisor")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "supervisor")
    mission, judge, case_name = resolve(args)
    keys = Keys(args.namespace or DEFAULT_NAMESPACE)
    conf = zenoh_config(args)
    supervisor = Supervisor(
        judge,
        keys,
        wait_for_agents_s=args.wait,
        nominal_speed_mps=mission.agent.nominal_speed_mps,
        summary_path=args.summary,
        case_name=case_name,
    )
    stop_on_signals(supervisor.stop, log, "aborting the mission: every robot stops")
    return supervisor.run(conf)


if __name__ == "__main__":
    sys.exit(main())
