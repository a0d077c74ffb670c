"""``swarm-record``: every message of a mission namespace into one MCAP file."""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from pathlib import Path

from sim.recording.foxglove_channels import Scene
from sim.recording.recorder import Recorder
from sim.recording.writer import RecordingWriter
from swarm_agent import __version__
from swarm_agent.config import load_resolved
from swarm_agent.console import (
    LEVELS,
    console_main,
    describe_os_error,
    setup_logging,
    stop_on_signals,
)
from swarm_agent.errors import ConfigError
from swarm_agent.protocol import DropCounter, Keys
from swarm_agent.transport import DEFAULT_NAMESPACE, add_zenoh_arguments, zenoh_config

log = logging.getLogger("record")

EXIT_AFTER_END_S = 0.5
RESOLVED_FILE = "mission.json"  # what swarm-mission run writes into each run's folder


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-record",
        description=(
            "Record every message of a mission namespace (swarm/NS/**) and the robots' "
            "liveliness into an MCAP file, as JSON with a JSON Schema per topic, and "
            "the robots, their plans and beliefs in Foxglove's own schemas "
            "(Foxglove opens it; swarm-mission replay summarises and plots it)."
        ),
    )
    parser.add_argument("--out", type=Path, required=True, metavar="FILE", help="MCAP file")
    parser.add_argument(
        "--mission",
        type=Path,
        metavar="FILE",
        help=(
            "a run's resolved mission (JSON): the arena, source and success radius of the "
            f"Foxglove scene; default: {RESOLVED_FILE} next to --out if there is one"
        ),
    )
    parser.add_argument(
        "--exit-on-end",
        action="store_true",
        help=f"stop {EXIT_AFTER_END_S} s after the mission reaches found, timeout or aborted",
    )
    parser.add_argument(
        "--hold-start",
        type=int,
        default=0,
        metavar="N",
        help=(
            "declare the liveliness token swarm/NS/ready/recorder once commands from robots "
            "0..N-1 arrive; swarm-sim --wait-for recorder starts the mission only then"
        ),
    )
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_zenoh_arguments(parser)
    return parser


@console_main("swarm-record")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "record")
    if not 0 <= args.hold_start <= 64:
        raise ConfigError("--hold-start", "must be between 0 and 64")
    namespace = args.namespace or DEFAULT_NAMESPACE
    keys = Keys(namespace)
    conf = zenoh_config(args)
    # Others link to the recorder (their gossip, or --connect); it does not dial them
    # too: two links opened at once between the same peers are resolved by dropping
    # one, and messages sent meanwhile were missing from recordings.
    conf.insert_json5("scouting/gossip/autoconnect", '{"router": [], "peer": ["router"]}')
    scene = _scene(args.mission, args.out)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        stream = args.out.open("wb")
    except OSError as error:
        raise ConfigError("--out", describe_os_error(error)) from None
    stop = threading.Event()
    stop_on_signals(stop, log, "finishing the recording")

    def on_final(phase: str) -> None:
        if args.exit_on_end:
            log.info("mission %s: stopping in %.1f s", phase, EXIT_AFTER_END_S)
            timer = threading.Timer(EXIT_AFTER_END_S, stop.set)
            timer.daemon = True
            timer.start()

    drops = DropCounter(log)
    metadata = {"namespace": namespace, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    with stream:
        writer = RecordingWriter(stream, drops=drops, metadata=metadata, scene=scene)
        recorder = Recorder(keys, writer, on_final=on_final, hold_start=args.hold_start)
        recorder.run(conf, stop, str(args.out))
    log.info(
        "%d messages on %d channels, %d malformed messages dropped, largest backlog %d; "
        "%d Foxglove messages on %d channels -> %s",
        writer.messages, writer.channels, drops.total, recorder.max_backlog,
        writer.foxglove_messages, len(writer.foxglove_counts), args.out,
    )  # fmt: skip
    return 0


def _scene(mission: Path | None, out: Path) -> Scene:
    """The Foxglove scene's world from ``--mission``, else from the run folder's resolved
    mission, else none (the arena then comes from the first belief)."""
    if mission is not None:
        return Scene.of(load_resolved(mission))  # a bad file is the user's error: exit 2
    path = out.parent / RESOLVED_FILE
    if not path.is_file():
        log.info("no %s next to %s: the Foxglove scene has no source", RESOLVED_FILE, out)
        return Scene()
    try:
        scene = Scene.of(load_resolved(path))
    except ConfigError as error:
        log.warning("the Foxglove scene has no source: %s", error)
        return Scene()
    log.info("the Foxglove scene's arena, source and success circle are from %s", path)
    return scene


if __name__ == "__main__":
    sys.exit(main())
