"""AgentCore, the robot's mission loop without I/O: safety stops, decisions, driving,
sampling, sharing with peers and the end of the mission."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from sim.world import integrate_unicycle
from swarm_agent.algorithms.base import Proposal
from swarm_agent.cli import build_core
from swarm_agent.config import MissionFile, parse_mission
from swarm_agent.core import AgentCore, StepOutput
from swarm_agent.geofence import Geofence
from swarm_agent.protocol import MicPacket, MissionState, ObsBatch, Plan, Pose

DT = 0.02
MISSION = MissionFile()
SETTINGS = MISSION.agent
ARENA = MISSION.arena
AMPLITUDE = 1000
EXPECTED_SPL = SETTINGS.calibration.offset_db + SETTINGS.calibration.gain_db * math.log10(AMPLITUDE)


def _core(robot: int = 0, seed: int = 3) -> AgentCore:
    return build_core(robot, MissionFile(), "pso", seed)


def _running(core: AgentCore, now: float = 0.0) -> None:
    core.on_mission(MissionState(phase="running", t=now))


def _pose(core: AgentCore, now: float, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> None:
    core.on_pose(Pose(t=now, x=x, y=y, yaw=yaw), now)


def _mic(core: AgentCore, now: float, amplitude: int = AMPLITUDE) -> None:
    core.on_mic(MicPacket(t=now, amplitudes=(amplitude,) * 4), now)


def _holding(robot: int = 0, *, waypoint: tuple[float, float]) -> AgentCore:
    """A running core at the origin that was just given ``waypoint``."""
    core = _core(robot=robot)
    _running(core)
    _pose(core, 0.0)
    core.step(0.0, DT)
    core.begin_decision(0.0)
    core.finish_decision(Proposal(waypoint=waypoint), 0.0, charge_s=0.0)
    return core


def _decide(core: AgentCore, now: float) -> Proposal:
    request = core.begin_decision(now)
    assert request is not None
    proposal = core.run_decision(request)
    core.finish_decision(proposal, now, charge_s=0.0)
    return proposal


def _obs(robot: int, seq: int, n: int = 3, t0: float = 0.0) -> ObsBatch:
    fields: dict[str, Any] = {
        "robot": robot,
        "seq": seq,
        "t": [t0 + 0.1 * i for i in range(n)],
        "x": [0.1 * i for i in range(n)],
        "y": [0.0] * n,
        "spl": [60.0 + i for i in range(n)],
    }
    if "stamp" in ObsBatch.__struct_fields__:
        fields["stamp"] = t0
    return ObsBatch(**fields)


def _plan(robot: int, seq: int, t: float, x: float, y: float, **kw: Any) -> Plan:
    fields: dict[str, Any] = {
        "yaw": math.pi,
        "waypoint": (0.5, 0.5),
        "activity": "driving",
        "algorithm": "pso",
    }
    fields.update(kw)
    return Plan(robot=robot, seq=seq, t=t, x=x, y=y, **fields)


@dataclass
class Loop:
    """A tiny closed loop: the core's twist moves a perfect unicycle; poses and microphone
    packets are fed back every control period."""

    core: AgentCore
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    t: float = 0.0
    mic_every: int = 1
    mic_per_step: int = 1
    outputs: list[StepOutput] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    poses: dict[float, tuple[float, float]] = field(default_factory=dict)
    decisions: int = 0
    ticks: int = 0

    def run(self, seconds: float, *, decide: bool = True) -> list[StepOutput]:
        new: list[StepOutput] = []
        for _ in range(round(seconds / DT)):
            self.ticks += 1
            self.t = self.ticks * DT
            _pose(self.core, self.t, self.x, self.y, self.yaw)
            self.poses[self.t] = (self.x, self.y)
            if self.ticks % self.mic_every == 0:
                for _ in range(self.mic_per_step):
                    _mic(self.core, self.t)
            out = self.core.step(self.t, DT)
            if out.wants_decision and decide:
                _decide(self.core, self.t)
                self.decisions += 1
            self.x, self.y, self.yaw = integrate_unicycle(
                self.x, self.y, self.yaw, v=out.v, omega=out.omega, dt=DT
            )
            new.append(out)
            self.times.append(self.t)
        self.outputs += new
        return new


# -- safety: nothing moves unless the mission runs and the pose is fresh -------------------------


def test_zero_command_while_the_mission_is_waiting() -> None:
    core = _core()
    for i in range(50):
        now = i * DT
        _pose(core, now)
        _mic(core, now)
        out = core.step(now, DT)
        assert (out.v, out.omega) == (0.0, 0.0)
        assert out.activity == "waiting"
        assert not out.wants_decision
    core.on_mission(MissionState(phase="waiting", t=1.0))
    assert core.step(1.0, DT).activity == "waiting"
    assert core.begin_decision(1.0) is None
    assert core.stats.samples == 0


def test_stale_pose_stops_the_robot() -> None:
    core = _core()
    _running(core)
    loop = Loop(core)
    outs = loop.run(2.0)
    assert any(o.v > 0 for o in outs), "the robot never drove"
    last_pose_at = loop.t
    # Still fresh just inside the timeout...
    out = core.step(last_pose_at + SETTINGS.pose_timeout_s - 0.01, DT)
    assert out.activity != "stopped"
    # ...and stopped once the pose is older than agent.pose_timeout_s.
    stops = core.stats.stale_pose_stops
    for dt in (0.26, 0.3, 1.0, 5.0):
        out = core.step(last_pose_at + dt, DT)
        assert (out.v, out.omega, out.activity) == (0.0, 0.0, "stopped")
        assert not out.wants_decision
    assert core.stats.stale_pose_stops == stops + 4
    # A fresh pose brings it back.
    _pose(core, last_pose_at + 5.0, loop.x, loop.y, loop.yaw)
    assert core.step(last_pose_at + 5.0, DT).activity != "stopped"


def test_a_robot_pushed_out_of_the_fence_turns_back_without_driving_further_out() -> None:
    # Waypoints are clamped into the arena, so only a pose outside can trip the fence:
    # beyond x_max + margin, heading 55 degrees left of the way back, which still points out.
    fence = Geofence.around(ARENA)
    core = _holding(waypoint=(0.5, 0.9))
    x, y = fence.x_max + 0.05, 0.0
    yaw = math.atan2(0.9 - y, 0.5 - x) - math.radians(55.0)
    assert math.cos(yaw) > 0.3  # the heading points out of the fence
    loop = Loop(core, x=x, y=y, yaw=yaw)
    first = loop.run(DT, decide=False)[0]
    assert first.activity == "driving" and first.v == 0.0 and first.omega > 0.0
    assert core.stats.geofence_steps == 1
    outs = loop.run(3.0, decide=False)
    outside = [fence.outside(px, py) for px, py in loop.poses.values()]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(outside))
    assert outside[-1] == 0.0 and any(o.v > 0.0 for o in outs)  # turned, then drove back in
    assert core.stats.geofence_steps > 1


def test_driving_inside_the_arena_never_trips_the_fence() -> None:
    core = _holding(waypoint=(ARENA.x_max - SETTINGS.arena_margin_m, 0.0))
    outs = Loop(core).run(10.0, decide=False)
    assert any(o.v > 0.1 for o in outs)
    assert core.stats.geofence_steps == 0


def test_stale_pose_before_the_first_decision_wants_no_decision() -> None:
    core = _core()
    _running(core)
    _pose(core, 0.0)
    out = core.step(0.3, DT)
    assert (out.v, out.omega, out.activity, out.wants_decision) == (0.0, 0.0, "stopped", False)


def test_an_older_pose_does_not_refresh() -> None:
    core = _core()
    _running(core)
    core.on_pose(Pose(t=1.0, x=0.0, y=0.0, yaw=0.0), 1.0)
    core.on_pose(Pose(t=0.5, x=0.3, y=0.3, yaw=0.0), 1.2)
    assert core.pose is not None and core.pose.t == 1.0
    assert core.step(1.3, DT).activity == "stopped"


def test_a_repeated_pose_does_not_refresh() -> None:
    """A mocap bridge stuck on its last frame must not keep the robot driving."""
    core = _core()
    _running(core)
    for now in (1.0, 1.1, 1.2, 1.3):
        core.on_pose(Pose(t=1.0, x=0.0, y=0.0, yaw=0.0), now)
    assert core.step(1.3, DT).activity == "stopped"


def test_no_pose_at_all_is_stopped() -> None:
    core = _core()
    _running(core)
    out = core.step(0.0, DT)
    assert (out.v, out.omega, out.activity) == (0.0, 0.0, "stopped")
    assert core.begin_decision(0.0) is None


# -- deciding and driving --------------------------------------------------------------------


def test_first_running_step_wants_a_decision() -> None:
    core = _core()
    _running(core)
    _pose(core, 0.0)
    out = core.step(0.0, DT)
    assert out.wants_decision
    assert (out.v, out.omega) == (0.0, 0.0)
    assert out.activity == "planning"
    assert out.plan is not None and out.plan.activity == "planning"
    request = core.begin_decision(0.0)
    assert request is not None and request.position == (0.0, 0.0)
    # While the decision is pending the robot stands still and does not ask again.
    _pose(core, DT)
    out = core.step(DT, DT)
    assert (out.v, out.omega, out.activity, out.wants_decision) == (0.0, 0.0, "planning", False)
    assert core.begin_decision(DT) is None


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
@pytest.mark.parametrize("start", [(0.0, 0.0), (0.9, 0.9), (-0.93, 0.2)])
def test_decision_gives_a_waypoint_inside_the_arena_and_the_robot_drives(
    seed: int, start: tuple[float, float]
) -> None:
    core = _core(seed=seed)
    _running(core)
    _pose(core, 0.0, *start)
    assert core.step(0.0, DT).wants_decision
    _decide(core, 0.0)
    margin = SETTINGS.arena_margin_m
    if core.waypoint is None:
        # A null move is allowed (the robot holds), but then it must ask again later.
        loop = Loop(core, x=start[0], y=start[1])
        loop.run(3.0, decide=False)
        assert any(o.wants_decision for o in loop.outputs)
        return
    wx, wy = core.waypoint
    assert ARENA.contains(wx, wy, margin)
    # Facing the waypoint, the next step drives towards it.
    yaw = math.atan2(wy - start[1], wx - start[0])
    _pose(core, DT, *start, yaw=yaw)
    out = core.step(DT, DT)
    assert out.activity == "driving"
    assert out.v > 0
    assert not out.wants_decision


def test_robot_reaches_its_waypoint_and_asks_again() -> None:
    core = _core(seed=5)
    _running(core)
    loop = Loop(core, yaw=2.0)
    loop.run(DT, decide=True)
    assert loop.decisions == 1 and core.waypoint is not None
    target = core.waypoint
    start_distance = math.hypot(target[0], target[1])
    for _ in range(int(60 / DT)):
        loop.run(DT, decide=False)
        if loop.outputs[-1].wants_decision:
            break
    else:
        pytest.fail("the robot never arrived at its waypoint")
    assert math.hypot(loop.x - target[0], loop.y - target[1]) <= SETTINGS.waypoint_tolerance_m
    assert any(o.activity == "driving" and o.v > 0 for o in loop.outputs)
    assert start_distance > SETTINGS.waypoint_tolerance_m


def test_waypoint_is_clamped_into_the_arena() -> None:
    core = _holding(waypoint=(5.0, -5.0))
    margin = SETTINGS.arena_margin_m
    assert core.waypoint == pytest.approx((ARENA.x_max - margin, ARENA.y_min + margin))


def test_non_finite_proposal_holds_the_robot() -> None:
    core = _holding(waypoint=(math.nan, 0.5))
    assert core.waypoint is None
    _pose(core, 0.5)
    out = core.step(0.5, DT)
    assert (out.v, out.omega, out.activity) == (0.0, 0.0, "holding")


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (math.inf, 1.0), "xy", None, (1.0,)])
def test_a_bad_expected_source_is_dropped_and_plans_still_go_out(bad: Any) -> None:
    core = _core()
    _running(core)
    _pose(core, 0.0)
    core.step(0.0, DT)
    core.begin_decision(0.0)
    core.finish_decision(Proposal(waypoint=(0.5, 0.5), expected_source=bad), 0.0, charge_s=0.0)
    assert core.expected_source is None
    _pose(core, 0.02)
    out = core.step(0.02, DT)
    assert out.plan is not None and out.plan.expected_source is None
    assert core.plans_sent == out.plan.seq


def test_a_numpy_expected_source_becomes_plain_floats() -> None:
    core = _core()
    _running(core)
    _pose(core, 0.0)
    core.step(0.0, DT)
    core.begin_decision(0.0)
    source = np.array([0.25, -0.5], dtype=np.float32)
    core.finish_decision(Proposal(waypoint=(0.5, 0.5), expected_source=source), 0.0, charge_s=0.0)
    assert core.expected_source == (0.25, -0.5)
    assert all(type(v) is float for v in core.expected_source)


@pytest.mark.parametrize("factor", [0.0, 0.5, 1.0])
def test_planning_time_is_charged_as_standing_still(factor: float) -> None:
    """agent.planning_time_charge scales the planning time into a hold."""
    mission = parse_mission({"agent": {"planning_time_charge": factor}})
    core = build_core(0, mission, "pso", 3)
    _running(core)
    _pose(core, 0.0)
    core.step(0.0, DT)
    core.begin_decision(0.0)
    core.finish_decision(Proposal(waypoint=(0.5, 0.0)), 0.0, charge_s=0.4)
    hold = 0.4 * factor
    for now in (0.02, 0.1, 0.19, 0.3, 0.38):
        _pose(core, now)
        out = core.step(now, DT)
        if now < hold:
            assert (out.v, out.omega, out.activity) == (0.0, 0.0, "holding"), now
        else:
            assert out.activity == "driving", now
    _pose(core, 0.45)
    out = core.step(0.45, DT)
    assert out.activity == "driving" and out.v > 0


# -- sampling and sharing -----------------------------------------------------------------------


@pytest.mark.parametrize(("mic_every", "mic_per_step"), [(1, 1), (1, 2), (2, 1)])
def test_samples_at_the_sample_rate_in_consecutive_batches(
    mic_every: int, mic_per_step: int
) -> None:
    """Mic packets at 50, 100 (two per period) and 25 Hz; samples at agent.sample_rate_hz."""
    core = _core(robot=2)
    _running(core)
    loop = Loop(core, mic_every=mic_every, mic_per_step=mic_per_step)
    seconds = 6.0
    outs = loop.run(seconds)
    batches = [o.obs for o in outs if o.obs is not None]
    assert len(batches) >= 4
    assert [b.seq for b in batches] == list(range(len(batches)))
    assert all(b.robot == 2 for b in batches)
    times = [t for b in batches for t in b.t]
    for b in batches:
        assert len(b.t) == len(b.x) == len(b.y) == len(b.spl) > 0
        for t, x, y in zip(b.t, b.x, b.y, strict=True):
            assert (x, y) == pytest.approx(loop.poses[t])
        assert b.spl == pytest.approx([EXPECTED_SPL] * len(b.spl), abs=1e-6)
    gaps = [b - a for a, b in itertools.pairwise(times)]
    period = 1.0 / SETTINGS.sample_rate_hz
    mic_period = DT * mic_every
    assert min(gaps) >= period * 0.99
    assert max(gaps) <= period + mic_period + 1e-9
    # A sample is taken from the first packet at least one sample period after the last.
    effective_period = math.ceil(period / mic_period - 1e-9) * mic_period
    expected = seconds / effective_period
    assert expected - 3 <= core.stats.samples <= expected + 1
    # Every sample is published, except those taken since the last flush (at most one
    # obs_flush_s worth): batches go out on arrival and every obs_flush_s.
    unsent = core.stats.samples - len(times)
    assert 0 <= unsent <= SETTINGS.obs_flush_s / effective_period + 1
    assert core.stats.obs_batches_sent == len(batches)


def test_batches_are_flushed_every_obs_flush_s_while_driving() -> None:
    core = _core()
    _running(core)
    loop = Loop(core)
    loop.run(8.0)
    sent_at = [t for t, o in zip(loop.times, loop.outputs, strict=True) if o.obs is not None]
    spans = [b - a for a, b in itertools.pairwise(sent_at)]
    assert len(spans) >= 6
    assert max(spans) <= SETTINGS.obs_flush_s + DT + 1e-9


def test_no_samples_without_a_running_mission_or_a_fresh_pose() -> None:
    core = _core()
    for i in range(100):
        _pose(core, i * DT)
        _mic(core, i * DT)
    assert core.stats.samples == 0
    _running(core)
    _pose(core, 2.0)
    for i in range(50):
        _mic(core, 3.0 + i * DT)  # the pose is from 2.0: stale
    assert core.stats.samples == 0
    _pose(core, 4.5)
    _mic(core, 4.5)  # fresh again
    assert core.stats.samples == 1


def _release(core: AgentCore, now: float) -> None:
    """Let the core apply what it has received.

    With a simulated clock the core may hold peers' messages until the simulator's next
    barrier; ``release_all`` applies everything held, as a real-time run does."""
    core.release_all(now)
    _pose(core, now)
    core.step(now, DT)


def test_peer_obs_repeated_seq_is_ignored_gaps_are_counted_and_late_fills_taken() -> None:
    core = _holding(robot=0, waypoint=(0.0, 0.0))
    deliveries = [
        (_obs(1, 0, n=3), 3, 0),  # (batch, peer samples, gaps) expected after it
        (_obs(1, 0, n=3), 3, 0),  # repeated seq: ignored
        (_obs(0, 0, n=5), 3, 0),  # our own, echoed back: ignored
        (_obs(1, 3, n=2, t0=1.0), 5, 1),  # seq 1 and 2 are missing: one gap
        (_obs(1, 1, n=4, t0=0.5), 9, 1),  # late (e.g. from history): fills part of it
        (_obs(1, 1, n=4, t0=0.5), 9, 1),  # the same again: ignored
        (_obs(1, 3, n=2, t0=1.0), 9, 1),  # repeated again
        (_obs(2, 0, n=1), 10, 1),  # another peer starts at 0: no gap
        (_obs(1, 4, n=1, t0=2.0), 11, 1),  # the next one: no gap
    ]
    now = 1.0
    for batch, peer_samples, gaps in deliveries:
        core.on_peer_obs(batch)
        _release(core, now)
        now += 0.5
        assert (core.stats.peer_samples, core.stats.obs_gaps) == (peer_samples, gaps), batch
    request = core.begin_decision(now)
    assert request is not None
    assert sorted((robot, len(s)) for robot, s in request.peer_samples) == [
        (1, 1),
        (1, 2),
        (1, 3),
        (1, 4),
        (2, 1),
    ]
    assert core.stats.gaps_filled == 1
    assert [(g.robot, g.first, g.stop) for g in core.take_gaps()] == [(1, 1, 3)]
    assert core.take_gaps() == []
    core.run_decision(request)
    # What was handed over is not handed over again.
    core.finish_decision(Proposal(waypoint=(0.0, 0.0)), now, charge_s=0.0)
    _release(core, now + 1.0)
    again = core.begin_decision(now + 1.0)
    assert again is not None and again.peer_samples == []


def test_peer_plan_makes_a_neighbour_and_leaving_forgets_it() -> None:
    core = _holding(robot=0, waypoint=(0.6, 0.0))
    # Robot 1 (higher id, driving) is right in front: robot 0 yields to it.
    core.on_peer_plan(_plan(1, seq=1, t=0.0, x=0.1, y=0.0, waypoint=(-0.5, 0.0)), 0.5)
    _release(core, 0.5)
    assert [n.robot for n in core.peers.neighbours(0.5)] == [1]
    _pose(core, 0.52)
    out = core.step(0.52, DT)
    assert out.activity == "yielding"
    assert out.v == 0.0
    request = core.begin_decision(0.52)
    assert request is not None and (1, (-0.5, 0.0)) in request.peer_plans
    core.run_decision(request)
    assert core.algorithm.peer_plans == {1: (-0.5, 0.0)}
    core.finish_decision(Proposal(waypoint=(0.6, 0.0)), 0.52, charge_s=0.0)

    core.on_peer_left(1)
    core.on_peer_left(0)  # our own id: nothing to forget
    assert core.peers.neighbours(0.54) == []
    _pose(core, 0.54)
    out = core.step(0.54, DT)
    assert out.activity == "driving" and out.v > 0
    request = core.begin_decision(0.56)
    assert request is not None
    assert request.forgotten == [1]
    core.run_decision(request)
    assert core.algorithm.peer_plans == {}


def test_peer_plan_with_a_repeated_seq_is_ignored() -> None:
    core = _core(robot=0)
    _running(core)
    for plan in (
        _plan(3, seq=5, t=0.0, x=0.5, y=0.5),
        _plan(3, seq=5, t=0.0, x=-0.5, y=-0.5),  # repeated seq
        _plan(3, seq=4, t=0.0, x=-0.6, y=-0.6),  # older
    ):
        core.on_peer_plan(plan, 0.5)
        _release(core, 0.5)
    (neighbour,) = core.peers.neighbours(0.5)
    assert (neighbour.robot, neighbour.x, neighbour.y) == (3, 0.5, 0.5)


# -- the end of the mission ---------------------------------------------------------------------


@pytest.mark.parametrize("phase", ["found", "timeout", "aborted"])
def test_a_final_phase_gives_zero_commands_forever(phase: str) -> None:
    core = _core()
    _running(core)
    loop = Loop(core)
    loop.run(2.0)
    assert any(o.v > 0 for o in loop.outputs)
    samples = core.stats.samples
    core.on_mission(MissionState(phase=phase, t=loop.t, who=1 if phase == "found" else None))
    assert core.finished and not core.running
    outs = loop.run(3.0)
    # A late or replayed "running" does not bring the robot back.
    core.on_mission(MissionState(phase="running", t=loop.t))
    outs += loop.run(3.0)
    for out in outs:
        assert (out.v, out.omega) == (0.0, 0.0)
        assert out.activity == "stopped"
        assert not out.wants_decision
    assert core.phase == phase
    assert core.begin_decision(loop.t) is None
    assert core.stats.samples == samples


def test_a_wall_clock_agent_counts_mission_time_from_the_supervisors_start() -> None:
    core = _core()
    wall = 1_765_000_000.0  # epoch seconds, as the lab's clock reads
    core.on_mission(MissionState(phase="running", t=2.0), now=wall)
    core.on_mission(MissionState(phase="running", t=2.5), now=wall + 0.5)  # later repeats
    _pose(core, wall + 10.0)
    request = core.begin_decision(wall + 10.0)
    assert request is not None
    assert request.t == pytest.approx(12.0)


def test_a_simulated_clock_is_mission_time_already() -> None:
    core = _core()
    _running(core, 0.0)
    _pose(core, 3.0)
    request = core.begin_decision(3.0)
    assert request is not None and request.t == 3.0
