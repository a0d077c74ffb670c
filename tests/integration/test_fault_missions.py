"""Faults injected into real missions: OS processes over Zenoh on loopback.

Each run is ``swarm-sim`` plus four ``swarm-agent`` processes (bs-p, case C1 of the
paper's mission file), started by the harness with ``--fault`` as a user would.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from sim.harness.faultstudy import catch_up_s, forget_delays
from sim.harness.runner import RunOutcome, RunSpec, run_mission
from swarm_agent.config import load_mission

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "examples" / "paper.toml"
LAB = ROOT / "examples" / "lab.toml"
FORGET_WITHIN_S = 1.5  # the bound on penalising a dead robot's plan
# A peer's mission time is the tick it handles, up to lag_ticks behind the world's clock,
# which stamps the fault: a peer may forget at a time up to that much before it (-0.02 s
# seen once in 10 loaded runs of the two tests that check it).
_SIM = load_mission(PAPER).sim
FORGET_SKEW_S = _SIM.lag_ticks / _SIM.rate_hz


def _run(
    tmp_path: Path,
    *faults: str,
    case: str = "C1",
    clock: str | None = None,
    record: bool = False,
    config: Path = PAPER,
    backend: str = "processes",
    lease_ms: int | None = None,
) -> RunOutcome:
    spec = RunSpec(
        config=config,
        case=case,
        run=0,
        seed=1,
        algorithm="bs-p",
        robots=4,
        noise="clean",
        time_limit_s=300.0,
        clock=clock,
        faults=faults,
        record=record,
        backend=backend,
        lease_ms=lease_ms,
    )
    return run_mission(spec, tmp_path, threading.Event())


def _applied(outcome: RunOutcome, fault: str) -> dict[str, Any]:
    [applied] = [a for a in outcome.result.faults if a["fault"] == fault]
    assert applied["applied_t"] is not None, applied
    return applied


def _agent_stats(outcome: RunOutcome, robot: int) -> dict[str, Any]:
    return json.loads((Path(outcome.result.dir) / f"agent-{robot}.json").read_text())


def _track_after(outcome: RunOutcome, robot: int, t: float) -> list[tuple[float, float]]:
    assert outcome.summary is not None, outcome.result.reason
    return [(x, y) for tt, x, y in outcome.summary.trajectories[robot] if tt >= t]


def test_a_killed_agent_stops_its_robot_and_the_swarm_still_finds_the_source(
    tmp_path: Path,
) -> None:
    outcome = _run(tmp_path, "kill:3@3")  # robot 3 is the one that finds it without faults
    result = outcome.result
    applied = _applied(outcome, "kill:3@3")
    # Late by the harness's wake-up (docs/reliability.md): 0 to 14 ticks with four busy
    # loops, 27 once with two missions beside them. A fault timed by the wall clock
    # instead would land at 30 s or later, at lockstep speed.
    assert 3.0 <= applied["applied_t"] < 4.0
    assert result.exit_codes["swarm-agent 3"] == -9
    assert result.success, result.reason
    assert result.found_by != 3
    # The simulator stops a robot whose agent left; it never moves again.
    track = _track_after(outcome, 3, applied["applied_t"] + 0.2)
    assert len(track) > 5 and len(set(track)) == 1, track[:5]
    delays = forget_delays(result)  # one per peer that stopped counting robot 3's plan
    assert len(delays) == 3 and all(-FORGET_SKEW_S <= d <= FORGET_WITHIN_S for d in delays), delays


def test_a_stopped_agent_halts_its_robot_and_peers_stop_counting_its_plan(tmp_path: Path) -> None:
    outcome = _run(tmp_path, "stop:3@3")
    result = outcome.result
    applied = _applied(outcome, "stop:3@3")
    assert result.success, result.reason
    # The world waits for no hung agent for long, and drives its robot no longer than
    # sim.cmd_timeout_s (0.5 s) on its last command.
    track = _track_after(outcome, 3, applied["applied_t"] + 0.6)
    assert len(track) > 5 and len(set(track)) == 1, track[:5]
    delays = forget_delays(result)  # one per peer that stopped counting robot 3's plan
    assert len(delays) == 3 and all(-FORGET_SKEW_S <= d <= FORGET_WITHIN_S for d in delays), delays


def test_lost_observations_are_filled_from_history_and_change_nothing(tmp_path: Path) -> None:
    clean = _run(tmp_path / "clean")
    lossy = _run(tmp_path / "lossy", "drop:obs=0.2")
    assert lossy.result.success, lossy.result.reason
    stats = [_agent_stats(lossy, robot) for robot in range(4)]
    assert sum(s["gaps_requested"] for s in stats) > 0
    assert all(s["barrier_timeouts"] == 0 for s in stats)
    # Every lost batch came back before the barrier that needed it: lockstep stays exact.
    assert lossy.result.mission_time_s == clean.result.mission_time_s
    assert lossy.summary is not None and clean.summary is not None
    assert lossy.summary.trajectories == clean.summary.trajectories


def test_a_restarted_agent_recovers_every_observation_within_two_seconds(tmp_path: Path) -> None:
    # In real time, and on C3 (about 20 s): a new Python process takes seconds to start.
    outcome = _run(tmp_path, "restart:1@2", case="C3", clock="realtime", record=True)
    result = outcome.result
    applied = _applied(outcome, "restart:1@2")
    assert result.success, result.reason
    assert "SIGKILL, then started again" in applied["note"]
    caught_up = catch_up_s(Path(result.recording), 1, applied["applied_wall"])
    assert caught_up is not None, "the restarted agent never held what its peers held"
    assert caught_up <= 2.0
    restarted = _agent_stats(outcome, 1)
    assert restarted["restored_samples"] > 0  # its own samples from before the kill


def _assert_aborted_without_the_judge(outcome: RunOutcome, fault: str) -> None:
    """Aborted, naming the fault, within 5 s of it; every agent left by itself."""
    result = outcome.result
    applied = _applied(outcome, fault)
    assert result.outcome == "aborted"
    assert fault in result.reason
    assert result.ended_wall - applied["applied_wall"] <= 5.0
    for robot in range(4):
        assert result.exit_codes[f"swarm-agent {robot}"] == 0
        assert _agent_stats(outcome, robot)["abort_reason"] == "the supervisor left"


def test_a_dead_simulator_stops_every_agent_and_the_run_ends_aborted(tmp_path: Path) -> None:
    outcome = _run(tmp_path, "kill:sim@3", record=True)
    _assert_aborted_without_the_judge(outcome, "kill:sim@3")
    # Each agent stopped its robot: its last command, as the recorder heard it, is zero.
    result = outcome.result
    last_cmd: dict[int, dict[str, Any]] = {}
    with Path(result.recording).open("rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            if channel.topic.endswith("/cmd"):
                last_cmd[int(channel.topic.split("/")[3])] = json.loads(message.data)
    assert sorted(last_cmd) == [0, 1, 2, 3]
    assert all((c["v"], c["omega"]) == (0.0, 0.0) for c in last_cmd.values()), last_cmd


def test_a_hung_simulator_stops_every_agent_and_the_run_ends_aborted(tmp_path: Path) -> None:
    """SIGSTOP: its sockets stay open, so only the lease tells; 1 s as in deploy/."""
    outcome = _run(tmp_path, "stop:sim@3", lease_ms=1000)
    _assert_aborted_without_the_judge(outcome, "stop:sim@3")


def test_a_dead_epuck_bridge_ends_the_lab_mission_as_aborted(tmp_path: Path) -> None:
    """The lab's stack on fake robots: nobody can drive the robots, so the supervisor ends it."""
    outcome = _run(tmp_path, "kill:bridge@3", config=LAB, backend="fake-epuck")
    result = outcome.result
    applied = _applied(outcome, "kill:bridge@3")
    assert result.outcome == "aborted"
    assert "the epuck bridge left" in result.reason
    assert result.ended_wall - applied["applied_wall"] <= 5.0
    assert result.exit_codes["swarm-supervisor"] == 0
    assert all(result.exit_codes[f"swarm-agent {r}"] == 0 for r in range(4))


