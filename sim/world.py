"""The simulated world: e-puck2 bodies, the sound source and the mission outcome.

A sans-IO core in the Gymnasium shape: ``reset()`` and ``step(dt)``, no clock, no threads,
no network. ``swarm-sim`` wires it to Zenoh and the in-process fast path drives it
directly. All randomness comes from one seed: a world generator for the start layout, and
per robot one generator for motor noise and one for microphone noise, spawned with
``numpy.random.SeedSequence`` so that robot k's streams do not depend on the robot count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from sim.microphones import MicrophoneArray
from sim.placement import start_positions
from sim.source import SoundField
from swarm_agent import epuck, judge
from swarm_agent.calibration import AmplitudeCalibration
from swarm_agent.config import Case, MissionFile
from swarm_agent.navigation import wrap_angle

Phase = Literal["running", "found", "timeout"]
Sample = tuple[float, float, float]

_STRAIGHT_OMEGA = 1e-9


class MotorGains:
    """One robot's stream of multiplicative wheel gains, ``normal(1, sigma)``, in pairs.

    Drawn ``block`` pairs at a time: numpy's ``normal`` gives the same numbers for one call
    of size 2n as for n calls of size 2 (each element is one draw in turn), and a call
    costs more than the draws it makes at this size.
    """

    def __init__(self, rng: np.random.Generator, sigma: float, block: int = 256) -> None:
        self._rng = rng
        self._sigma = sigma
        self._size = 2 * block
        self._gains: list[float] = []
        self._next = 0

    def pair(self) -> tuple[float, float]:
        i = self._next
        if i >= len(self._gains):
            self._gains = self._rng.normal(1.0, self._sigma, size=self._size).tolist()
            i = 0
        self._next = i + 2
        return self._gains[i], self._gains[i + 1]


@dataclass
class RobotBody:
    """One robot's state; ``v`` and ``omega`` are the twist the wheels actually apply."""

    robot: int
    x: float
    y: float
    yaw: float
    v: float = 0.0
    omega: float = 0.0
    start_x: float = 0.0
    start_y: float = 0.0


def integrate_unicycle(
    x: float, y: float, yaw: float, *, v: float, omega: float, dt: float
) -> tuple[float, float, float]:
    """Exact pose after driving the twist for ``dt``: a circular arc, or a line."""
    if abs(omega) < _STRAIGHT_OMEGA:
        return x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, wrap_angle(yaw)
    new_yaw = yaw + omega * dt
    radius = v / omega
    return (
        x + radius * (math.sin(new_yaw) - math.sin(yaw)),
        y - radius * (math.cos(new_yaw) - math.cos(yaw)),
        wrap_angle(new_yaw),
    )


