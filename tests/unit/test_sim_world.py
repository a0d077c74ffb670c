"""The simulated world: starts, kinematics, walls, collisions, outcome and determinism."""

from __future__ import annotations

import math
from typing import Any

import msgspec
import numpy as np
import pytest

from sim.placement import formation
from sim.world import MotorGains, World, integrate_unicycle
from swarm_agent import epuck
from swarm_agent.config import MissionFile, parse_mission


def _mission(
    *,
    start: Any = (0.0, 0.0),
    source: tuple[float, float] = (0.85, 0.85),
    noise: str = "clean",
    motor_noise: float = 0.0,
    time_limit_s: float = 300.0,
) -> MissionFile:
    return parse_mission(
        {
            "mission": {"time_limit_s": time_limit_s},
            "source": {"noise": noise},
            "sim": {"motor_noise": motor_noise},
            "cases": [{"name": "c", "start": start, "source": list(source)}],
        }
    )


def _world(robots: int = 1, seed: int = 0, **kwargs: Any) -> World:
    mission = _mission(**kwargs)
    return World(mission, mission.cases[0], robots=robots, seed=seed)


def _place(world: World, robot: int, x: float, y: float, yaw: float) -> None:
    body = world.robots[robot]
    body.x, body.y, body.yaw = x, y, yaw


def _run(world: World, seconds: float, dt: float = 0.02) -> None:
    for _ in range(round(seconds / dt)):
        world.step(dt)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 9, 16])
def test_formation_starts_are_distinct_inside_and_centred(n: int) -> None:
    world = _world(robots=n, start=[0.2, -0.3])
    xy = np.array([(b.x, b.y) for b in world.robots])
    assert [b.robot for b in world.robots] == list(range(n))
    gaps = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    assert np.all(gaps[np.triu_indices(n, k=1)] >= 0.15 - 1e-9)
    assert all(world.mission.arena.contains(x, y, margin=0.05) for x, y in xy)
    centre = (xy.min(axis=0) + xy.max(axis=0)) / 2
    assert centre == pytest.approx([0.2, -0.3])
    assert [(b.start_x, b.start_y) for b in world.robots] == [(b.x, b.y) for b in world.robots]
    assert all(-math.pi <= b.yaw < math.pi for b in world.robots)
    assert world.collisions == 0


def test_full_square_formation_has_its_centroid_on_the_start() -> None:
    points = np.array(formation(9, (0.1, 0.2), 0.15))
    assert points.mean(axis=0) == pytest.approx([0.1, 0.2])
    assert len({(round(x, 9), round(y, 9)) for x, y in points}) == 9


def test_formation_in_a_corner_stays_inside_and_apart() -> None:
    world = _world(robots=4, start=[-1.0, -1.0])
    xy = np.array([(b.x, b.y) for b in world.robots])
    assert all(world.mission.arena.contains(x, y, margin=0.05) for x, y in xy)
    gaps = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    assert np.all(gaps[np.triu_indices(4, k=1)] >= 0.15 - 1e-9)


def test_random_starts_are_seeded_apart_and_inside() -> None:
    a = _world(robots=16, seed=7, start="random")
    b = _world(robots=16, seed=7, start="random")
    c = _world(robots=16, seed=8, start="random")
    pa = [(r.x, r.y, r.yaw) for r in a.robots]
    assert pa == [(r.x, r.y, r.yaw) for r in b.robots]
    assert pa != [(r.x, r.y, r.yaw) for r in c.robots]
    xy = np.array([(r.x, r.y) for r in a.robots])
    gaps = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    assert np.all(gaps[np.triu_indices(16, k=1)] >= 0.12)
    assert all(a.mission.arena.contains(x, y, margin=0.1) for x, y in xy)


def test_reset_restores_the_same_world_and_accepts_a_new_seed() -> None:
    world = _world(robots=3, start="random", seed=1)
    first = [world.pose(i) for i in range(3)]
    world.set_command(0, 0.1, 0.5)
    _run(world, 1.0)
    world.reset()
    assert [world.pose(i) for i in range(3)] == first
    assert world.t == 0.0
    assert world.phase == "running"
    assert world.trajectories == [[(0.0, x, y)] for x, y, _ in first]
    world.reset(seed=2)
    assert [world.pose(i) for i in range(3)] != first


