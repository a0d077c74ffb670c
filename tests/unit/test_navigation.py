"""Waypoint following and negotiation, checked in a tiny unicycle simulation."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from swarm_agent.config import AgentSettings, PidGains
from swarm_agent.epuck import MAX_WHEEL_SPEED_MPS, wheel_speeds_mps
from swarm_agent.navigation import (
    CONTACT_DISTANCE_M,
    NavCommand,
    Navigator,
    Neighbour,
    Pid,
    wrap_angle,
)

DT = 0.02
SETTINGS = AgentSettings()


def _within_wheel_limits(cmd: NavCommand) -> bool:
    left, right = wheel_speeds_mps(cmd.v, cmd.omega)
    return max(abs(left), abs(right)) <= MAX_WHEEL_SPEED_MPS + 1e-12


def _drive(
    nav: Navigator,
    pose: tuple[float, float, float],
    waypoint: tuple[float, float],
    neighbours: Sequence[Neighbour] = (),
    seconds: float = 30.0,
) -> tuple[tuple[float, float, float], list[NavCommand], list[tuple[float, float]]]:
    """Integrate unicycle kinematics until arrival (or time out)."""
    x, y, yaw = pose
    commands: list[NavCommand] = []
    path = [(x, y)]
    for _ in range(round(seconds / DT)):
        cmd = nav.command(x, y, yaw, waypoint, DT, neighbours)
        commands.append(cmd)
        if cmd.arrived:
            break
        x += cmd.v * math.cos(yaw) * DT
        y += cmd.v * math.sin(yaw) * DT
        yaw = wrap_angle(yaw + cmd.omega * DT)
        path.append((x, y))
    return (x, y, yaw), commands, path


def test_wrap_angle() -> None:
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert -math.pi <= wrap_angle(math.pi) < math.pi


@pytest.mark.parametrize(
    ("pose", "waypoint"),
    [
        ((0.0, 0.0, 0.0), (0.5, 0.3)),
        ((0.3, -0.2, 2.0), (-0.6, 0.7)),
        ((-0.8, -0.8, -1.0), (0.85, 0.85)),
    ],
)
def test_drives_to_the_waypoint_and_arrives(
    pose: tuple[float, float, float], waypoint: tuple[float, float]
) -> None:
    nav = Navigator(SETTINGS, robot_id=0)
    (x, y, _), commands, _ = _drive(nav, pose, waypoint)
    assert commands[-1].arrived
    assert commands[-1].v == 0.0
    assert commands[-1].omega == 0.0
    assert math.hypot(x - waypoint[0], y - waypoint[1]) <= SETTINGS.waypoint_tolerance_m
    assert all(0.0 <= c.v <= SETTINGS.nominal_speed_mps for c in commands)
    assert all(_within_wheel_limits(c) for c in commands)
    # Roughly straight: the trip takes not much more than distance / nominal speed.
    distance = math.hypot(waypoint[0] - pose[0], waypoint[1] - pose[1])
    assert len(commands) * DT < distance / SETTINGS.nominal_speed_mps + 6.0


def test_turns_in_place_when_the_waypoint_is_behind() -> None:
    nav = Navigator(SETTINGS, robot_id=0)
    cmd = nav.command(0.0, 0.0, 0.0, (-0.5, 0.05), DT, [])
    assert cmd.v == 0.0
    assert cmd.omega > 0.0  # waypoint slightly to the left of straight behind
    assert abs(cmd.omega) <= SETTINGS.max_omega_rps
    # Facing it again (within 60 degrees), the robot drives.
    cmd = nav.command(0.0, 0.0, math.radians(130.0), (-0.5, 0.05), DT, [])
    assert cmd.v > 0.0


def test_no_waypoint_means_stop_and_tolerance_means_arrived() -> None:
    nav = Navigator(SETTINGS, robot_id=0)
    assert nav.command(0.0, 0.0, 0.0, None, DT, []) == NavCommand(0.0, 0.0, False, False)
    cmd = nav.command(0.0, 0.0, 1.0, (0.01, 0.02), DT, [])
    assert cmd == NavCommand(0.0, 0.0, True, False)


def test_speed_never_exceeds_nominal_and_omega_is_bounded() -> None:
    rng = np.random.default_rng(3)
    nav = Navigator(SETTINGS, robot_id=0)
    for _ in range(2000):
        x, y, wx, wy = rng.uniform(-1, 1, 4)
        cmd = nav.command(float(x), float(y), float(rng.uniform(-4, 4)), (wx, wy), DT, [])
        assert 0.0 <= cmd.v <= SETTINGS.nominal_speed_mps
        assert abs(cmd.omega) <= SETTINGS.max_omega_rps
        assert _within_wheel_limits(cmd)


def test_wheel_limits_hold_with_fast_settings() -> None:
    fast = AgentSettings(nominal_speed_mps=MAX_WHEEL_SPEED_MPS, max_omega_rps=20.0)
    nav = Navigator(fast, robot_id=0)
    for yaw in np.linspace(-3.1, 3.1, 63):
        cmd = nav.command(0.0, 0.0, float(yaw), (1.0, 0.0), DT, [])
        assert _within_wheel_limits(cmd)


def test_lower_id_yields_to_a_moving_higher_id_in_front() -> None:
    nav = Navigator(SETTINGS, robot_id=1)
    peer = Neighbour(robot=2, x=0.12, y=0.01, moving=True)
    cmd = nav.command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [peer])
    assert cmd.yielding
    assert cmd.v == 0.0
    assert not cmd.arrived


def test_yielding_has_limited_patience() -> None:
    """A higher id that cannot pass (its waypoint is behind us) must not freeze us forever."""
    nav = Navigator(SETTINGS, robot_id=1, yield_patience_s=1.0)
    stuck = Neighbour(robot=2, x=0.1, y=0.0, moving=True)
    flags = [nav.command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [stuck]).yielding for _ in range(100)]
    assert all(flags[:50])
    assert not any(flags[51:])
    # Once the way is clear the patience is restored.
    nav.command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [])
    assert nav.command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [stuck]).yielding


def test_higher_id_steers_around_at_half_speed() -> None:
    free = Navigator(SETTINGS, robot_id=2).command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [])
    on_left = Neighbour(robot=1, x=0.12, y=0.02, moving=True)
    nav = Navigator(SETTINGS, robot_id=2)
    x, y, yaw = 0.0, 0.0, 0.0
    speeds = []
    for step in range(40):
        cmd = nav.command(x, y, yaw, (1.0, 0.0), DT, [on_left])
        assert not cmd.yielding
        if step == 0:
            assert cmd.omega < 0.0  # peer on the left: turn right
        if math.hypot(on_left.x - x, on_left.y - y) < SETTINGS.safe_distance_m:
            assert cmd.v <= 0.5 * free.v + 1e-12
            speeds.append(cmd.v)
        x += cmd.v * math.cos(yaw) * DT
        y += cmd.v * math.sin(yaw) * DT
        yaw = wrap_angle(yaw + cmd.omega * DT)
    assert max(speeds) > 0.3 * free.v  # it does drive on, not just turn
    assert y < 0.0  # passed on the right
    on_right = Neighbour(robot=1, x=0.12, y=-0.02, moving=True)
    cmd = Navigator(SETTINGS, robot_id=2).command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [on_right])
    assert cmd.omega > 0.0


def test_lower_id_steers_around_a_peer_that_stands_still() -> None:
    nav = Navigator(SETTINGS, robot_id=1)
    parked = Neighbour(robot=2, x=0.12, y=0.02, moving=False)
    cmd = nav.command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [parked])
    assert not cmd.yielding
    assert cmd.omega < 0.0


def test_peers_behind_far_or_self_are_ignored() -> None:
    free = Navigator(SETTINGS, robot_id=1).command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [])
    peers = [
        Neighbour(robot=5, x=-0.1, y=0.0, moving=True),  # behind
        Neighbour(robot=6, x=0.5, y=0.0, moving=True),  # far ahead
        Neighbour(robot=1, x=0.05, y=0.0, moving=True),  # our own report
    ]
    cmd = Navigator(SETTINGS, robot_id=1).command(0.0, 0.0, 0.0, (1.0, 0.0), DT, peers)
    assert cmd == free


@pytest.mark.parametrize(("me", "moving"), [(1, True), (3, True), (1, False), (3, False)])
def test_nobody_drives_into_a_close_body(me: int, moving: bool) -> None:
    nav = Navigator(SETTINGS, robot_id=me)
    for bearing_deg in (-85.0, -40.0, 0.0, 30.0, 85.0):
        b = math.radians(bearing_deg)
        d = CONTACT_DISTANCE_M - 0.002
        peer = Neighbour(robot=2, x=d * math.cos(b), y=d * math.sin(b), moving=moving)
        cmd = nav.command(0.0, 0.0, 0.0, (1.0, 0.0), DT, [peer])
        assert cmd.v == 0.0, bearing_deg


def test_goes_around_a_parked_robot_without_touching_it() -> None:
    parked = Neighbour(robot=9, x=0.4, y=0.0, moving=False)
    nav = Navigator(SETTINGS, robot_id=0)
    _, commands, path = _drive(nav, (0.0, 0.0, 0.0), (0.8, 0.0), [parked], seconds=60.0)
    assert commands[-1].arrived
    closest = min(math.hypot(px - parked.x, py - parked.y) for px, py in path)
    assert closest >= CONTACT_DISTANCE_M - SETTINGS.nominal_speed_mps * DT


def test_head_on_meeting_resolves() -> None:
    """Two robots on a collision course both get through, and never touch."""
    low, high = Navigator(SETTINGS, robot_id=1), Navigator(SETTINGS, robot_id=2)
    a = [-0.4, 0.0, 0.0]
    b = [0.4, 0.0, math.pi]
    goal_a, goal_b = (0.4, 0.0), (-0.4, 0.0)
    done_a = done_b = False
    closest = math.inf
    saw_yield = False
    for _ in range(round(60.0 / DT)):
        ca = low.command(a[0], a[1], a[2], goal_a, DT, [Neighbour(2, b[0], b[1], not done_b)])
        cb = high.command(b[0], b[1], b[2], goal_b, DT, [Neighbour(1, a[0], a[1], not done_a)])
        saw_yield = saw_yield or ca.yielding
        done_a, done_b = done_a or ca.arrived, done_b or cb.arrived
        if done_a and done_b:
            break
        for pose, cmd in ((a, ca), (b, cb)):
            pose[0] += cmd.v * math.cos(pose[2]) * DT
            pose[1] += cmd.v * math.sin(pose[2]) * DT
            pose[2] = wrap_angle(pose[2] + cmd.omega * DT)
        closest = min(closest, math.hypot(a[0] - b[0], a[1] - b[1]))
    assert done_a and done_b
    assert saw_yield
    assert closest >= CONTACT_DISTANCE_M - 2 * SETTINGS.nominal_speed_mps * DT


def test_waypoint_change_resets_the_controllers() -> None:
    gains = AgentSettings(heading=PidGains(kp=2.0, ki=1.0, kd=0.05))
    used = Navigator(gains, robot_id=0)
    for _ in range(50):
        used.command(0.0, 0.0, 0.0, (0.0, 1.0), DT, [])
    fresh = Navigator(gains, robot_id=0)
    new = (1.0, -0.2)
    assert used.command(0.0, 0.0, 0.0, new, DT, []) == fresh.command(0.0, 0.0, 0.0, new, DT, [])


def test_pid_anti_windup_recovers_quickly() -> None:
    pid = Pid(PidGains(kp=1.0, ki=1.0), limit=1.0)
    for _ in range(1000):
        assert pid.update(10.0, 0.01) == 1.0
    # Without anti-windup the integral would hold ~100 and keep the output at +1.
    assert pid.update(-0.5, 0.01) < 0.6
    outputs = [pid.update(-0.5, 0.01) for _ in range(5)]
    assert outputs[-1] < 0.0


def test_pid_terms() -> None:
    pid = Pid(PidGains(kp=2.0, ki=0.5, kd=0.1))
    assert pid.update(1.0, 0.1) == pytest.approx(2.0 + 0.5 * 0.1)  # no derivative kick
    assert pid.update(1.5, 0.1) == pytest.approx(3.0 + 0.5 * 0.25 + 0.1 * 0.5 / 0.1)
    pid.reset()
    assert pid.update(1.0, 0.1) == pytest.approx(2.05)
    assert pid.update(1.0, 0.0) == pytest.approx(2.05)  # dt 0: P + I, state unchanged
    assert pid.update(1.0, 0.1) == pytest.approx(2.0 + 0.5 * 0.2)


def test_angular_pid_has_no_kick_across_pi() -> None:
    pid = Pid(PidGains(kp=0.0, kd=1.0), angular=True)
    pid.update(math.pi - 0.01, 0.1)
    assert pid.update(-math.pi + 0.01, 0.1) == pytest.approx(0.2)
