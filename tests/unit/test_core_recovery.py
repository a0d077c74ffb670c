"""AgentCore after faults: its own batches restored from the swarm's history, gaps in peers'
messages found and filled, peers that hang or come back, and a supervisor that goes away."""

from __future__ import annotations

import math
from typing import Any

import pytest

from swarm_agent.algorithms.base import Proposal
from swarm_agent.algorithms.pso import ParticleSwarm
from swarm_agent.cli import build_core
from swarm_agent.config import MissionFile
from swarm_agent.core import AgentCore, DecisionRequest, Gap, StepOutput
from swarm_agent.exchange import PEER_FORGET_S
from swarm_agent.protocol import MicPacket, MissionState, ObsBatch, Plan, Pose

DT = 0.02
MISSION = MissionFile()
SETTINGS = MISSION.agent
EXPECTED_SPL = SETTINGS.calibration.offset_db + SETTINGS.calibration.gain_db * 3.0  # 1000


def _core(robot: int = 0, *, barriers: bool = True, seed: int = 3) -> AgentCore:
    """A core on a simulated clock (barriers) or a real-time one."""
    return build_core(robot, MissionFile(), "pso", seed, simulated_clock=barriers)


def _running(core: AgentCore, now: float = 0.0) -> None:
    core.on_mission(MissionState(phase="running", t=now))