def test_driving_straight_for_one_second_covers_a_tenth_of_a_metre() -> None:
    world = _world()
    x0, y0, yaw0 = world.pose(0)
    world.set_command(0, 0.1, 0.0)
    _run(world, 1.0)
    x, y, yaw = world.pose(0)
    assert x - x0 == pytest.approx(0.1 * math.cos(yaw0), abs=1e-9)
    assert y - y0 == pytest.approx(0.1 * math.sin(yaw0), abs=1e-9)
    assert yaw == pytest.approx(yaw0)
    assert len(world.trajectories[0]) == 51
    assert world.trajectories[0][-1] == pytest.approx((1.0, x, y))


def test_motor_noise_perturbs_but_stays_close() -> None:
    world = _world(motor_noise=0.02)
    x0, y0, _ = world.pose(0)
    world.set_command(0, 0.1, 0.0)
    body = world.robots[0]
    assert body.v != 0.1
    assert body.v == pytest.approx(0.1, abs=0.01)
    _run(world, 1.0)
    x, y, _ = world.pose(0)
    assert math.hypot(x - x0, y - y0) == pytest.approx(0.1, abs=0.01)


def test_arc_integration_is_exact_whatever_the_step() -> None:
    omega = 1.0
    fine = _world()
    coarse = _world()
    for world in (fine, coarse):
        world.set_command(0, 0.05, omega)
    _run(fine, 2 * math.pi, dt=2 * math.pi / 1000)
    _run(coarse, 2 * math.pi, dt=2 * math.pi / 4)
    start = fine.trajectories[0][0][1:]
    assert fine.pose(0)[:2] == pytest.approx(start, abs=1e-9)
    assert coarse.pose(0) == pytest.approx(fine.pose(0), abs=1e-9)
    x, y, yaw = integrate_unicycle(0.0, 0.0, 0.0, v=0.05, omega=1.0, dt=math.pi)
    assert (x, y) == pytest.approx((0.0, 0.1))
    assert abs(yaw) == pytest.approx(math.pi)


def test_commands_are_clamped_at_the_firmware_limit() -> None:
    world = _world()
    world.set_command(0, 1.0, 0.0)
    assert world.robots[0].v == pytest.approx(epuck.MAX_WHEEL_SPEED_MPS)
    assert world.driving_fraction(0) == pytest.approx(1.0)
    world.set_command(0, 0.0, 50.0)
    left, right = epuck.wheel_speeds_mps(world.robots[0].v, world.robots[0].omega)
    assert max(abs(left), abs(right)) == pytest.approx(epuck.MAX_WHEEL_SPEED_MPS)
    world.set_command(0, 0.2, 2.0)
    body = world.robots[0]
    assert body.omega / body.v == pytest.approx(10.0)
    world.stop(0)
    assert (world.robots[0].v, world.robots[0].omega, world.driving_fraction(0)) == (0, 0, 0)


def test_noisy_wheels_never_exceed_the_limit() -> None:
    world = _world(motor_noise=0.2)
    for _ in range(200):
        world.set_command(0, 1.0, 0.3)
        left, right = epuck.wheel_speeds_mps(world.robots[0].v, world.robots[0].omega)
        assert max(abs(left), abs(right)) <= epuck.MAX_WHEEL_SPEED_MPS + 1e-12


def test_walls_stop_the_body_at_its_radius() -> None:
    world = _world()
    _place(world, 0, 0.8, 0.0, 0.0)
    world.set_command(0, 0.1, 0.0)
    _run(world, 5.0)
    x, y, _ = world.pose(0)
    assert x == pytest.approx(1.0 - epuck.BODY_RADIUS_M)
    assert y == pytest.approx(0.0)
    _place(world, 0, 0.0, -0.9, -math.pi / 2)
    _run(world, 5.0)
    assert world.pose(0)[1] == pytest.approx(-1.0 + epuck.BODY_RADIUS_M)


def test_head_on_pair_counts_exactly_one_collision() -> None:
    world = _world(robots=2)
    _place(world, 0, -0.2, 0.0, 0.0)
    _place(world, 1, 0.2, 0.0, math.pi)
    world.set_command(0, 0.1, 0.0)
    world.set_command(1, 0.1, 0.0)
    _run(world, 1.5)
    assert world.collisions == 0
    _run(world, 1.0)
    assert world.collisions == 1
    assert world.pose(0)[0] > world.pose(1)[0]
    _run(world, 2.0)
    assert world.collisions == 1


