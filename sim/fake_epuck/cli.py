"""``swarm-fake-epuck``: fake e-puck2 robots on TCP ports, for lab dry runs and bridge tests."""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from pathlib import Path

from sim.fake_epuck.robot import Fault, parse_fault
from sim.fake_epuck.server import FakeFleet, PosePublisher
from sim.options import add_world_arguments, resolve_world
from sim.world import World
from swarm_agent import __version__
from swarm_agent.console import (
    LEVELS,
    console_main,
    setup_logging,
    stop_on_signals,
    wait_for_stop,
)
from swarm_agent.errors import ConfigError
from swarm_agent.protocol import Keys
from swarm_agent.transport import (
    DEFAULT_NAMESPACE,
    add_zenoh_arguments,
    open_session,
    zenoh_config,
)

log = logging.getLogger("fake-epuck")

DEFAULT_BASE_PORT = 10000


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-fake-epuck",
        description=(
            "Simulated e-puck2 robots that speak the real WiFi protocol: robot k listens on "
            "BASE-PORT + k, obeys 21-byte commands and answers with sensor blocks whose "
            "microphones hear the simulated source. Wheels keep their last speeds when a "
            "client disconnects, as on the real robot."
        ),
    )
    add_world_arguments(parser)
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument(
        "--base-port",
        type=int,
        default=DEFAULT_BASE_PORT,
        metavar="P",
        help=f"robot k listens on P + k (default {DEFAULT_BASE_PORT}; the robots use 1000)",
    )
    parser.add_argument(
        "--robot",
        action="append",
        default=[],
        metavar="ID=PORT",
        help="serve robot ID on PORT (repeatable; replaces --base-port, serves only these)",
    )
    parser.add_argument("--rate-hz", type=float, default=100.0, help="physics rate, wall time")
    parser.add_argument(
        "--publish-poses",
        action="store_true",
        help="publish every robot's true pose on Zenoh, as the mocap bridge would",
    )
    parser.add_argument("--pose-hz", type=float, default=100.0, help="pose rate")
    parser.add_argument(
        "--trace", metavar="FILE", type=Path, help="CSV: one line per command received"
    )
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:ROBOT@START[+DURATION]",
        help=(
            "misbehave from START s after start for DURATION s (default: until exit); KIND "
            "garbage, truncate, silent or close (repeatable)"
        ),
    )
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_zenoh_arguments(parser)
    return parser


def parse_robot_ports(values: list[str]) -> dict[int, int]:
    """``--robot ID=PORT`` values as {id: port}; a bad one names ``--robot``."""
    ports: dict[int, int] = {}
    for value in values:
        robot_text, sep, port_text = value.partition("=")
        try:
            robot, port = int(robot_text), int(port_text)
        except ValueError:
            robot, port = -1, -1
        if not sep or robot < 0 or not 0 <= port <= 65535:
            raise ConfigError("--robot", f"{value!r} is not ID=PORT (ID >= 0, PORT 0..65535)")
        if robot in ports:
            raise ConfigError("--robot", f"robot {robot} is given twice")
        ports[robot] = port
    if len(set(p for p in ports.values() if p)) != len([p for p in ports.values() if p]):
        raise ConfigError("--robot", "two robots on one port")
    return ports


def robot_ports(args: argparse.Namespace, robots: int) -> dict[int, int]:
    """Which robot listens on which port."""
    if args.robot:
        ports = parse_robot_ports(args.robot)
        outside = sorted(robot for robot in ports if robot >= robots)
        if outside:
            raise ConfigError(
                "--robot", f"robot {outside[0]} is not in a world of {robots} robots (--robots)"
            )
        return ports
    if not 1 <= args.base_port <= 65535 - (robots - 1):
        raise ConfigError("--base-port", f"{robots} robots need ports 1..65535")
    return {robot: args.base_port + robot for robot in range(robots)}


def check_faults(faults: list[Fault], ports: dict[int, int]) -> None:
    for fault in faults:
        if fault.robot not in ports:
            raise ConfigError("--fault", f"robot {fault.robot} is not served here")


@console_main("swarm-fake-epuck")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "fake-epuck")
    mission, case, robots, seed = resolve_world(args)
    if args.robot and args.robots is None:
        # Robots named by --robot exist in the world even if the file has fewer.
        ids = parse_robot_ports(args.robot)
        robots = max(robots, max(ids) + 1)
        if robots > 64:
            raise ConfigError("--robot", "robot ids must be below 64")
    ports = robot_ports(args, robots)
    faults = [parse_fault(text) for text in args.fault]
    check_faults(faults, ports)
    if args.rate_hz <= 0:
        raise ConfigError("--rate-hz", "must be positive")
    if args.pose_hz <= 0:
        raise ConfigError("--pose-hz", "must be positive")
    keys = Keys(args.namespace or DEFAULT_NAMESPACE)
    conf = zenoh_config(args) if args.publish_poses else None
    try:
        world = World(mission, case, robots=robots, seed=seed, judge=False)
    except ValueError as error:  # robots that cannot start apart
        raise ConfigError("--robots", str(error)) from None
    fleet = FakeFleet(
        world, ports, host=args.host, faults=faults, rate_hz=args.rate_hz, trace=args.trace
    )
    fleet.start()
    stop = threading.Event()
    stop_on_signals(stop, log, "closing every robot's server")
    session = None
    publisher = None
    try:
        if conf is not None:
            session = open_session(conf)
            publisher = PosePublisher(fleet, session, keys, rate_hz=args.pose_hz).start()
            log.info("publishing %d poses on %s at %g Hz", len(ports), keys.pose("*"), args.pose_hz)
        log.info(
            "%d fake e-puck2 robots up; case %s, source at (%.2f, %.2f)",
            len(ports),
            case.name,
            *world.source,
        )
        wait_for_stop(stop)
    finally:
        if publisher is not None:
            publisher.stop()
        fleet.stop()
        if session is not None:
            session.close()
    log.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
