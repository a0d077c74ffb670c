"""The options that choose a world, shared by ``swarm-sim`` and ``swarm-fake-epuck``.

One implementation, so that ``--config``, ``--case``, ``--robots``, ``--seed`` and
``--noise`` mean the same world in the simulator and in the fake robots.
"""

from __future__ import annotations

import argparse

from swarm_agent.config import (
    NOISE_VARIANTS,
    Case,
    MissionFile,
    load_mission,
    replace,
    resolved_instead_of,
)
from swarm_agent.errors import ConfigError


def add_world_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that choose a world; ``swarm-sim`` and ``swarm-fake-epuck`` share them."""
    parser.add_argument("--config", metavar="FILE", help="mission file (TOML)")
    add_resolved_argument(parser)
    parser.add_argument(
        "--case", metavar="NAME", help="case of the mission file to run (default: first)"
    )
    parser.add_argument("--robots", type=int, help="number of robots (overrides the file)")
    parser.add_argument("--seed", type=int, help="world seed (overrides the file)")
    parser.add_argument(
        "--noise", choices=NOISE_VARIANTS, help="noise variant (overrides the file)"
    )


def add_resolved_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--mission",
        metavar="FILE",
        help=(
            "a run's resolved mission (JSON, written by swarm-mission into the run folder): "
            "the mission, case, team and seed with every override applied; replaces --config, "
            "--case, --robots, --seed, --noise (and --algorithm for an agent)"
        ),
    )


def resolve_world(args: argparse.Namespace) -> tuple[MissionFile, Case, int, int]:
    """Apply the options of ``add_world_arguments``: returns (mission, case, robots, seed)."""
    if args.mission:
        flags = ("config", "case", "robots", "seed", "noise")
        resolved = resolved_instead_of(args.mission, {n: getattr(args, n) for n in flags})
        return resolved.mission, resolved.case, resolved.robots, resolved.seed
    mission = load_mission(args.config) if args.config else MissionFile()
    if args.case:
        case = mission.case(args.case)
    elif mission.cases:
        case = mission.cases[0]
    else:
        case = Case(name="default", start=(0.0, 0.0), source=mission.source.position)
    robots = args.robots if args.robots is not None else case.robots or mission.mission.robots
    if not 1 <= robots <= 64:
        raise ConfigError("--robots", "must be between 1 and 64")
    if args.noise:
        mission = replace(mission, source=replace(mission.source, noise=args.noise))
    seed = mission.mission.seed if args.seed is None else args.seed
    return mission, case, robots, seed
