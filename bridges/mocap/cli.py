"""``swarm-mocap-bridge``: motion-capture rigid bodies as robot poses on Zenoh."""

from __future__ import annotations

import argparse
import logging
import math
import re
import sys
from dataclasses import dataclass, field

from bridges.mocap.faults import FaultFilter, Occlusion, parse_fault
from bridges.mocap.reader import (
    MOCAP_EXTRA,
    FatalReaderError,
    ReaderSpec,
    ReaderSupervisor,
    client_installed,
    where,
)
from swarm_agent import __version__
from swarm_agent.config import MOCAP_SYSTEMS, MocapSettings, load_mission
from swarm_agent.console import LEVELS, console_main, setup_logging, stop_on_signals
from swarm_agent.errors import ConfigError
from swarm_agent.protocol import Keys
from swarm_agent.transport import DEFAULT_NAMESPACE, add_zenoh_arguments, zenoh_config

PROG = "swarm-mocap-bridge"
log = logging.getLogger("mocap")

_BODY_RE = re.compile(r"^(?P<name>[^=\s]+)=(?P<id>\d{1,4})$")
_MOCK_BODY_RE = re.compile(r"(?P<name>[^\s;(]+)\((?P<values>[^)]*)\)")
MOCK_GRID_SPACING_M = 0.3
MOCK_GRID_COLUMNS = 3
MOCK_SEPARATOR = ";"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Read rigid bodies from a motion-capture system (Vicon, OptiTrack, Qualisys, "
            "VRPN, NOKOV, or a mock) and publish each mapped body as a robot's planar pose "
            "on swarm/NS/robot/ID/pose, with its tracking state on swarm/NS/robot/ID/tracking."
        ),
    )
    parser.add_argument("--config", metavar="FILE", help="mission file: [lab] robots and mocap")
    parser.add_argument(
        "--system", choices=MOCAP_SYSTEMS, help="motion-capture system (default: file, vicon)"
    )
    parser.add_argument("--host", help="address of the motion-capture server (not for mock)")
    parser.add_argument(
        "--body",
        action="append",
        default=[],
        metavar="NAME=ID",
        help="map rigid body NAME to robot ID (repeatable; replaces the file's lab.robots)",
    )
    parser.add_argument(
        "--mock-bodies",
        metavar="SPEC",
        help="--system mock: 'name(x,y,z,qw,qx,qy,qz) ...' (default: the mapped bodies on a "
        "grid, identity rotation)",
    )
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="occlude:NAME@START[+DURATION]",
        help="hide body NAME from START s after the first frame, for DURATION s or for good "
        "(repeatable; for dry runs and tests)",
    )
    parser.add_argument("--lost-after", type=float, metavar="S", help="lost after S s unseen")
    parser.add_argument("--connect-timeout", type=float, metavar="S", help="give up a connect")
    parser.add_argument("--frame-timeout", type=float, metavar="S", help="reconnect after S s")
    parser.add_argument("--backoff-max", type=float, metavar="S", help="longest retry delay")
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_zenoh_arguments(parser)
    return parser


@dataclass(frozen=True)
class BridgeSettings:
    """Everything the bridge needs, file and command line merged."""

    system: str
    host: str
    bodies: dict[str, int]
    mocap: MocapSettings
    occlusions: list[Occlusion] = field(default_factory=list)
    mock_bodies: str = ""

    def reader_spec(self) -> ReaderSpec:
        if self.system == "mock":
            return ReaderSpec(self.system, {"rigid_bodies": self.mock_bodies})
        return ReaderSpec(self.system, {"hostname": self.host})


def parse_body(text: str) -> tuple[str, int]:
    match = _BODY_RE.match(text.strip())
    if not match:
        raise ConfigError("--body", f"{text!r} is not NAME=ID (ID a robot id 0..9999)")
    return match.group("name"), int(match.group("id"))


def parse_mock_bodies(text: str) -> str:
    """Check a mock spec (``name(x,y,z,qw,qx,qy,qz) ...``, bodies separated by spaces or
    ``;``) and return it as the mock backend parses it: motioncapture 1.1 reads only the
    first body of a space-separated list, and needs ``;`` between bodies."""
    found = list(_MOCK_BODY_RE.finditer(text))
    leftover = _MOCK_BODY_RE.sub("", text).replace(";", " ").strip()
    if not found or leftover:
        raise ConfigError("--mock-bodies", f"{text!r} is not 'name(x,y,z,qw,qx,qy,qz) ...'")
    parts = []
    for match in found:
        try:
            values = [float(v) for v in match.group("values").split(",")]
        except ValueError:
            values = []
        if len(values) != 7 or not all(math.isfinite(v) for v in values):
            raise ConfigError(
                "--mock-bodies", f"{match.group(0)!r}: expected 7 numbers x,y,z,qw,qx,qy,qz"
            )
        parts.append(f"{match.group('name')}({','.join(repr(v) for v in values)})")
    return MOCK_SEPARATOR.join(parts)


