"""``swarm-sim``: the headless world that stands in for the lab's robots, mocap and source."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from sim.options import add_world_arguments, resolve_world
from sim.runtime import SimNode
from sim.world import World
from swarm_agent import __version__
from swarm_agent.config import Case, MissionFile, replace
from swarm_agent.console import (
    LEVELS,
    console_main,
    setup_logging,
    skip_exit_collections,
    stop_on_signals,
)
from swarm_agent.errors import ConfigError
from swarm_agent.faults import SIM_KEYS, add_net_fault_argument, link_faults_from
from swarm_agent.protocol import Keys
from swarm_agent.transport import DEFAULT_NAMESPACE, add_zenoh_arguments, zenoh_config

log = logging.getLogger("sim")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-sim",
        description=(
            "Simulate e-puck2 robots and an acoustic source on the lab's key expressions: "
            "poses as the mocap bridge publishes them, raw microphone packets as the e-puck "
            "bridge does; obey wheel commands; supervise the mission."
        ),
    )
    add_world_arguments(parser)
    parser.add_argument("--clock", choices=("lockstep", "realtime"), help="overrides sim.clock")
    parser.add_argument("--speedup", type=float, help="real-time factor for --clock realtime")
    parser.add_argument("--summary", metavar="FILE", type=Path, help="write the outcome as JSON")
    parser.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="NAME",
        help=(
            "also wait for the liveliness token swarm/NS/ready/NAME before starting (e.g. "
            "recorder: swarm-record --hold-start N), so it misses nothing (repeatable)"
        ),
    )
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_net_fault_argument(parser, SIM_KEYS)
    add_zenoh_arguments(parser)
    return parser


def resolve(args: argparse.Namespace) -> tuple[MissionFile, Case, int, int]:
    """Apply the command-line overrides: returns (mission, case, robots, seed)."""
    mission, case, robots, seed = resolve_world(args)
    sim = mission.sim
    if args.clock:
        sim = replace(sim, clock=args.clock)
    if args.speedup is not None:
        if args.speedup <= 0:
            raise ConfigError("--speedup", "must be positive")
        sim = replace(sim, speedup=args.speedup)
    return replace(mission, sim=sim), case, robots, seed


@console_main("swarm-sim")
def main(argv: list[str] | None = None) -> int:
    """The simulator's program; after a run the garbage collector stays off (see
    ``skip_exit_collections``): call it in a process of its own."""
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "sim")
    mission, case, robots, seed = resolve(args)
    keys = Keys(args.namespace or DEFAULT_NAMESPACE)
    conf = zenoh_config(args)
    try:
        world = World(mission, case, robots=robots, seed=seed)
    except ValueError as error:  # robots that cannot be placed apart
        raise ConfigError("robots", str(error)) from None
    link_faults = link_faults_from(args.net_fault, SIM_KEYS, seed=seed)
    node = SimNode(
        world,
        mission,
        keys,
        lockstep=mission.sim.clock == "lockstep",
        summary_path=args.summary,
        case_name=case.name,
        wait_for=tuple(args.wait_for),
        link_faults=link_faults,
    )

    stop_on_signals(node.stop, log, "stopping every robot and ending the mission")
    code = node.run(conf)
    # Every robot is stopped, the final state sent and the summary written: the harness
    # gives this process the same grace as the agents, and the exit's garbage
    # collections were most of the time it took on a loaded machine.
    skip_exit_collections()
    return code


if __name__ == "__main__":
    sys.exit(main())
