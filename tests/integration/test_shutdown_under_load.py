"""Shutdown under load (issue 14, item 8): Ctrl-C to ``swarm-mission run`` mid-mission while
four CPU-bound processes load the machine.

The harness SIGINTs its children and SIGKILLs what is still there after ``stop_all``'s
grace (3 s); an agent killed so loses its report and, in the lab, the last word to its
robot. Every agent must leave by itself within the grace, counted from the SIGINT to the
harness, and its last command must be zero. ``tests/bench/shutdown_under_load.py`` runs
the same measurement five times and writes the exit times.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh
from helpers import (
    Processes,
    agents_by_id,
    cleanup_namespace,
    observer_config,
    processes_with,
    read_json,
    script,
    wait_for,
    write_mission,
)

from swarm_agent.protocol import Cmd, DropCounter, EdgeDecoder, Keys

ROBOTS = 4
LOADERS = 4
GRACE_S = 3.0  # sim.harness.processes.stop_all's default
BUSY_LOOP = "while True: pass"


def _alive(pid: int) -> bool:
    """Still running: neither gone nor a zombie (the harness reaps its children)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _listen_port(argv: list[str]) -> int:
    """The loopback port of ``--listen tcp/127.0.0.1:PORT``: the simulator's, for a test
    session to join the mission."""
    endpoint = argv[argv.index("--listen") + 1]
    return int(endpoint.rsplit(":", 1)[1])


def test_every_agent_leaves_by_itself_within_the_grace_under_load(
    tmp_path: Path, namespace: str
) -> None:
    # bs-r as in the demo (a Gaussian-process belief), a mission that cannot end early.
    config = write_mission(
        tmp_path / "mission.toml",
        robots=ROBOTS,
        time_limit_s=300.0,
        algorithm="bs-r",
        cases=(("far", (-0.85, -0.85), (0.85, 0.85)),),
        success_radius_m=0.001,
    )
    out = tmp_path / "out"
    keys = Keys(namespace)
    decode = EdgeDecoder(Cmd, DropCounter(logging.getLogger(__name__))).decode
    last: dict[int, tuple[float, float]] = {}
    lock = threading.Lock()

    def on_cmd(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        cmd = decode(key, sample.payload.to_bytes())
        robot = keys.robot_id_of(key)
        if cmd is not None and robot is not None:
            with lock:
                last[robot] = (cmd.v, cmd.omega)

    with cleanup_namespace(namespace), Processes(tmp_path / "logs") as procs:
        # Each busy loop in a session of its own, as the harness starts its children: with
        # autogroup scheduling, four loops in one session would weigh as one process.
        for n in range(LOADERS):
            procs.spawn(f"loader {n}", [sys.executable, "-c", BUSY_LOOP])
        harness = procs.spawn(
            "swarm-mission",
            [script("swarm-mission"), "run", str(config), "--out", str(out),
             "--namespace", namespace],
        )  # fmt: skip

        def running() -> bool:
            return any(
                "mission running" in log.read_text(errors="replace")
                for log in (out / "runs").glob("*/sim.log")
            )

        assert wait_for(running, 120.0), procs.describe()
        children = processes_with(namespace)
        agents = agents_by_id(children)
        assert sorted(agents) == list(range(ROBOTS)), children
        [sim_argv] = [a for a in children.values() if any(w.endswith("swarm-sim") for w in a)]
        with zenoh.open(observer_config(_listen_port(sim_argv))) as session:
            subscriber = session.declare_subscriber(keys.cmd("*"), on_cmd)
            assert wait_for(lambda: len(last) == ROBOTS, 30.0), last
            time.sleep(1.0)  # well into the mission: every agent has decided
            harness.signal(signal.SIGINT)
            sent = time.monotonic()
            exits: dict[int, float] = {}
            while len(exits) < ROBOTS and time.monotonic() - sent < GRACE_S + 10.0:
                for robot, pid in agents.items():
                    if robot not in exits and not _alive(pid):
                        exits[robot] = time.monotonic() - sent
                time.sleep(0.005)
            code = harness.wait(timeout=60.0)
            time.sleep(0.2)  # the last commands on their way to this session
            subscriber.undeclare()
        harness_log = harness.log()
    print(f"agents exited {', '.join(f'{r}: {t:.2f}' for r, t in sorted(exits.items()))} s "
          f"after the SIGINT, {LOADERS} busy loops running")  # fmt: skip
    assert code == 130, harness.describe(60)
    assert "did not stop within" not in harness_log, harness_log
    (result,) = read_json(out / "results.json")
    assert all(result["exit_codes"][f"swarm-agent {r}"] == 0 for r in range(ROBOTS)), result
    assert sorted(exits) == list(range(ROBOTS)), exits
    assert max(exits.values()) < GRACE_S, exits
    # Safety first: each agent's last command before it left is zero.
    assert last == dict.fromkeys(range(ROBOTS), (0.0, 0.0)), last