def mock_grid(names: list[str]) -> str:
    """One mock body per name, on a small grid, z = 0, identity rotation."""
    parts = []
    for index, name in enumerate(names):
        x = (index % MOCK_GRID_COLUMNS) * MOCK_GRID_SPACING_M
        y = (index // MOCK_GRID_COLUMNS) * MOCK_GRID_SPACING_M
        parts.append(f"{name}({x!r},{y!r},0.0,1.0,0.0,0.0,0.0)")
    return MOCK_SEPARATOR.join(parts)


def _positive(option: str, value: float | None, default: float) -> float:
    if value is None:
        return default
    if not math.isfinite(value) or value <= 0:
        raise ConfigError(option, f"must be a positive number of seconds, got {value}")
    return value


def resolve(args: argparse.Namespace) -> BridgeSettings:
    """Merge the mission file and the command line (which wins); every problem is a
    ``ConfigError`` naming the option."""
    lab = load_mission(args.config).lab if args.config else None
    file_mocap = lab.mocap if lab is not None else MocapSettings()
    system = args.system or file_mocap.system
    host = args.host if args.host is not None else file_mocap.host
    if system != "mock" and not host.strip():
        raise ConfigError("--host", f"the {system} server's address is needed (or lab.mocap.host)")
    mocap = MocapSettings(
        system=system,
        host=host,
        lost_after_s=_positive("--lost-after", args.lost_after, file_mocap.lost_after_s),
        connect_timeout_s=_positive(
            "--connect-timeout", args.connect_timeout, file_mocap.connect_timeout_s
        ),
        frame_timeout_s=_positive(
            "--frame-timeout", args.frame_timeout, file_mocap.frame_timeout_s
        ),
        backoff_max_s=_positive("--backoff-max", args.backoff_max, file_mocap.backoff_max_s),
    )
    bodies: dict[str, int] = {}
    if args.body:
        for text in args.body:
            name, robot = parse_body(text)
            if name in bodies:
                raise ConfigError("--body", f"body {name!r} is mapped twice")
            if robot in bodies.values():
                raise ConfigError("--body", f"robot id {robot} is mapped twice")
            bodies[name] = robot
    elif lab is not None:
        bodies = {robot.body_name: robot.id for robot in lab.robots}
    if not bodies:
        raise ConfigError("--body", "no bodies to track: give --body NAME=ID or [[lab.robots]]")
    occlusions = []
    for text in args.fault:
        try:
            occlusion = parse_fault(text)
        except ValueError as error:
            raise ConfigError("--fault", str(error)) from None
        if occlusion.name not in bodies:
            known = ", ".join(sorted(bodies))
            raise ConfigError("--fault", f"body {occlusion.name!r} is not mapped (bodies: {known})")
        occlusions.append(occlusion)
    mock_bodies = ""
    if args.mock_bodies is not None:
        if system != "mock":
            raise ConfigError("--mock-bodies", "only with --system mock")
        mock_bodies = parse_mock_bodies(args.mock_bodies)
    elif system == "mock":
        mock_bodies = mock_grid(list(bodies))
    return BridgeSettings(system, host, bodies, mocap, occlusions, mock_bodies)


@console_main(PROG)
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "mocap")
    settings = resolve(args)
    if not client_installed():  # every system, mock too, is libmotioncapture's
        raise ConfigError(f"--system {settings.system}", f"needs the mocap extra: {MOCAP_EXTRA}")
    keys = Keys(args.namespace or DEFAULT_NAMESPACE)
    conf = zenoh_config(args)
    from bridges.mocap.node import MocapNode  # noqa: PLC0415 - the node is the heavy part

    mocap = settings.mocap
    supervisor = ReaderSupervisor(
        settings.reader_spec(),
        where=where(settings.system, settings.host),
        connect_timeout_s=mocap.connect_timeout_s,
        frame_timeout_s=mocap.frame_timeout_s,
        backoff_max_s=mocap.backoff_max_s,
    )
    node = MocapNode(
        keys,
        settings.bodies,
        supervisor,
        lost_after_s=mocap.lost_after_s,
        faults=FaultFilter(settings.occlusions),
    )
    stop_on_signals(node.stop, log, "stopping the reader and leaving")
    try:
        return node.run(conf)
    except FatalReaderError as error:
        raise ConfigError("--system", f"{settings.system}: {error}") from None


if __name__ == "__main__":
    sys.exit(main())
