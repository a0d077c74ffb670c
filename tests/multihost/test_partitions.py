"""A host's link goes down mid-mission and comes back (``ip link set ... down`` in the bed)."""

from __future__ import annotations

import itertools
import json
import threading
import time
from pathlib import Path

from helpers import wait_for_text, write_mission
from mcap.reader import make_reader
from netbed import Host, NetBed
from test_placed_missions import hosts_file

from sim.harness.faultstudy import catch_up_s
from sim.harness.runner import RunOutcome, RunSpec, run_mission

CMD_TIMEOUT_S = 0.5  # sim.cmd_timeout_s: a robot without a fresh command stops
MARGIN_S = 0.5  # for a loaded machine: the simulator's step and the recorder's clock
PARTITION_S = 5.0  # longer than the 2 s lease: peers see the cut-off agents leave
ABSENT_S = 1.0  # under the 2 s lease: a process that froze shows, a routing blip does not
ROBOTS = 4
CUT_OFF = (2, 3)  # the robots whose agents run on the host that loses its link


def _tracks(
    recording: Path,
) -> tuple[dict[int, list[tuple[float, float, float]]], dict[int, list[float]]]:
    """Each robot's poses as the world published them, (wall s, x, y), and the wall
    times of its agent's commands."""
    tracks: dict[int, list[tuple[float, float, float]]] = {r: [] for r in range(ROBOTS)}
    commands: dict[int, list[float]] = {r: [] for r in range(ROBOTS)}
    with recording.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            parts = channel.topic.split("/")  # the raw topic, not Foxglove's /robot/N/pose
            if not channel.topic.startswith("/swarm/") or parts[-3] != "robot":
                continue
            robot, leaf = int(parts[-2]), parts[-1]
            if leaf == "pose":
                pose = json.loads(message.data)
                tracks[robot].append((message.log_time / 1e9, pose["x"], pose["y"]))
            elif leaf == "cmd":
                commands[robot].append(message.log_time / 1e9)
    return tracks, commands


def _last_move(track: list[tuple[float, float, float]], start: float, end: float) -> float:
    """The wall time of the last pose in [start, end] that differs from the one before."""
    last = start
    window = [p for p in track if start - 1.0 <= p[0] <= end]
    for before, after in itertools.pairwise(window):
        if after[0] >= start and (after[1], after[2]) != (before[1], before[2]):
            last = after[0]
    return last


def _first_move(track: list[tuple[float, float, float]], start: float) -> float | None:
    window = [p for p in track if p[0] >= start]
    for before, after in itertools.pairwise(window):
        if (after[1], after[2]) != (before[1], before[2]):
            return after[0]
    return None


def _three_hosts(
    netbed: NetBed,
    tmp_path: Path,
    net: str,
    *,
    time_limit_s: float,
    extra: str = "",
    record: bool = True,
) -> tuple[RunSpec, Host]:
    """A mission with the simulator and the recorder on one host, robots 0 and 1 on a
    second and 2 and 3 on a third, which it returns: the one to cut off."""
    netbed.subnet("lan", f"{net}.0/24")
    world, pc_a, pc_b = (netbed.host(n, {"lan": f"{net}.{i}"})
                         for i, n in ((1, "world"), (2, "pca"), (3, "pcb")))  # fmt: skip
    hosts = hosts_file(tmp_path / "hosts.toml", [world, pc_a, pc_b],
                       'world = "world"\nagents = ["pca", "pca", "pcb", "pcb"]')  # fmt: skip
    config = write_mission(
        tmp_path / "mission.toml", robots=ROBOTS, time_limit_s=time_limit_s, algorithm="bs-p",
        success_radius_m=0.001, cases=(("far", (-0.6, -0.6), (0.85, 0.85)),), extra=extra,
    )  # fmt: skip
    spec = RunSpec(config=config, case="far", run=0, seed=3, algorithm="bs-p", robots=ROBOTS,
                   noise="clean", time_limit_s=time_limit_s, hosts=str(hosts),
                   record=record)  # fmt: skip
    return spec, pc_b


def _start(spec: RunSpec, tmp_path: Path) -> tuple[list[RunOutcome], threading.Thread]:
    """The run on a thread of its own, once its mission is running."""
    out: list[RunOutcome] = []
    runner = threading.Thread(
        target=lambda: out.append(run_mission(spec, tmp_path, threading.Event()))
    )
    runner.start()
    sim_log = tmp_path / "runs" / spec.run_id / "sim.log"
    assert wait_for_text(sim_log, "mission running", 90.0), "the mission never started"
    return out, runner