class World:
    """Robots, source and supervisor of one simulated mission run."""

    def __init__(
        self, mission: MissionFile, case: Case, *, robots: int, seed: int, judge: bool = True
    ) -> None:
        """``judge=False`` makes an open-ended world for ``swarm-fake-epuck``, which runs for
        hours in wall time: it never declares found or timeout (so it never freezes), and
        keeps only the latest trajectory sample (a full one grows without bound)."""
        if robots < 1:
            raise ValueError("a world needs at least one robot")
        self.mission = mission
        self.case = case
        self.seed = seed
        self.judge = judge
        self.source: tuple[float, float] = (float(case.source[0]), float(case.source[1]))
        self.field = SoundField(mission.source, position=self.source)
        # One array per robot: with ``{id}`` in agent.calibration.file each robot's
        # microphones have their own coefficients, and the world inverts each robot's.
        settings = mission.agent.calibration
        self.microphones = [
            MicrophoneArray(self.field, AmplitudeCalibration.from_settings(settings, robot))
            for robot in range(robots)
        ]
        self._count = robots
        self.robots: list[RobotBody] = []
        self.trajectories: list[list[Sample]] = []
        self.t = 0.0
        self.phase: Phase = "running"
        self.who: int | None = None
        self.collisions = 0
        self._overlapping: set[tuple[int, int]] = set()
        self._motor_gains: list[MotorGains] = []
        self._mic_rngs: list[np.random.Generator] = []
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Start the run again from ``seed`` (default: the world's seed, so the same world)."""
        if seed is not None:
            self.seed = seed
        root = np.random.SeedSequence(self.seed)
        world_seq, *robot_seqs = root.spawn(1 + self._count)
        layout_rng = np.random.default_rng(world_seq)
        streams = [seq.spawn(2) for seq in robot_seqs]
        sigma = self.mission.sim.motor_noise
        self._motor_gains = [
            MotorGains(np.random.default_rng(motor), sigma) for motor, _ in streams
        ]
        self._mic_rngs = [np.random.default_rng(mic) for _, mic in streams]
        spacing = self.mission.sim.start_spacing_m
        starts = start_positions(self.mission.arena, self.case, self._count, spacing, layout_rng)
        self.robots = []
        for i, (x, y) in enumerate(starts):
            yaw = float(layout_rng.uniform(-math.pi, math.pi))
            self.robots.append(RobotBody(robot=i, x=x, y=y, yaw=yaw, start_x=x, start_y=y))
        self.t = 0.0
        self.phase = "running"
        self.who = None
        self.collisions = 0
        self._overlapping = self._overlapping_pairs()
        self.trajectories = [[(0.0, body.x, body.y)] for body in self.robots]

    def set_command(self, robot: int, v: float, omega: float) -> None:
        """Apply a twist: firmware clamp, then per-wheel multiplicative motor noise.

        The noisy wheels are clipped to the firmware limit again, since the firmware
        never drives a wheel faster whatever the load.
        """
        body = self.robots[robot]
        left, right = epuck.wheel_speeds_mps(*epuck.clamp_twist(v, omega))
        gain_left, gain_right = self._motor_gains[robot].pair()
        limit = epuck.MAX_WHEEL_SPEED_MPS
        left = min(max(float(left * gain_left), -limit), limit)
        right = min(max(float(right * gain_right), -limit), limit)
        body.v = (left + right) / 2.0
        body.omega = (right - left) / epuck.AXLE_M

    def stop(self, robot: int) -> None:
        """Both wheels at rest (no motor noise on a stopped wheel)."""
        body = self.robots[robot]
        body.v = 0.0
        body.omega = 0.0

    def step(self, dt: float) -> Phase:
        """Advance ``dt`` seconds, count new collisions, then judge the mission (if judged).

        Once the mission is found or timed out the world is frozen and this does nothing.
        """
        if self.phase != "running":
            return self.phase
        if dt <= 0.0:
            raise ValueError("dt must be positive")
        arena = self.mission.arena
        for body in self.robots:
            x, y, yaw = integrate_unicycle(
                body.x, body.y, body.yaw, v=body.v, omega=body.omega, dt=dt
            )
            body.x, body.y = arena.clamp(x, y, epuck.BODY_RADIUS_M)
            body.yaw = yaw
        self.t += dt
        overlapping = self._overlapping_pairs()
        self.collisions += len(overlapping - self._overlapping)
        self._overlapping = overlapping
        for body in self.robots:
            track = self.trajectories[body.robot]
            if not self.judge:
                track.clear()
            track.append((self.t, body.x, body.y))
        if self.judge:
            self._judge()
        return self.phase

    def _positions(self) -> list[tuple[int, float, float]]:
        return [(body.robot, body.x, body.y) for body in self.robots]

    def _overlapping_pairs(self) -> set[tuple[int, int]]:
        return judge.overlapping_pairs(self._positions())

    def _judge(self) -> None:
        rules = self.mission.mission
        who = judge.finder(self._positions(), self.source, rules.success_radius_m)
        if who is not None:
            self.phase = "found"
            self.who = who
        elif judge.timed_out(self.t, rules.time_limit_s):
            self.phase = "timeout"

    def pose(self, robot: int) -> tuple[float, float, float]:
        """The true pose (x, y, yaw) a perfect motion-capture system would report."""
        body = self.robots[robot]
        return body.x, body.y, body.yaw

    def driving_fraction(self, robot: int) -> float:
        """The faster wheel's applied speed over the firmware limit, in 0..1."""
        body = self.robots[robot]
        left, right = epuck.wheel_speeds_mps(body.v, body.omega)
        return min(max(abs(left), abs(right)) / epuck.MAX_WHEEL_SPEED_MPS, 1.0)

    def mic_packet(self, robot: int) -> tuple[int, int, int, int]:
        """One raw microphone packet at the robot's current pose, with its own noise stream."""
        body = self.robots[robot]
        return self.microphones[robot].packet(
            body.x,
            body.y,
            body.yaw,
            driving_fraction=self.driving_fraction(robot),
            rng=self._mic_rngs[robot],
        )

    def ideal_time_s(self, nominal_speed: float) -> float:
        """Time the nearest robot needs to drive straight into the success radius."""
        starts = [(body.start_x, body.start_y) for body in self.robots]
        radius = self.mission.mission.success_radius_m
        return judge.ideal_time_s(starts, self.source, radius, nominal_speed)
