"""The e-puck bridge's motor watchdog: zero unless everything says go, and fenced."""

from __future__ import annotations

import math

import pytest

from bridges.epuck.guard import STOPPED, MotorGuard
from swarm_agent.config import Arena
from swarm_agent.epuck import twist_to_steps
from swarm_agent.geofence import Geofence


def _running_guard(now: float = 0.0) -> MotorGuard:
    guard = MotorGuard(cmd_timeout_s=0.5, mission_timeout_s=2.0)
    guard.on_agent(True)
    guard.on_mission("running", now)
    guard.on_cmd(0.1, 0.5, now, pose_t=41.5)
    return guard


def test_a_fresh_command_of_a_live_agent_drives() -> None:
    decision = _running_guard().decide(0.1)
    assert decision.reason == "cmd"
    assert (decision.left, decision.right) == twist_to_steps(0.1, 0.5)
    assert decision.moving and decision.pose_t == 41.5


def test_nothing_moves_before_anything_arrived() -> None:
    decision = MotorGuard().decide(0.0)
    assert not decision.moving and decision.reason == "agent-gone"


def test_a_stale_command_stops() -> None:
    guard = _running_guard()
    assert guard.decide(0.5).reason == "cmd"
    decision = guard.decide(0.51)
    assert not decision.moving and decision.reason == "no-cmd"
    assert guard.next_change(0.2) == pytest.approx(0.5)


def test_the_agent_leaving_stops_and_its_old_command_is_forgotten() -> None:
    guard = _running_guard()
    guard.on_agent(False)
    assert guard.decide(0.1).reason == "agent-gone"
    guard.on_agent(True)
    assert guard.decide(0.1).reason == "no-cmd"  # back, but it must command again
    guard.on_cmd(0.05, 0.0, 0.2)
    assert guard.decide(0.2).moving


@pytest.mark.parametrize("phase", ["waiting", "found", "timeout", "aborted"])
def test_only_a_running_mission_moves(phase: str) -> None:
    guard = _running_guard()
    guard.on_mission(phase, 0.1)
    decision = guard.decide(0.2)
    assert not decision.moving and decision.reason == "mission-not-running"


def test_a_silent_supervisor_stops_the_robot() -> None:
    guard = _running_guard()
    guard.on_cmd(0.1, 0.0, 2.1)
    assert guard.decide(2.1).reason == "no-mission"
    assert MotorGuard().next_change(0.0) is None


def test_shutdown_wins_over_everything() -> None:
    guard = _running_guard()
    guard.shutdown()
    guard.on_cmd(0.1, 0.0, 0.1)
    assert guard.decide(0.1).reason == "shutdown"


# -- the geofence ---------------------------------------------------------------------------

FENCE = Geofence.around(Arena())  # x and y in [-1.1, 1.1]


def _fenced_guard(x: float, y: float, yaw: float, v: float, omega: float = 0.0) -> MotorGuard:
    guard = MotorGuard(cmd_timeout_s=0.5, mission_timeout_s=2.0, fence=FENCE, pose_timeout_s=0.25)
    guard.on_agent(True)
    guard.on_mission("running", 0.0)
    guard.on_pose(x, y, yaw, t=100.0, now=0.0)
    guard.on_cmd(v, omega, 0.0, pose_t=7.0)
    return guard


def test_a_fenced_command_inside_the_arena_drives_unchanged() -> None:
    decision = _fenced_guard(0.0, 0.0, 0.0, 0.1, 0.5).decide(0.1)
    assert decision.reason == "cmd" and decision.commanded
    assert (decision.left, decision.right) == twist_to_steps(0.1, 0.5)


def test_beyond_the_fence_a_command_outward_only_turns() -> None:
    decision = _fenced_guard(1.2, 0.0, 0.0, 0.1, 1.0).decide(0.1)
    assert decision.reason == "geofence" and decision.commanded and decision.pose_t == 7.0
    assert (decision.left, decision.right) == twist_to_steps(0.0, 1.0)
    assert decision.left == -decision.right != 0  # turning on the spot
    reversing = _fenced_guard(1.2, 0.0, math.pi, -0.1).decide(0.1)  # backing out
    assert (reversing.left, reversing.right, reversing.reason) == (0, 0, "geofence")


def test_beyond_the_fence_a_command_back_inward_drives() -> None:
    decision = _fenced_guard(1.2, 0.0, math.pi, 0.1).decide(0.1)
    assert decision.reason == "cmd"
    assert (decision.left, decision.right) == twist_to_steps(0.1, 0.0)


def test_without_a_fresh_pose_the_fence_cannot_be_checked_and_the_robot_stops() -> None:
    guard = MotorGuard(fence=FENCE, pose_timeout_s=0.25)
    guard.on_agent(True)
    guard.on_mission("running", 0.0)
    guard.on_cmd(0.1, 0.0, 0.0)
    assert guard.decide(0.0) == STOPPED["no-pose"]  # never had one
    guard.on_pose(0.0, 0.0, 0.0, t=5.0, now=0.0)
    assert guard.decide(0.25).reason == "cmd"
    assert guard.next_change(0.1) == pytest.approx(0.25)
    guard.on_cmd(0.1, 0.0, 0.3)
    assert guard.decide(0.3) == STOPPED["no-pose"]  # 0.3 s old
    guard.on_pose(0.0, 0.0, 0.0, t=5.0, now=0.3)  # the same frame again is not news
    assert guard.decide(0.3) == STOPPED["no-pose"]
    guard.on_pose(0.0, 0.0, 0.0, t=5.01, now=0.3)
    assert guard.decide(0.3).reason == "cmd"


def test_the_other_guards_come_before_the_pose() -> None:
    guard = MotorGuard(fence=FENCE)
    guard.on_mission("running", 0.0)
    assert guard.decide(0.0).reason == "agent-gone"
    guard.on_agent(True)
    assert guard.decide(0.0).reason == "no-cmd"


def test_without_a_fence_poses_do_not_matter() -> None:
    guard = _running_guard()
    guard.on_pose(5.0, 5.0, 0.0, t=1.0, now=0.0)  # far outside any arena
    assert guard.decide(0.4).reason == "cmd"  # and stale by now: still no no-pose