def _pose(core: AgentCore, now: float, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> None:
    core.on_pose(Pose(t=now, x=x, y=y, yaw=yaw), now)


def _mic(core: AgentCore, now: float) -> None:
    core.on_mic(MicPacket(t=now, amplitudes=(1000,) * 4), now)


def _step(core: AgentCore, now: float) -> StepOutput:
    _pose(core, now)
    return core.step(now, DT)


def _obs(
    robot: int, seq: int, n: int = 3, t0: float = 0.0, *, x0: float = 0.0, spl0: float = 60.0
) -> ObsBatch:
    return ObsBatch(
        robot=robot,
        seq=seq,
        stamp=t0,
        t=[t0 + 0.1 * i for i in range(n)],
        x=[x0 + 0.1 * i for i in range(n)],
        y=[0.0] * n,
        spl=[spl0 + i for i in range(n)],
    )


def _plan(robot: int, seq: int, t: float = 0.0, **kw: Any) -> Plan:
    fields: dict[str, Any] = {
        "x": 0.5,
        "y": 0.5,
        "yaw": math.pi,
        "waypoint": (0.5, 0.5),
        "activity": "driving",
        "algorithm": "pso",
    }
    fields.update(kw)
    return Plan(robot=robot, seq=seq, t=t, **fields)


def _decide(
    core: AgentCore, now: float, waypoint: tuple[float, float] = (0.0, 0.0)
) -> DecisionRequest:
    """One whole decision; the robot is then given ``waypoint`` (the origin: it holds)."""
    request = core.begin_decision(now)
    assert request is not None
    core.run_decision(request)
    core.finish_decision(Proposal(waypoint=waypoint), now, charge_s=0.0)
    return request


def _holding(robot: int = 0, *, waypoint: tuple[float, float], barriers: bool = True) -> AgentCore:
    """A running core at the origin that was just given ``waypoint``."""
    core = _core(robot, barriers=barriers)
    _running(core)
    assert _step(core, 0.0).wants_decision
    _decide(core, 0.0, waypoint)
    return core


# -- own batches from the swarm's history (a restarted agent) -----------------------------------


def test_own_batches_from_history_become_own_samples_and_numbering_carries_on() -> None:
    core = _core(robot=2)
    loud = EXPECTED_SPL + 20.0
    core.on_peer_obs(_obs(2, 0, n=3))
    core.on_peer_obs(_obs(2, 2, n=2, t0=2.0, x0=0.5, spl0=loud))  # seq 1 was lost for good
    core.on_peer_obs(_obs(2, 2, n=2, t0=2.0, x0=0.5, spl0=loud))  # and again: ignored
    assert core.stats.restored_samples == 5
    assert core.archive.samples == 5
    assert core.obs_sent == 3
    assert core.stats.peer_samples == 0, "they are not a peer's"

    _running(core, 3.0)
    _pose(core, 3.0)
    _mic(core, 3.0)
    out = core.step(3.0, DT)
    assert out.wants_decision
    assert out.obs is not None
    assert (out.obs.robot, out.obs.seq, len(out.obs.t)) == (2, 3, 1), "after the highest, 2"
    assert out.plan is not None and out.plan.samples == 6

    request = core.begin_decision(3.0)
    assert request is not None and request.own is not None
    assert list(request.own.t) == pytest.approx([0.0, 0.1, 0.2, 2.0, 2.1, 3.0])
    assert request.peer_samples == []
    core.run_decision(request)
    algorithm = core.algorithm
    assert isinstance(algorithm, ParticleSwarm)
    assert algorithm.p_best == pytest.approx((0.6, 0.0)), "the loudest restored sample"
    core.finish_decision(Proposal(waypoint=(0.0, 0.0)), 3.0, charge_s=0.0)

    # The batch this core flushed comes back from a peer's history: nothing new.
    core.on_peer_obs(out.obs)
    assert core.stats.restored_samples == 5
    assert core.archive.samples == 6
    # A restored batch older than what this core already sent does not turn numbering back.
    core.on_peer_obs(_obs(2, 1, n=4, t0=1.0))
    assert core.stats.restored_samples == 9
    assert core.obs_sent == 4
    _pose(core, 5.0)
    _mic(core, 5.0)
    out = core.step(5.0, DT)
    assert out.obs is not None and out.obs.seq == 4
    request = core.begin_decision(5.0)
    assert request is not None and request.own is not None
    assert list(request.own.t) == pytest.approx([1.0, 1.1, 1.2, 1.3, 5.0])


def test_own_batches_are_restored_at_once_even_with_barriers() -> None:
    core = _core(robot=1, barriers=True)
    core.on_peer_obs(_obs(1, 0, n=2))
    assert core.stats.restored_samples == 2
    assert core.missing_ranges([(1, 5, 3)]) == [], "a barrier never waits for our own"
    assert core.missing_for([(1, 5, 3)]) == 0


def test_an_empty_own_batch_changes_nothing() -> None:
    core = _core(robot=1)
    core.on_peer_obs(_obs(1, 7, n=0))
    assert (core.obs_sent, core.stats.restored_samples, core.archive.samples) == (0, 0, 0)


# -- barriers: what is missing ------------------------------------------------------------------


def test_nothing_missing_when_everything_named_is_held() -> None:
    core = _core()
    for seq in range(3):
        core.on_peer_obs(_obs(1, seq))
    core.on_peer_plan(_plan(1, 1), 0.0)
    assert core.missing_ranges([(1, 3, 1)]) == []
    assert core.missing_for([(1, 3, 1)]) == 0
    assert core.missing_ranges([(1, 0, 0), (2, 0, 0)]) == [], "nothing sent, nothing missing"


def test_obs_gaps_are_the_named_seqs_neither_applied_nor_held() -> None:
    core = _core()
    for seq in (0, 1, 3):
        core.on_peer_obs(_obs(1, seq))
    assert core.missing_ranges([(1, 5, 0)]) == [Gap(1, "obs", 2, 3), Gap(1, "obs", 4, 5)]
    assert core.missing_for([(1, 5, 0)]) == 2
    assert core.missing_ranges([(1, 2, 0)]) == [], "only seqs below what the barrier names"
    # A peer never heard from: everything it sent is missing.
    assert core.missing_ranges([(3, 2, 0)]) == [Gap(3, "obs", 0, 2)]

    core.release([(1, 4, 0)], 1.0)  # applies 0, 1 and 3
    assert core.archive.samples == 9
    assert core.missing_ranges([(1, 6, 0)]) == [Gap(1, "obs", 2, 3), Gap(1, "obs", 4, 6)]
    core.on_peer_obs(_obs(1, 4))  # held, not applied yet
    assert core.missing_ranges([(1, 6, 0)]) == [Gap(1, "obs", 2, 3), Gap(1, "obs", 5, 6)]
    core.on_peer_obs(_obs(1, 2))  # the fill, from history
    core.on_peer_obs(_obs(1, 5))
    assert core.missing_for([(1, 6, 0)]) == 0
    core.release([(1, 6, 0)], 2.0)
    assert core.missing_for([(1, 6, 0)]) == 0
    assert core.stats.gaps_filled == 1


def test_of_plans_only_the_newest_named_counts() -> None:
    core = _core()
    core.on_peer_plan(_plan(1, 3), 0.0)  # 1 and 2 never came
    assert core.missing_ranges([(1, 0, 3)]) == []
    assert core.missing_ranges([(1, 0, 4)]) == [Gap(1, "plan", 4, 5)]
    assert core.missing_for([(1, 0, 4)]) == 1
    core.release([(1, 0, 3)], 0.5)
    assert core.missing_ranges([(1, 0, 3)]) == [], "applied now, no longer held"
    assert core.missing_ranges([(1, 0, 2)]) == [], "an older plan is superseded"
    core.on_peer_plan(_plan(1, 4), 0.6)
    assert core.missing_for([(1, 0, 4)]) == 0


def test_a_gone_peer_is_not_waited_for_and_a_returning_one_numbers_plans_from_one() -> None:
    core = _core()
    _running(core)
    _pose(core, 0.0)
    for seq in (1, 2, 3):
        core.on_peer_plan(_plan(1, seq, x=0.1 * seq), 0.0)
    core.release([(1, 0, 3)], 0.0)
    (neighbour,) = core.peers.neighbours(0.0)
    assert neighbour.x == pytest.approx(0.3)

    core.on_peer_left(1, 0.5)
    assert core.stats.peers_forgotten == [(1, 0.5, "left")]
    assert core.missing_ranges([(1, 9, 5), (2, 1, 0)]) == [Gap(2, "obs", 0, 1)]
    assert core.peers.neighbours(0.5) == []

    core.on_peer_joined(1)  # restarted: its plans count from 1 again
    assert core.missing_ranges([(1, 0, 1)]) == [Gap(1, "plan", 1, 2)]
    core.on_peer_plan(_plan(1, 1, x=-0.4), 0.6)
    assert core.missing_ranges([(1, 0, 1)]) == []
    core.release([(1, 0, 1)], 0.6)
    (neighbour,) = core.peers.neighbours(0.6)
    assert neighbour.x == pytest.approx(-0.4)
    request = _decide(core, 0.6)
    assert request.forgotten == [1]
    assert core.algorithm.peer_plans == {1: (0.5, 0.5)}, "the plan after it came back"


def test_a_returning_peer_is_accepted_in_real_time_too() -> None:
    core = _core(barriers=False)
    core.on_peer_plan(_plan(1, 5, x=0.2), 0.0)
    core.on_peer_left(1)
    core.on_peer_joined(1)
    core.on_peer_plan(_plan(1, 1, x=-0.2), 0.1)
    (neighbour,) = core.peers.neighbours(0.1)
    assert neighbour.x == pytest.approx(-0.2)
    assert core.stats.peers_forgotten == [], "no clock time given, nothing recorded"


# -- real time: gaps seen on arrival, late fills ------------------------------------------------


def test_gaps_seen_in_real_time_are_taken_once_and_late_fills_counted() -> None:
    core = _core(barriers=False)
    core.on_peer_obs(_obs(1, 0))
    assert core.take_gaps() == []
    core.on_peer_obs(_obs(1, 4))
    core.on_peer_obs(_obs(2, 1))  # robot 2's first batch, seq 0 lost
    assert core.take_gaps() == [Gap(1, "obs", 1, 4), Gap(2, "obs", 0, 1)]
    assert core.take_gaps() == []
    assert core.stats.obs_gaps == 2
    for seq in (2, 1, 3):
        core.on_peer_obs(_obs(1, seq))
    core.on_peer_obs(_obs(1, 3))  # a repeated fill
    core.on_peer_obs(_obs(1, 5))  # the next one: neither a gap nor a fill
    assert core.stats.gaps_filled == 3
    assert core.take_gaps() == []
    assert core.stats.obs_gaps == 2
    assert core.stats.peer_samples == 3 * 7
    assert sorted(core.archive.batches[1]) == [0, 1, 2, 3, 4, 5]


def test_plan_samples_count_own_flushed_and_peers_observations() -> None:
    core = _core(barriers=False)
    core.on_peer_obs(_obs(1, 0, n=3))
    core.on_peer_obs(_obs(3, 0, n=4))
    core.on_peer_obs(_obs(3, 0, n=4))  # repeated
    _running(core)
    _pose(core, 0.0)
    _mic(core, 0.0)
    out = core.step(0.0, DT)
    assert out.obs is not None and len(out.obs.t) == 1
    assert out.plan is not None and out.plan.samples == 8 == core.archive.samples
    assert out.plan.samples == core.stats.samples + core.stats.peer_samples
    _decide(core, 0.0, (0.5, 0.0))
    core.on_peer_obs(_obs(1, 1, n=2))
    plans: list[Plan] = []
    for i in range(1, 40):
        now = i * DT
        _pose(core, now)
        _mic(core, now)
        out = core.step(now, DT)
        if out.plan is not None:
            plans.append(out.plan)
    assert len(plans) >= 3
    assert plans[-1].samples == core.archive.samples
    assert core.archive.samples == core.stats.peer_samples + sum(
        len(b.t) for b in core.archive.batches[0].values()
    )
    assert [p.samples for p in plans] == sorted(p.samples for p in plans)


# -- peers that go silent -----------------------------------------------------------------------


def test_a_silent_peer_is_forgotten_once_and_told_again_when_it_speaks() -> None:
    core = _holding(waypoint=(0.0, 0.0), barriers=False)
    core.on_peer_plan(_plan(1, 1, waypoint=(0.5, 0.5)), 0.0)
    core.on_peer_plan(_plan(2, 1, waypoint=(-0.5, 0.5)), 0.0)
    first = _decide(core, 0.02)
    assert sorted(first.peer_plans) == [(1, (0.5, 0.5)), (2, (-0.5, 0.5))]
    algorithm = core.algorithm
    assert algorithm.peer_plans == {1: (0.5, 0.5), 2: (-0.5, 0.5)}

    core.on_peer_plan(_plan(2, 2, waypoint=(-0.5, 0.5)), 0.6)  # robot 2 keeps talking
    _step(core, 0.5)
    _step(core, PEER_FORGET_S)
    assert core.stats.peers_forgotten == [], "not older than PEER_FORGET_S yet"
    late = PEER_FORGET_S + 0.05
    _step(core, late)
    for i in range(1, 5):
        _step(core, late + 0.1 * i)
    assert core.stats.peers_forgotten == [(1, late, "silent")]
    assert core.stats.stale_peers_forgotten == 1
    request = _decide(core, 1.5)
    assert request.forgotten == [1]
    assert algorithm.peer_plans == {2: (-0.5, 0.5)}
    _step(core, 2.0)  # robot 2 has been silent since 0.6

    # Its next plan, even with the same waypoint, is told again; the one after is not news.
    core.on_peer_plan(_plan(1, 2, waypoint=(0.5, 0.5)), 2.5)
    request = _decide(core, 2.5)
    assert (1, (0.5, 0.5)) in request.peer_plans
    assert request.forgotten == [2], "robot 2 went silent meanwhile"
    assert algorithm.peer_plans == {1: (0.5, 0.5)}
    core.on_peer_plan(_plan(1, 3, waypoint=(0.5, 0.5)), 2.6)
    assert _decide(core, 2.6).peer_plans == []
    # Silent again: forgotten again.
    _step(core, 2.6 + PEER_FORGET_S + 0.05)
    assert [(robot, why) for robot, _, why in core.stats.peers_forgotten] == [
        (1, "silent"),
        (2, "silent"),
        (1, "silent"),
    ]


def test_silent_peers_are_not_forgotten_before_the_mission_runs() -> None:
    core = _core(barriers=False)
    core.on_peer_plan(_plan(1, 1), 0.0)
    _step(core, 5.0)
    assert core.stats.peers_forgotten == []


# -- the supervisor -----------------------------------------------------------------------------


def test_without_the_supervisor_the_robot_stands_still() -> None:
    core = _holding(waypoint=(0.6, 0.0))
    out = _step(core, 0.02)
    assert out.activity == "driving" and out.v > 0
    core.on_supervisor(False)
    for now in (0.04, 0.06, 0.08):
        out = _step(core, now)
        assert (out.v, out.omega, out.activity, out.wants_decision) == (0.0, 0.0, "stopped", False)
    assert core.stats.supervisor_stops == 3
    assert core.running and core.waypoint is not None
    core.on_supervisor(True)
    out = _step(core, 0.1)
    assert out.activity == "driving" and out.v > 0
    assert core.stats.supervisor_stops == 3


def test_a_silent_mission_stops_the_robot_after_mission_timeout_s() -> None:
    core = _core()
    core.mission_timeout_s = 2.0
    wall = 1_765_000_000.0
    core.on_mission(MissionState(phase="running", t=0.0), now=wall)
    assert _step(core, wall).wants_decision
    _decide(core, wall, (0.6, 0.0))
    out = _step(core, wall + 1.9)
    assert out.activity == "driving" and out.v > 0
    out = _step(core, wall + 2.1)
    assert (out.v, out.omega, out.activity) == (0.0, 0.0, "stopped")
    assert core.stats.supervisor_stops == 1
    core.on_mission(MissionState(phase="running", t=2.2), now=wall + 2.2)
    out = _step(core, wall + 2.3)
    assert out.activity == "driving" and out.v > 0
    request = core.begin_decision(wall + 2.3)
    assert request is not None and request.t == pytest.approx(2.3), "the start is kept"


def test_with_a_mission_timeout_a_mission_never_heard_on_the_wall_clock_stops() -> None:
    core = _core()
    core.mission_timeout_s = 2.0
    _running(core)  # no clock reading
    out = _step(core, 0.0)
    assert (out.activity, out.wants_decision) == ("stopped", False)


def test_abort_ends_the_mission_for_good() -> None:
    core = _holding(waypoint=(0.6, 0.0))
    core.abort("supervisor gone")
    assert (core.phase, core.finished, core.running) == ("aborted", True, False)
    assert core.abort_reason == "supervisor gone"
    core.on_mission(MissionState(phase="running", t=1.0))
    core.abort("again")
    assert core.abort_reason == "supervisor gone"
    for now in (0.02, 0.5, 1.0):
        out = _step(core, now)
        assert (out.v, out.omega, out.activity, out.wants_decision) == (0.0, 0.0, "stopped", False)
    assert core.begin_decision(1.0) is None


def test_abort_after_the_mission_ended_keeps_its_end() -> None:
    core = _core()
    core.on_mission(MissionState(phase="found", t=3.0, who=1))
    core.abort("late")
    assert (core.phase, core.abort_reason) == ("found", "")


@pytest.mark.parametrize("how", ["restarted", "silent"])
def test_a_peer_back_before_the_next_decision_keeps_its_plan(how: str) -> None:
    """Forgetting and the plan after it reach the algorithm in that order."""
    core = _holding(waypoint=(0.0, 0.0), barriers=False)
    core.on_peer_plan(_plan(1, 4, waypoint=(0.5, 0.5)), 0.0)
    _decide(core, 0.02)
    assert core.algorithm.peer_plans == {1: (0.5, 0.5)}
    if how == "restarted":
        core.on_peer_left(1, 0.5)
        core.on_peer_joined(1)
    else:
        _step(core, PEER_FORGET_S + 0.1)
    core.on_peer_plan(_plan(1, 1 if how == "restarted" else 5, waypoint=(-0.5, 0.5)), 1.2)
    request = _decide(core, 1.2)
    assert request.forgotten == [1]
    assert core.algorithm.peer_plans == {1: (-0.5, 0.5)}


def test_a_plan_told_before_the_peer_left_is_forgotten() -> None:
    core = _holding(waypoint=(0.0, 0.0), barriers=False)
    core.on_peer_plan(_plan(1, 1, waypoint=(0.5, 0.5)), 0.0)
    core.on_peer_left(1, 0.1)
    assert _decide(core, 0.2).forgotten == [1]
    assert core.algorithm.peer_plans == {}