def test_success_names_the_lowest_robot_in_range_and_freezes_the_world() -> None:
    world = _world(robots=2, source=(0.5, 0.0))
    _place(world, 0, 0.0, 0.5, 0.0)
    _place(world, 1, 0.0, 0.0, 0.0)
    world.set_command(1, 0.1, 0.0)
    phase = "running"
    while phase == "running":
        phase = world.step(0.02)
    assert phase == "found"
    assert world.who == 1
    assert world.t == pytest.approx(3.0, abs=0.03)
    assert math.hypot(world.pose(1)[0] - 0.5, world.pose(1)[1]) <= 0.2
    t, trail = world.t, list(world.trajectories[1])
    assert world.step(0.02) == "found"
    assert (world.t, world.trajectories[1]) == (t, trail)

    both = _world(robots=2, source=(0.5, 0.0))
    _place(both, 0, 0.4, 0.05, 0.0)
    _place(both, 1, 0.45, -0.05, 0.0)
    both.step(0.02)
    assert (both.phase, both.who) == ("found", 0)


def test_timeout_at_the_time_limit() -> None:
    world = _world(time_limit_s=1.0)
    for _ in range(49):
        assert world.step(0.02) == "running"
    assert world.step(0.02) == "timeout"
    assert world.who is None
    assert world.t == pytest.approx(1.0)
    assert world.step(0.02) == "timeout"
    assert world.t == pytest.approx(1.0)
    with pytest.raises(ValueError, match="dt"):
        _world().step(0.0)


def test_ideal_time() -> None:
    world = _world(robots=1, start=[0.0, 0.0], source=(0.6, 0.8))
    assert world.ideal_time_s(0.1) == pytest.approx((1.0 - 0.2) / 0.1)
    near = _world(robots=1, start=[0.5, 0.5], source=(0.55, 0.5))
    assert near.ideal_time_s(0.1) == 0.0


def test_mic_packet_uses_the_mission_calibration() -> None:
    base = _mission()
    agent = msgspec.structs.replace(
        base.agent,
        calibration=msgspec.structs.replace(base.agent.calibration, offset_db=30.0),
    )
    shifted = msgspec.structs.replace(base, agent=agent)
    a = World(base, base.cases[0], robots=1, seed=0).mic_packet(0)
    b = World(shifted, shifted.cases[0], robots=1, seed=0).mic_packet(0)
    assert all(pa > pb for pa, pb in zip(a, b, strict=True))


def test_lab_like_mics_are_louder_while_driving() -> None:
    world = _world(noise="lab-like", start=[-0.5, -0.5])
    parked = np.mean([world.mic_packet(0) for _ in range(500)])
    world.set_command(0, 0.14, 0.0)
    driving = np.mean([world.mic_packet(0) for _ in range(500)])
    assert driving > 2 * parked


def _scripted_run(seed: int) -> tuple[list[list[tuple[float, float, float]]], list[Any], int]:
    mission = parse_mission(
        {
            "source": {"noise": "lab-like"},
            "cases": [{"name": "c", "start": "random", "source": [0.85, 0.85]}],
        }
    )
    world = World(mission, mission.cases[0], robots=4, seed=seed)
    commands = np.random.default_rng(99).uniform([-0.05, -2.0], [0.14, 2.0], size=(100, 4, 2))
    packets = []
    for tick in range(100):
        for robot in range(4):
            world.set_command(robot, *commands[tick, robot])
        world.step(0.05)
        packets.append([world.mic_packet(robot) for robot in range(4)])
    return world.trajectories, packets, world.collisions


def test_same_seed_same_run_different_seed_different_run() -> None:
    first = _scripted_run(3)
    assert first == _scripted_run(3)
    other = _scripted_run(4)
    assert first[0] != other[0]
    assert first[1] != other[1]


def test_motor_gains_drawn_in_blocks_are_the_pairwise_draws() -> None:
    # Recorded missions replay from their seeds only if a block of draws is the same
    # numbers as the pair-by-pair draws it replaces.
    blocked = MotorGains(np.random.default_rng(9), 0.05, block=7)
    pairwise = np.random.default_rng(9)
    for _ in range(100):
        assert blocked.pair() == tuple(pairwise.normal(1.0, 0.05, size=2).tolist())
