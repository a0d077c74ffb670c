"""Whole missions as real OS processes over real Zenoh on loopback.

Each test starts one ``swarm-sim`` and four ``swarm-agent`` processes itself, in its own
namespace and on its own port, and kills whatever is left when it ends.
"""

from __future__ import annotations

import os
import random
import re
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from helpers import (
    Mission,
    Processes,
    agents_by_id,
    observer_config,
    processes_with,
    read_json,
    start_mission,
    wait_for,
    wait_for_text,
    write_mission,
)

from swarm_agent.protocol import Keys

ROBOTS = 4
MISSION_TIMEOUT_S = 120.0
FINAL = ("found", "timeout")


def _parent_of(pid: int) -> int:
    status = Path(f"/proc/{pid}/status").read_text()
    match = re.search(r"^PPid:\s+(\d+)", status, re.MULTILINE)
    assert match is not None
    return int(match.group(1))


def _assert_clean_end(mission: Mission, codes: dict[str, int | None]) -> dict[str, Any]:
    assert all(code == 0 for code in codes.values()), f"{codes}\n{mission.procs.describe()}"
    summary = mission.summary()
    assert summary["phase"] in FINAL, summary.get("reason")
    assert summary["robots"] == ROBOTS
    return summary


@pytest.mark.smoke
def test_mission_ends_by_itself_with_one_process_per_agent(
    tmp_path: Path, namespace: str, port: int
) -> None:
    config = write_mission(tmp_path / "mission.toml", robots=ROBOTS, time_limit_s=30.0)
    with Processes(tmp_path / "logs") as procs:
        mission = start_mission(procs, tmp_path, config, namespace=namespace, port=port)

        def four_agents() -> dict[int, int] | None:
            agents = agents_by_id(processes_with(namespace))
            return agents if len(agents) == ROBOTS else None

        seen = wait_for(four_agents, timeout=30.0)
        assert seen, f"never saw {ROBOTS} agent processes\n{procs.describe()}"
        assert mission.sim.returncode is None, "the mission ended before the check"
        assert sorted(seen) == list(range(ROBOTS))
        assert {seen[robot] for robot in range(ROBOTS)} == {a.pid for a in mission.agents}
        assert len(set(seen.values())) == ROBOTS
        assert mission.sim.pid not in seen.values()
        assert os.getpid() not in seen.values()
        for robot, pid in seen.items():
            argv = processes_with(namespace)[pid]
            script_at = next(i for i, a in enumerate(argv) if Path(a).name == "swarm-agent")
            assert argv[script_at + 1 : script_at + 3] == ["--id", str(robot)], argv
            assert _parent_of(pid) == os.getpid()
        codes = mission.wait()

    summary = _assert_clean_end(mission, codes)
    limit = 30.0
    if summary["phase"] == "timeout":
        assert summary["mission_time_s"] == pytest.approx(limit, abs=0.05)
        assert summary["who"] is None
    else:
        assert 0 < summary["mission_time_s"] <= limit
        assert summary["who"] in range(ROBOTS)
    assert summary["ticks"] > 0
    for robot, stats in enumerate(mission.stats()):
        assert stats["robot"] == robot
        assert stats["phase"] == summary["phase"]
        assert stats["algorithm"] == "random-walk"
        assert stats["decisions"] >= 1
        assert stats["samples"] > 0
    # Nothing of this mission is left running.
    assert processes_with(namespace) == {}


# -- garbage on every key ---------------------------------------------------------------------


def _garbage_keys(keys: Keys, robots: int) -> list[str]:
    per_robot = [
        leaf(robot)
        for robot in range(robots)
        for leaf in (keys.pose, keys.mic, keys.cmd, keys.obs, keys.plan)
    ]
    return [*per_robot, keys.mission, keys.clock]


