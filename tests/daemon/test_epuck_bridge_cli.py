"""``swarm-epuck-bridge`` as a daemon: bad arguments, unreachable robots, bad messages."""

from __future__ import annotations

import logging
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh
from helpers import Processes, observer_config, run_script, script, wait_for_text

from sim.fake_epuck import FakeFleet
from sim.world import World
from swarm_agent.config import parse_mission
from swarm_agent.protocol import (
    Cmd,
    DropCounter,
    EdgeDecoder,
    Keys,
    MissionState,
    Pose,
    Wheels,
    encode,
)


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--robot", "zero=127.0.0.1"], "--robot"),
        (["--robot", "0=127.0.0.1:99999"], "--robot"),
        (["--robot", "0=a", "--robot", "0=b"], "--robot"),
        ([], "--robot"),
        (["--robot", "0=a", "--poll-hz", "0"], "--poll-hz"),
        (["--robot", "0=a", "--no-geofence", "--cmd-timeout", "-1"], "--cmd-timeout"),
    ],
)
def test_bad_arguments_are_one_line_errors(args: list[str], field: str) -> None:
    done = run_script([script("swarm-epuck-bridge"), *args], timeout=30.0)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm-epuck-bridge: error: ")
    assert field in lines[0]


def test_an_unreachable_robot_and_garbage_commands_do_not_stop_the_bridge(
    tmp_path: Path, namespace: str, port: int, free_port: Callable[[], int]
) -> None:
    dead_port = free_port()  # free: nothing listens there
    with Processes(tmp_path) as procs:
        bridge = procs.spawn(
            "swarm-epuck-bridge",
            [
                script("swarm-epuck-bridge"),
                "--robot", f"3=127.0.0.1:{dead_port}",
                "--listen", f"tcp/127.0.0.1:{port}",
                "--no-multicast",
                "--namespace", namespace,
            ],
        )  # fmt: skip
        assert wait_for_text(bridge.log_path, "retrying", 20.0), bridge.describe()
        with zenoh.open(observer_config(port)) as session:
            time.sleep(0.5)
            publisher = session.declare_publisher(Keys(namespace).cmd(3))
            for payload in (b"", b"\xff\x00garbage", b"\x81\xa1v\xa3abc"):
                publisher.put(payload)
            assert wait_for_text(bridge.log_path, "dropped malformed message", 10.0), (
                bridge.describe()
            )
        assert bridge.returncode is None
        bridge.signal(signal.SIGINT)
        assert bridge.wait(timeout=5.0) == 0, bridge.describe()
        assert "every robot stopped" in bridge.log()


def test_the_bridge_fences_commands_at_the_robots_pose_over_zenoh(
    tmp_path: Path, namespace: str, port: int
) -> None:
    """The whole path: ``robot/0/pose`` from Zenoh, the fence from ``--config``'s arena."""
    config = tmp_path / "lab.toml"
    config.write_text("[arena]\nx_min = -0.5\nx_max = 0.5\ngeofence_margin_m = 0.1\n")
    mission = parse_mission({"cases": [{"name": "c", "start": [0.0, 0.0], "source": [0, 0]}]})
    world = World(mission, mission.cases[0], robots=1, seed=1, judge=False)
    keys = Keys(namespace)
    wheels: list[Wheels] = []
    decoder = EdgeDecoder(Wheels, DropCounter(logging.getLogger("test")))

    def on_wheels(sample: zenoh.Sample) -> None:
        message = decoder.decode(str(sample.key_expr), sample.payload.to_bytes())
        if message is not None:
            wheels.append(message)

    with FakeFleet(world, {0: 0}) as fleet, Processes(tmp_path) as procs:
        bridge = procs.spawn(
            "swarm-epuck-bridge",
            [
                script("swarm-epuck-bridge"),
                "--config", str(config),
                "--robot", f"0=127.0.0.1:{fleet.address(0)[1]}",
                "--listen", f"tcp/127.0.0.1:{port}",
                "--no-multicast",
                "--namespace", namespace,
            ],
        )  # fmt: skip
        assert wait_for_text(bridge.log_path, "geofence x -0.60..0.60", 20.0), bridge.describe()
        with zenoh.open(observer_config(port)) as session:
            session.declare_subscriber(keys.wheels(0), on_wheels)
            token = session.liveliness().declare_token(keys.alive(0))
            pose = session.declare_publisher(keys.pose(0))
            cmd = session.declare_publisher(keys.cmd(0))
            state = session.declare_publisher(keys.mission)

            def drive(v: float, seconds: float, *, x: float | None) -> Wheels:
                """Command ``v`` for a while, the pose (if any) at ``x`` facing +x."""
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    state.put(encode(MissionState(phase="running", t=1.0)))
                    if x is not None:
                        pose.put(encode(Pose(t=time.time(), x=x, y=0.0, yaw=0.0)))
                    cmd.put(encode(Cmd(t=time.time(), v=v, omega=0.0)))
                    time.sleep(0.02)
                return wheels[-1]

            inside = drive(0.1, 1.0, x=0.0)
            assert inside.reason == "cmd" and inside.left == inside.right > 0, wheels[-3:]
            out = drive(0.1, 0.5, x=0.7)  # 0.1 m beyond the fence, driving further out
            assert (out.reason, out.left, out.right) == ("geofence", 0, 0)
            assert fleet.wheels(0) == (0, 0)
            back = drive(-0.1, 0.5, x=0.7)  # reversing: back in
            assert back.reason == "cmd" and back.left == back.right < 0
            lost = drive(0.1, 0.5, x=None)  # no pose any more
            assert (lost.reason, lost.left, lost.right) == ("no-pose", 0, 0)
            token.undeclare()
        bridge.signal(signal.SIGINT)
        assert bridge.wait(timeout=5.0) == 0, bridge.describe()
