"""``swarm-view`` serves a running mission on Foxglove's WebSocket protocol: a client on
loopback (the ``websockets`` package, speaking the protocol as Foxglove does) reads the
advertised channels, subscribes, and decodes robot 0's poses and belief grids with the
protobuf schemas the server advertised, before the mission ends; the scene has the
mission's arena and source; SIGINT stops the view with exit code 0. A busy port is one
line."""

from __future__ import annotations

import base64
import json
import re
import signal
import socket
import struct
import time
from pathlib import Path
from typing import Any

from foxglove_decode import decode
from helpers import (
    Processes,
    run_script,
    script,
    start_mission,
    wait_for_text,
    write_mission,
)
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from swarm_agent.config import ResolvedMission, load_mission, write_resolved

ROBOTS = 3
GRID = 11  # belief_grid: 11 x 11 points
SOURCE = (0.85, 0.85)
START = (-0.8, -0.8)  # far from the source: several decisions, so beliefs, before the end
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # what Foxglove offers
MESSAGE_DATA = 0x01
WATCHED = ("/robot/0/pose", "/robot/0/belief", "/scene/arena", "/swarm/mission")
FINAL = ("found", "timeout", "aborted")


class FoxgloveClient:
    """The client side of the protocol, as much as the test needs: channels from
    ``advertise``, one subscription per watched topic, messages decoded by the schema."""

    def __init__(self, ws: ClientConnection) -> None:
        self.ws = ws
        self.channels: dict[int, dict[str, Any]] = {}
        self.subscribed: dict[int, str] = {}  # subscription id -> topic
        self.received: dict[str, list[tuple[int, Any]]] = {topic: [] for topic in WATCHED}

    def step(self, timeout: float) -> None:
        """Handle one frame from the server (or none within ``timeout``)."""
        try:
            frame = self.ws.recv(timeout=timeout)
        except TimeoutError:
            return
        if isinstance(frame, str):
            self._control(json.loads(frame))
        elif frame[0] == MESSAGE_DATA:
            subscription, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = self.subscribed.get(subscription)  # none: a refused, replaced one
            if topic is not None:
                self._message(topic, log_time, frame[13:])

    def _control(self, message: dict[str, Any]) -> None:
        if message["op"] == "status":
            self._subscribe_again(message.get("message", ""))
        if message["op"] != "advertise":
            return
        for channel in message["channels"]:
            self.channels[channel["id"]] = channel
            if channel["topic"] in WATCHED and channel["topic"] not in self.subscribed.values():
                self._subscribe(channel)

    def _subscribe(self, channel: dict[str, Any]) -> None:
        subscription = max(self.subscribed, default=0) + 1
        self.subscribed[subscription] = channel["topic"]
        request = {"id": subscription, "channelId": channel["id"]}
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [request]}))

    def _subscribe_again(self, status: str) -> None:
        """foxglove-sdk 0.30 can refuse a subscription that follows its advertisement at
        once (status "Unknown channel ID: N": the server registers the channel for this
        client a moment later; seen once under load): ask again, as a careful client would."""
        found = re.search(r"Unknown channel ID: (\d+)", status)
        channel = self.channels.get(int(found.group(1))) if found else None
        if channel is None:
            return
        for subscription, topic in list(self.subscribed.items()):
            if topic == channel["topic"]:
                del self.subscribed[subscription]
        self._subscribe(channel)

    def _message(self, topic: str, log_time: int, data: bytes) -> None:
        channel = next(c for c in self.channels.values() if c["topic"] == topic)
        if channel["encoding"] == "json":
            document: Any = json.loads(data)
        else:
            assert (channel["encoding"], channel["schemaEncoding"]) == ("protobuf", "protobuf")
            schema = base64.b64decode(channel["schema"])
            document = decode(channel["schemaName"], schema, data)
        self.received[topic].append((log_time, document))

    def final_at(self) -> int | None:
        """The log time of the first final mission state received, if any."""
        for stamp, state in self.received["/swarm/mission"]:
            if state["phase"] in FINAL:
                return stamp
        return None


def _mission(tmp_path: Path) -> tuple[Path, Path, ResolvedMission]:
    # A mission that cannot end early (1 mm success radius): a quick find ended some runs
    # before robot 0's first belief. It ends by timeout, with about 30 beliefs per robot.
    config = write_mission(
        tmp_path / "mission.toml",
        robots=ROBOTS,
        time_limit_s=30.0,
        success_radius_m=0.001,
        algorithm="bs-p",
        seed=7,
        cases=(("far", START, SOURCE),),
        extra=f"[agent]\nbelief_period_s = 1.0\nbelief_grid = {GRID}\n",
    )
    mission = load_mission(config)
    resolved = ResolvedMission(
        mission=mission, case=mission.cases[0], robots=ROBOTS, seed=7, algorithm="bs-p"
    )
    return config, write_resolved(tmp_path / "mission.json", resolved), resolved


