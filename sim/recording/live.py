"""``swarm-view``: a mission namespace live in Foxglove, on its WebSocket protocol.

The same channels as a recording (``docs/recordings.md``): the Zenoh side is
``swarm-record``'s ``Recorder`` (its queue and writer thread) and the conversion its
``RecordingWriter``, written to a foxglove-sdk server instead of a file
(``live_sink``). So a layout made for recordings (docs/foxglove-layout.json) fits the
live view too.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import re
import sys
import threading
from pathlib import Path

import foxglove
from foxglove import Context

from sim.recording.foxglove_channels import Scene
from sim.recording.live_sink import ChannelSink, LatestOnSubscribe, LiveWriter
from sim.recording.recorder import Recorder
from swarm_agent import __version__
from swarm_agent.config import load_resolved
from swarm_agent.console import LEVELS, console_main, setup_logging, stop_on_signals
from swarm_agent.errors import ConfigError
from swarm_agent.protocol import DropCounter, Keys
from swarm_agent.transport import DEFAULT_NAMESPACE, add_zenoh_arguments, zenoh_config

log = logging.getLogger("view")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765  # Foxglove's default for a WebSocket connection


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-view",
        description=(
            "Serve a mission namespace (swarm/NS/**) live on Foxglove's WebSocket protocol, "
            "with the channels a recording has: every key as JSON with its JSON Schema, and "
            "the robots, their plans and beliefs in Foxglove's own schemas. In Foxglove: "
            "Open connection, Foxglove WebSocket, ws://HOST:PORT."
        ),
    )
    parser.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help=(
            f"address to serve on (default {DEFAULT_HOST}: this host only). 0.0.0.0 "
            "exposes the swarm's data, unencrypted and to anybody, to the whole LAN"
        ),
    )
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"TCP port of the WebSocket server (default {DEFAULT_PORT}; 0: any free one)",
    )
    parser.add_argument(
        "--mission",
        type=Path,
        metavar="FILE",
        help=(
            "a run's resolved mission (JSON, the mission.json of a run folder): the arena, "
            "source and success radius of the Foxglove scene; without it the scene has no "
            "source and its arena is the first belief's bounds"
        ),
    )
    parser.add_argument("--log-level", choices=LEVELS, default="info")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_zenoh_arguments(parser)
    return parser


@console_main("swarm-view")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "view")
    if not 0 <= args.port <= 65535:
        raise ConfigError("--port", f"{args.port} is not a TCP port")
    namespace = args.namespace or DEFAULT_NAMESPACE
    keys = Keys(namespace)
    conf = zenoh_config(args)
    # As swarm-record: others link to it, it does not dial them too (two links opened at
    # once between the same peers are resolved by dropping one, and messages with it).
    conf.insert_json5("scouting/gossip/autoconnect", '{"router": [], "peer": ["router"]}')
    scene = Scene.of(load_resolved(args.mission)) if args.mission else Scene()
    context = Context()
    sink = ChannelSink(context)
    server = serve(args.host, args.port, context, LatestOnSubscribe(sink), namespace)
    url = f"ws://{_url_host(args.host)}:{server.port}"
    stop = threading.Event()
    stop_on_signals(stop, log, "stopping the live view")
    drops = DropCounter(log)
    writer = LiveWriter(sink, namespace=namespace, drops=drops, scene=scene)
    log.info("serving %s on %s (Foxglove: Open connection, Foxglove WebSocket)",
             keys.everything, url)  # fmt: skip
    try:
        Recorder(keys, writer).run(conf, stop, url)
    finally:
        server.stop()
    log.info(
        "%d messages on %d channels, %d malformed messages dropped; %d Foxglove messages "
        "on %d channels; %d latest messages sent again to new subscribers",
        writer.messages, writer.channels, drops.total, writer.foxglove_messages,
        len(writer.foxglove_counts), sink.resent,
    )  # fmt: skip
    return 0


def serve(
    host: str, port: int, context: Context, listener: LatestOnSubscribe, namespace: str
) -> foxglove.WebSocketServer:
    """Start the server; a port in use or an address not of this host is one line."""
    try:
        server = foxglove.start_server(
            name=f"swarm-search {namespace}", host=host, port=port, context=context,
            server_listener=listener,
        )  # fmt: skip
    except RuntimeError as error:  # the SDK raises its FoxgloveError as RuntimeError
        why = re.sub(r"^FoxgloveError:\s*|\s*\(os error \d+\)$", "", str(error))
        flag = "--port" if "in use" in why else "--host"
        raise ConfigError(flag, f"cannot serve on {host}:{port}: {why}") from None
    if not _is_loopback(host):
        log.warning(
            "serving on %s: anybody who can reach this host's port %d sees every message "
            "of the swarm (no TLS, no authentication)", host, server.port,
        )  # fmt: skip
    return server


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


if __name__ == "__main__":
    sys.exit(main())
