"""``swarm-epuck-bridge``: e-puck2 robots over WiFi on the lab's Zenoh keys."""

from __future__ import annotations

import argparse
import logging
import sys

from bridges.epuck.node import EpuckBridge
from swarm_agent import __version__
from swarm_agent.config import EpuckBridgeSettings, LabRobot, MissionFile, load_mission, replace
from swarm_agent.console import LEVELS, console_main, setup_logging, stop_on_signals
from swarm_agent.errors import ConfigError
from swarm_agent.geofence import Geofence
from swarm_agent.protocol import Keys
from swarm_agent.transport import DEFAULT_NAMESPACE, add_zenoh_arguments, zenoh_config

log = logging.getLogger("epuck_bridge")

DEFAULT_PORT = 1000


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-epuck-bridge",
        description=(
            "Drive e-puck2 robots over their WiFi protocol: publish their microphones, "
            "battery and proximity sensors, and turn each agent's cmd into wheel speeds. "
            "Motors stop when an agent's commands stop (cmd timeout), when its agent leaves, "
            "when the mission is not running, and when this bridge is stopped. A geofence "
            "(the [arena] plus arena.geofence_margin_m) cuts any command that would drive "
            "a robot out of it, at the robot's pose on robot/ID/pose; a robot without a "
            "fresh pose stops."
        ),
    )
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="mission file: robots from [[lab.robots]], [lab.epuck], the fence from [arena]",
    )
    parser.add_argument(
        "--robot",
        action="append",
        default=[],
        metavar="ID=HOST[:PORT]",
        help=f"a robot to bridge (repeatable; replaces the file's list; port {DEFAULT_PORT})",
    )
    parser.add_argument("--poll-hz", type=float, help="sensor poll rate per robot (default 50)")
    parser.add_argument(
        "--cmd-timeout", type=float, metavar="S", help="stop a robot after S s without cmd (0.5)"
    )
    parser.add_argument(
        "--mission-timeout",
        type=float,
        metavar="S",
        help="stop every robot after S s without a mission state (2.0)",
    )
    parser.add_argument(
        "--no-geofence",
        action="store_true",
        help="do not fence commands, and drive without poses (a bench test without mocap)",
    )
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_zenoh_arguments(parser)
    return parser


def parse_robot(text: str) -> LabRobot:
    """``ID=HOST[:PORT]`` as a ``LabRobot``; a bad value is a ConfigError naming --robot."""
    ident, sep, address = text.partition("=")
    if not sep or not ident.strip().isdigit() or not address:
        raise ConfigError("--robot", f"{text!r} is not ID=HOST[:PORT]")
    host, _, port_text = address.rpartition(":") if ":" in address else (address, "", "")
    port = DEFAULT_PORT
    if port_text:
        if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
            raise ConfigError("--robot", f"{text!r}: port must be 1..65535")
        port = int(port_text)
    return LabRobot(id=int(ident), host=host, port=port)


def resolve(
    args: argparse.Namespace,
) -> tuple[list[LabRobot], EpuckBridgeSettings, Geofence | None]:
    """Robots, settings and the fence (None: none) from the file and the flags.

    Without ``--config`` the fence is that of the default ``[arena]`` (the paper's 2 m x
    2 m): the geofence is on unless ``--no-geofence`` or ``lab.epuck.geofence = false``.
    """
    mission = load_mission(args.config) if args.config else MissionFile()
    robots = [parse_robot(text) for text in args.robot] or list(mission.lab.robots)
    if not robots:
        raise ConfigError("--robot", "no robots: give --robot ID=HOST or [[lab.robots]] in a file")
    ids = [robot.id for robot in robots]
    if len(ids) != len(set(ids)):
        raise ConfigError("--robot", f"robot ids repeat: {ids}")
    settings = mission.lab.epuck
    for option, field in (
        ("poll_hz", "poll_hz"),
        ("cmd_timeout", "cmd_timeout_s"),
        ("mission_timeout", "mission_timeout_s"),
    ):
        value = getattr(args, option)
        if value is not None:
            if value <= 0:
                raise ConfigError(f"--{option.replace('_', '-')}", "must be positive")
            settings = replace(settings, **{field: value})
    if args.no_geofence:
        settings = replace(settings, geofence=False)
    fence = Geofence.around(mission.arena) if settings.geofence else None
    return robots, settings, fence


@console_main("swarm-epuck-bridge")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "epuck-bridge")
    robots, settings, fence = resolve(args)
    keys = Keys(args.namespace or DEFAULT_NAMESPACE)
    conf = zenoh_config(args)
    bridge = EpuckBridge(robots, keys, settings, fence=fence)
    stop_on_signals(bridge.stop, log, "zeroing every robot's motors, then closing the links")
    return bridge.run(conf)


if __name__ == "__main__":
    sys.exit(main())