def test_a_client_decodes_poses_and_beliefs_live_during_a_mission(
    tmp_path: Path, namespace: str, port: int, free_port: Any
) -> None:
    config, resolved_path, resolved = _mission(tmp_path)
    zenoh_port, ws_port = free_port(), free_port()
    viewer_endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    with Processes(tmp_path / "logs") as procs:
        view = procs.spawn(
            "swarm-view",
            [
                script("swarm-view"), "--namespace", namespace, "--port", str(ws_port),
                "--mission", str(resolved_path), "--listen", viewer_endpoint, "--no-multicast",
            ],
        )  # fmt: skip
        # Subscribed to Zenoh (the recorder's line) once the server is up.
        assert wait_for_text(view.log_path, f"recording swarm/{namespace}/**", 60.0), (
            view.describe()
        )
        with connect(
            f"ws://127.0.0.1:{ws_port}", subprotocols=SUBPROTOCOLS, open_timeout=30.0
        ) as ws:  # type: ignore[arg-type]
            assert ws.subprotocol == "foxglove.sdk.v1"
            hello = json.loads(ws.recv(timeout=30.0))
            assert hello["op"] == "serverInfo"
            assert hello["name"] == f"swarm-search {namespace}"
            client = FoxgloveClient(ws)
            # The mission's processes link to the viewer, as swarm-mission run's to the recorder.
            link = ("--connect", viewer_endpoint)
            mission = start_mission(
                procs, tmp_path, config, namespace=namespace, port=port, robots=ROBOTS,
                sim_extra=link, agent_extra=link, algorithm="bs-p",
            )  # fmt: skip
            deadline = time.monotonic() + 180.0
            try:
                while client.final_at() is None and time.monotonic() < deadline:
                    client.step(timeout=1.0)
            except ConnectionClosed as closed:
                raise AssertionError(
                    f"the server closed the connection\n{view.describe()}"
                ) from closed
        for proc in (mission.sim, *mission.agents):
            assert proc.wait(timeout=120.0) == 0, proc.describe()
        view.signal(signal.SIGINT)
        assert view.wait(timeout=30.0) == 0, view.describe()

    final = client.final_at()
    assert final is not None, f"no final mission state; topics {sorted(client.subscribed.values())}"
    phases = [state["phase"] for _, state in client.received["/swarm/mission"]]
    assert mission.summary()["phase"] in phases and "running" in phases, phases
    topics = {c["topic"]: c for c in client.channels.values()}
    assert topics["/robot/0/pose"]["schemaName"] == "foxglove.PoseInFrame"
    assert topics["/robot/0/belief"]["schemaName"] == "foxglove.Grid"
    raw = topics["/swarm/robot/0/pose"]
    assert (raw["encoding"], raw["schemaEncoding"], raw["schemaName"]) == (
        "json",
        "jsonschema",
        "Pose",
    )

    # Poses (live: several, before the end), each inside the arena.
    arena = resolved.mission.arena
    poses = [(t, p) for t, p in client.received["/robot/0/pose"] if t < final]
    assert len({t for t, _ in poses}) >= 2, len(poses)
    for _, in_frame in poses:
        assert in_frame.frame_id == "world"
        position = in_frame.pose.position
        assert arena.x_min <= position.x <= arena.x_max
        assert arena.y_min <= position.y <= arena.y_max
    # A belief grid of the mission's cells, before the end.
    grids = [g for t, g in client.received["/robot/0/belief"] if t < final]
    assert grids, "no belief grid before the mission ended"
    grid = grids[-1]
    assert grid.column_count == GRID
    assert grid.row_stride == 8 * GRID and len(grid.data) == 8 * GRID * GRID
    assert [f.name for f in grid.fields] == ["mean_db", "std_db"]
    # The scene has the mission's source (from --mission).
    (_, scene), *_ = client.received["/scene/arena"]
    entities = {e.id: e for e in scene.entities}
    source = entities["source"].spheres[0].pose.position
    assert (source.x, source.y) == SOURCE
    assert {"arena", "success-circle"} <= set(entities)

    last = view.log().strip().splitlines()[-1]
    assert "0 malformed messages dropped" in last, last
    print(f"\n{len(poses)} poses and {len(grids)} grids of robot 0 before the end; {last}")


def test_a_busy_port_is_one_line(tmp_path: Path) -> None:
    """The WebSocket port or the Zenoh port in use: one line and exit code 2, the server
    stopped (the process exits)."""
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        busy = int(holder.getsockname()[1])
        for args, flag in (
            (["--port", str(busy)], "--port"),
            (["--port", "0", "--listen", f"tcp/127.0.0.1:{busy}"], "zenoh"),
        ):
            result = run_script([script("swarm-view"), *args, "--no-multicast"], timeout=60.0)
            assert result.returncode == 2, result.stderr
            assert "Traceback" not in result.stderr
            errors = [line for line in result.stderr.splitlines() if ": error: " in line]
            assert len(errors) == 1, result.stderr
            assert errors[0].startswith(f"swarm-view: error: {flag}: "), errors[0]
            assert "Address already in use" in errors[0]