def _publish_garbage(
    session: zenoh.Session, keys: list[str], stop: threading.Event, sent: list[int]
) -> None:
    rng = random.Random(20240601)
    publishers = [session.declare_publisher(key) for key in keys]
    try:
        while not stop.is_set():
            for publisher in publishers:
                publisher.put(rng.randbytes(rng.randint(0, 48)))
                sent[0] += 1
            stop.wait(0.02)
    finally:
        for publisher in publishers:
            publisher.undeclare()


def test_garbage_on_every_key_is_dropped_and_the_mission_completes(
    tmp_path: Path, namespace: str, port: int
) -> None:
    config = write_mission(tmp_path / "mission.toml", robots=ROBOTS, time_limit_s=30.0)
    keys = Keys(namespace)
    sent = [0]
    with Processes(tmp_path / "logs") as procs:
        mission = start_mission(procs, tmp_path, config, namespace=namespace, port=port)
        assert wait_for_text(mission.sim.log_path, "waiting for agents", 30.0), procs.describe()
        stop = threading.Event()
        with zenoh.open(observer_config(port)) as session:
            thread = threading.Thread(
                target=_publish_garbage,
                args=(session, _garbage_keys(keys, ROBOTS), stop, sent),
                daemon=True,
            )
            thread.start()
            try:
                wait_for(lambda: mission.sim.returncode is not None, MISSION_TIMEOUT_S)
            finally:
                stop.set()
                thread.join(timeout=10.0)
        codes = mission.wait()

    assert sent[0] > 0
    summary = _assert_clean_end(mission, codes)
    assert summary["dropped_total"] > 0, "the simulator dropped nothing"
    for robot in range(ROBOTS):
        assert summary["dropped_messages"].get(keys.cmd(robot), 0) > 0, (
            f"no garbage dropped on {keys.cmd(robot)}: {summary['dropped_messages']}"
        )
    for robot, stats in enumerate(mission.stats()):
        assert stats["dropped_total"] > 0, f"agent {robot} dropped nothing"
        dropped = stats["dropped_messages"]
        expected = [keys.pose(robot), keys.mic(robot), keys.mission, keys.clock]
        expected += [keys.obs(peer) for peer in range(ROBOTS)]
        expected += [keys.plan(peer) for peer in range(ROBOTS)]
        missing = [key for key in expected if dropped.get(key, 0) == 0]
        assert not missing, f"agent {robot} dropped nothing on {missing}: {dropped}"
        assert stats["phase"] == summary["phase"]


# -- determinism --------------------------------------------------------------------------------


def _run_once(tmp_path: Path, config: Path, namespace: str, port: int) -> dict[str, Any]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    with Processes(tmp_path / "logs") as procs:
        mission = start_mission(procs, tmp_path, config, namespace=namespace, port=port)
        codes = mission.wait()
    return _assert_clean_end(mission, codes)


def test_lockstep_runs_with_the_same_seed_are_identical(
    tmp_path: Path, namespace: str, port: int, free_port: Callable[[], int]
) -> None:
    # The source is near the start: a random walk finds it within the time limit, after
    # every robot has decided and driven for a few hundred ticks. A long tick timeout keeps
    # a loaded host from marking agents as lagging (which may break repeatability).
    config = write_mission(
        tmp_path / "mission.toml",
        robots=ROBOTS,
        time_limit_s=30.0,
        seed=11,
        cases=(("near", (0.0, 0.0), (-0.4, 0.5)),),
        extra="[sim]\ntick_timeout_s = 20.0\n",
    )
    first = _run_once(tmp_path / "first", config, namespace + "-1", port)
    second = _run_once(tmp_path / "second", config, namespace + "-2", free_port())
    assert first["phase"] == "found", "pick a mission the robots can finish"
    # Timeouts make a run depend on timing; say so first if they happened.
    assert first["tick_timeouts"] == second["tick_timeouts"] == 0
    assert (second["phase"], second["mission_time_s"]) == (first["phase"], first["mission_time_s"])
    assert second["who"] == first["who"]
    assert second["ticks"] == first["ticks"]
    assert second["collisions"] == first["collisions"]
    assert second["trajectories"] == first["trajectories"]


# -- an agent dies ------------------------------------------------------------------------------