def test_a_host_cut_off_mid_mission_stops_its_robots_and_its_agents_rejoin(
    netbed: NetBed, tmp_path: Path
) -> None:
    # Far from the source and a 1 mm success radius: the mission lasts its 25 s, and the
    # cut-off agents ride out the partition (supervisor_grace_s) instead of ending theirs.
    extra = '[sim]\nclock = "realtime"\n[agent]\nsupervisor_grace_s = 60.0\n'
    spec, pc_b = _three_hosts(netbed, tmp_path, "10.79.1", time_limit_s=25.0, extra=extra)
    out, runner = _start(spec, tmp_path)
    try:
        time.sleep(4.0)
        down = time.time()
        netbed.link_down(pc_b)
        time.sleep(PARTITION_S)
        up = time.time()
        netbed.link_up(pc_b)
    finally:
        netbed.link_up(pc_b)
        runner.join(timeout=120.0)
    [outcome] = out
    result = outcome.result
    # It went on well past the partition (a robot may still hit the 1 mm radius: found).
    assert result.outcome in ("timeout", "found"), result.reason
    assert result.recording is not None
    tracks, commands = _tracks(Path(result.recording))
    assert max(t for t, _, _ in tracks[0]) > up + 3.0, "the mission ended too soon after the link"

    for robot in CUT_OFF:
        # Its robot stops within the simulator's command watchdog of the cut ...
        stopped = _last_move(tracks[robot], down, up) - down
        assert stopped <= CMD_TIMEOUT_S + MARGIN_S, (robot, stopped)
        # ... and its agent is back in the mission once the link is: its commands reach
        # the world again (whether the robot then moves is its planner's call: it may
        # yield to a peer in its way).
        heard = [t for t in commands[robot] if t > up]
        assert heard, f"agent {robot}'s commands never came back"
        # (Its agent hears of the world's leave only when the link is back: Zenoh closes
        # the dead link then, and reports the token gone and back within milliseconds.)
        stats = json.loads((Path(result.dir or "") / f"agent-{robot}.json").read_text())
        moved = _first_move(tracks[robot], up)
        print(f"robot {robot}: stopped {stopped:.2f} s after the cut; its commands back "
              f"{heard[0] - up:.2f} s after the link, driving "
              f"{'-' if moved is None else f'{moved - up:.2f} s'} after it; without the "
              f"world {stats['supervisor_absent_s']:.2f} s")  # fmt: skip
    # The others went on: the agents that kept their link kept the world (with one Zenoh
    # thread a process froze while it closed its dead links, and its peers saw it leave
    # for seconds; the mesh may report the world's token gone and back within
    # milliseconds as the cut-off peers' links close, seen once: 17 ms), and their
    # commands paused at most while the dead links closed: Zenoh lingers on a closing
    # TCP link's unsent data until the link is back (or 10 s).
    for robot in set(range(ROBOTS)) - set(CUT_OFF):
        stats = json.loads((Path(result.dir or "") / f"agent-{robot}.json").read_text())
        absent = stats["supervisor_absent_s"]
        assert absent <= ABSENT_S, f"agent {robot} lost the world for {absent:.2f} s"
        sent = [t for t in commands[robot] if down - 0.5 <= t <= up + 0.5]
        pause = max(b - a for a, b in itertools.pairwise(sent))
        assert pause <= PARTITION_S + MARGIN_S, f"agent {robot}'s commands paused {pause:.2f} s"
        print(
            f"agent {robot} (kept its link): longest pause in its commands {pause:.2f} s, "
            f"without the world {absent:.3f} s ({stats['supervisor_lost']} leaves)"
        )
    # The cut-off agents caught up from their peers' history: each holds, in a plan, every
    # observation its peers held when it came back.
    for robot in CUT_OFF:
        caught_up = catch_up_s(Path(result.recording), robot, up)
        assert caught_up is not None, f"agent {robot} never held what its peers held"
        print(f"agent {robot}: caught up {caught_up:.2f} s after its token came back")
    exit_codes = {name: code for name, code in result.exit_codes.items() if "agent" in name}
    assert all(code == 0 for code in exit_codes.values()), exit_codes


def test_in_lockstep_a_host_cut_off_ends_the_run_aborted_with_the_reason(
    netbed: NetBed, tmp_path: Path
) -> None:
    spec, pc_b = _three_hosts(netbed, tmp_path, "10.79.2", time_limit_s=100.0, record=False)
    out, runner = _start(spec, tmp_path)
    try:
        time.sleep(1.0)
        netbed.link_down(pc_b)  # for good: the world goes on without robots 2 and 3
        runner.join(timeout=180.0)
    finally:
        netbed.link_up(pc_b)
        runner.join(timeout=60.0)
    [outcome] = out
    result = outcome.result
    # Not the run its seed makes, and it says so, and it ended (no hang). Whether every
    # agent left by itself within the harness's grace is not asserted: one whose links to
    # the cut-off host are still dead lingers closing them (Zenoh, up to 10 s) and may be
    # killed by the harness; seen once with four busy processes on the machine.
    assert result.outcome == "aborted" and not result.success
    assert result.reason.startswith("lockstep broken: the world went on without agents")
    # 2 and 3 for sure; 0 and 1 too if they lagged, waiting at their barrier for 2's and
    # 3's observations until the world stopped waiting for them (sim.tick_timeout_s).
    assert outcome.summary is not None and {2, 3} <= set(outcome.summary.lost_agents)
    print(f"lockstep cut: {result.reason}; {result.tick_timeouts} tick timeouts")
    assert result.exit_codes["swarm-sim"] == 0, result.exit_codes