def test_on_the_wall_clock_lost_observations_are_filled_from_history(tmp_path: Path) -> None:
    """The lab's path (no barriers): gaps are asked for and filled, the last batch too.

    Every batch a peer published more than 1 s before this agent saw the mission end is
    held by this agent: a lost last batch is named by the peer's next plan (``obs_sent``).
    """
    outcome = _run(tmp_path, "drop:obs=0.3", config=LAB, backend="fake-epuck")
    assert outcome.result.success, outcome.result.reason
    stats = [_agent_stats(outcome, robot) for robot in range(4)]
    for robot, own in enumerate(stats):
        # Losses were noticed (a seq skipped, or a plan naming a batch not here)...
        assert own["obs_gaps"] + own["tail_gaps"] > 0 and own["gaps_requested"] > 0, own
        assert own["ended_t"] is not None
        for peer, theirs in enumerate(stats):
            if peer == robot:
                continue
            held = {
                seq
                for first, stop in own["held_obs"].get(str(peer), [])
                for seq in range(first, stop)
            }
            due = [
                seq
                for seq, stamp in enumerate(theirs["obs_stamps"])
                if stamp <= own["ended_t"] - 1.0
            ]
            assert due, (robot, peer)
            # ... and filled: nothing published a second before the end is missing.
            missing = sorted(set(due) - held)
            assert not missing, (robot, peer, missing, len(due))