def test_kill_9_of_one_agent_mid_mission(tmp_path: Path, namespace: str, port: int) -> None:
    victim = 2
    # Far from the source: the mission cannot be over before the kill.
    config = write_mission(
        tmp_path / "mission.toml",
        robots=ROBOTS,
        time_limit_s=40.0,
        cases=(("far", (-0.85, -0.85), (0.85, 0.85)),),
    )
    with Processes(tmp_path / "logs") as procs:
        mission = start_mission(procs, tmp_path, config, namespace=namespace, port=port)
        assert wait_for_text(mission.sim.log_path, "mission running", 60.0), procs.describe()
        time.sleep(0.5)
        assert mission.sim.returncode is None
        mission.agents[victim].signal(signal.SIGKILL)
        assert wait_for_text(mission.sim.log_path, f"agent {victim} left", 10.0), procs.describe()
        codes = mission.wait()

    assert codes.pop(f"swarm-agent {victim}") == -signal.SIGKILL
    assert all(code == 0 for code in codes.values()), f"{codes}\n{procs.describe()}"
    summary = mission.summary()
    assert summary["phase"] in FINAL, summary.get("reason")
    sim_log = mission.sim.log()
    left_at = sim_log.index(f"agent {victim} left")
    end = re.search(r"mission (found|timeout) at t=", sim_log)
    assert end is not None and left_at < end.start(), "the agent left after the mission ended"
    for robot, agent in enumerate(mission.agents):
        if robot == victim:
            assert not mission.stats_paths[robot].exists()
            continue
        assert f"peer {victim} left" in agent.log(), agent.describe()
        assert read_json(mission.stats_paths[robot])["phase"] == summary["phase"]


# -- the lab's code path: wall clock, real time --------------------------------------------


def test_agents_on_the_wall_clock_drive_a_real_time_world(
    tmp_path: Path, namespace: str, port: int
) -> None:
    """As in the lab: agents step on their own timer, the world runs in real time."""
    config = write_mission(
        tmp_path / "mission.toml",
        robots=ROBOTS,
        time_limit_s=12.0,
        cases=(("near", (0.0, 0.0), (0.35, 0.35)),),
        extra='[sim]\nclock = "realtime"\nspeedup = 2.0\n',
    )
    with Processes(tmp_path / "logs") as procs:
        mission = start_mission(
            procs, tmp_path, config, namespace=namespace, port=port, agent_extra=("--clock", "wall")
        )
        codes = mission.wait()
    summary = _assert_clean_end(mission, codes)
    assert summary["ticks"] > 100
    for track in summary["trajectories"]:
        xs = [p[1] for p in track]
        ys = [p[2] for p in track]
        assert max(xs) - min(xs) + max(ys) - min(ys) > 0.02, "a robot never moved"
    for stats in mission.stats():
        assert stats["decisions"] >= 1
        assert stats["samples"] > 0
        assert stats["stale_pose_stops"] < 50


def test_the_world_does_not_run_on_when_every_agent_is_gone(
    tmp_path: Path, namespace: str, port: int
) -> None:
    """Killing every agent aborts the run; the world must not race alone to its time limit."""
    config = write_mission(
        tmp_path / "mission.toml",
        robots=2,
        time_limit_s=300.0,
        cases=(("far", (-0.85, -0.85), (0.85, 0.85)),),
    )
    with Processes(tmp_path / "logs") as procs:
        mission = start_mission(procs, tmp_path, config, namespace=namespace, port=port, robots=2)
        assert wait_for_text(mission.sim.log_path, "mission running", 60.0), procs.describe()
        time.sleep(0.5)
        for agent in mission.agents:
            agent.signal(signal.SIGKILL)
        deadline = time.monotonic() + 15.0
        while mission.sim.returncode is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert mission.sim.returncode == 0, procs.describe()
    summary = mission.summary()
    assert summary["phase"] == "aborted"
    assert summary["reason"] == "every agent left"
    assert summary["mission_time_s"] < 60.0
