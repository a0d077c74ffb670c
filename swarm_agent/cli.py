"""``swarm-agent --id N``: one robot's agent process."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from threadpoolctl import threadpool_limits

from swarm_agent import __version__
from swarm_agent.algorithms import registry
from swarm_agent.algorithms.check import check_algorithm
from swarm_agent.config import MissionFile, load_mission, resolved_instead_of
from swarm_agent.console import (
    LEVELS,
    console_main,
    setup_logging,
    skip_exit_collections,
    stop_on_signals,
)
from swarm_agent.core import build_core
from swarm_agent.errors import ConfigError, UnknownAlgorithmError
from swarm_agent.faults import AGENT_KEYS, add_net_fault_argument, link_faults_from
from swarm_agent.protocol import Keys
from swarm_agent.runtime import AgentNode
from swarm_agent.transport import DEFAULT_NAMESPACE, add_zenoh_arguments, zenoh_config

log = logging.getLogger("swarm_agent")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-agent",
        description=(
            "Run the search agent of one robot. It finds its peers over Zenoh, reads the "
            "robot's pose and microphones, drives it to waypoints chosen by a search "
            "algorithm, and shares what it senses."
        ),
    )
    parser.add_argument("--id", type=int, required=False, help="robot id (0, 1, ...)")
    parser.add_argument("--config", metavar="FILE", help="mission file (TOML)")
    parser.add_argument(
        "--mission",
        metavar="FILE",
        help=(
            "a run's resolved mission (JSON, written by swarm-mission into the run folder); "
            "replaces --config, --algorithm, --seed and --robots"
        ),
    )
    parser.add_argument("--algorithm", metavar="NAME", help="search algorithm (overrides the file)")
    parser.add_argument("--seed", type=int, default=None, help="seed of this robot's RNG")
    parser.add_argument("--robots", type=int, default=None, help="team size (overrides the file)")
    parser.add_argument(
        "--clock",
        choices=("sim", "wall"),
        default="sim",
        help="follow swarm-sim's clock (sim, default) or the wall clock (wall: the lab)",
    )
    parser.add_argument(
        "--exit-on-end",
        action="store_true",
        help="exit when the mission is found, timed out or aborted",
    )
    parser.add_argument("--stats", metavar="FILE", type=Path, help="write counters as JSON at exit")
    parser.add_argument("--list-algorithms", action="store_true", help="list installed algorithms")
    parser.add_argument(
        "--check-algorithm",
        metavar="NAME",
        help=(
            "check an installed algorithm against the contract of docs/algorithms.md in a "
            "short synthetic mission (with --config: its arena, agent settings and "
            "[algorithms.NAME]); exit 1 if it breaks a promise"
        ),
    )
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_net_fault_argument(parser, AGENT_KEYS)
    add_zenoh_arguments(parser)
    return parser


def _mission_of(args: argparse.Namespace) -> tuple[MissionFile, str, int, int | None]:
    """(mission, algorithm, seed, robots) from ``--mission`` or the mission file and flags."""
    if args.mission:
        flags = ("config", "algorithm", "seed", "robots")
        resolved = resolved_instead_of(args.mission, {n: getattr(args, n) for n in flags})
        return resolved.mission, resolved.algorithm, resolved.seed, resolved.robots
    mission = load_mission(args.config) if args.config else MissionFile()
    algorithm_name = args.algorithm or mission.mission.algorithm
    seed = mission.mission.seed if args.seed is None else args.seed
    return mission, algorithm_name, seed, args.robots


@console_main("swarm-agent")
def main(argv: list[str] | None = None) -> int:
    """The agent's program; after a run the garbage collector stays off (see
    ``skip_exit_collections``): call it in a process of its own."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list_algorithms:
        for name, cls in sorted(registry.available().items()):
            print(f"{name:16s} {cls.__module__}.{cls.__qualname__}")
        return 0
    if args.check_algorithm:
        mission = load_mission(args.config) if args.config else None
        try:
            report = check_algorithm(args.check_algorithm, mission=mission)
        except UnknownAlgorithmError as error:
            raise ConfigError("--check-algorithm", error.problem) from None
        print("\n".join(report.lines()))
        return 0 if report.ok else 1
    if args.id is None:
        parser.error("--id is required")
    setup_logging(args.log_level, f"robot-{args.id}")
    if args.id < 0:
        raise ConfigError("--id", "must be 0 or more")
    if args.seed is not None and args.seed < 0:
        raise ConfigError("--seed", "must be 0 or more")
    if args.robots is not None and not 1 <= args.robots <= 64:
        raise ConfigError("--robots", "must be between 1 and 64")
    mission, algorithm_name, seed, robots = _mission_of(args)
    try:
        core = build_core(
            args.id,
            mission,
            algorithm_name,
            seed,
            simulated_clock=args.clock == "sim",
            robots=robots,
        )
    except ValueError as error:  # what the algorithm's constructor refuses
        raise ConfigError(f"algorithms.{algorithm_name}", str(error)) from None
    keys = Keys(args.namespace or DEFAULT_NAMESPACE)
    conf = zenoh_config(args)
    link_faults = link_faults_from(args.net_fault, AGENT_KEYS, seed=seed * 1000 + args.id)
    node = AgentNode(
        core,
        keys,
        simulated_clock=args.clock == "sim",
        exit_on_end=args.exit_on_end,
        stats_path=args.stats,
        link_faults=link_faults,
    )

    stop_on_signals(node.stop, log, "stopping the robot and leaving")
    with threadpool_limits(limits=1):
        code = node.run(conf)
    # The robot is stopped, the session closed and the stats written: only the exit is
    # left, and its garbage collections were most of it on a loaded machine.
    skip_exit_collections()
    return code


if __name__ == "__main__":
    sys.exit(main())
