"""A Bayes-Swarm mission as real processes publishes each agent's belief for observers."""

from __future__ import annotations

import threading
from pathlib import Path

import msgspec
import zenoh
from helpers import (
    Processes,
    observer_config,
    start_mission,
    wait_for,
    wait_for_text,
    write_mission,
)

from swarm_agent.protocol import Belief, Keys

ROBOTS = 4


def test_bs_p_agents_publish_their_belief_while_they_find_the_source(
    tmp_path: Path, namespace: str, port: int
) -> None:
    config = write_mission(
        tmp_path / "mission.toml",
        robots=ROBOTS,
        time_limit_s=60.0,
        algorithm="bs-p",
        cases=(("C1", (0.0, 0.0), (0.85, 0.85)),),
        extra='[source]\nnoise = "noisy"\n\n[agent]\nbelief_period_s = 1.0\nbelief_grid = 11\n',
    )
    keys = Keys(namespace)
    received: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            received.append((str(sample.key_expr), bytes(sample.payload.to_bytes())))

    with Processes(tmp_path / "logs") as procs:
        mission = start_mission(
            procs, tmp_path, config, namespace=namespace, port=port, algorithm="bs-p"
        )
        assert wait_for_text(mission.sim.log_path, "waiting for agents", 30.0), procs.describe()
        with zenoh.open(observer_config(port)) as session:
            subscriber = session.declare_subscriber(f"{keys.prefix}/robot/*/belief", on_sample)
            wait_for(lambda: mission.sim.returncode is not None, 120.0)
            subscriber.undeclare()
        codes = mission.wait(30.0)

    assert all(code == 0 for code in codes.values()), codes
    summary = mission.summary()
    assert summary["phase"] == "found", summary.get("reason")
    beliefs = [(key, msgspec.msgpack.decode(payload, type=Belief)) for key, payload in received]
    senders = {belief.robot for _, belief in beliefs}
    assert senders == set(range(ROBOTS)), f"beliefs from {sorted(senders)} only"
    for key, belief in beliefs:
        assert key == keys.belief(belief.robot)
        assert belief.algorithm == "bs-p"
        assert (belief.nx, belief.ny) == (11, 11)
        assert min(belief.std_db) >= 0.0
        assert belief.samples > 0
        assert belief.expected_source is not None
        ex, ey = belief.expected_source
        assert belief.x_min <= ex <= belief.x_max and belief.y_min <= ey <= belief.y_max
    for robot in range(ROBOTS):
        seqs = [b.seq for _, b in beliefs if b.robot == robot]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
