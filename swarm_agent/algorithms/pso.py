"""Particle swarm optimisation as embodied search (paper eq. 4).

Each robot is one particle: ``v = a*v + r1*b_l*(p_best - x) + r2*b_g*(g_best - x)`` and the
next waypoint is ``x + v``. Following the paper, the bests are taken over every sample along
the trajectories, not only at waypoints: ``p_best`` over this robot's own samples and
``g_best`` over all samples, own and peers'. The paper reports that it gets stuck on this
signal (flat over short distances, so x, p_best and g_best coincide); it is kept as a
baseline.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

import msgspec
import numpy as np

from swarm_agent.algorithms.base import (
    AlgorithmContext,
    Point,
    Proposal,
    Samples,
    SearchAlgorithm,
)

NonNegative = Annotated[float, msgspec.Meta(ge=0)]
Fraction = Annotated[float, msgspec.Meta(ge=0, le=1)]


class PsoParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """``[algorithms.pso]``: inertia ``a``, local ``b_l`` and social (global) ``b_g`` weights,
    and the initial speed as a fraction of the largest step V*T."""

    inertia: NonNegative = 0.6
    local: NonNegative = 1.0
    social: NonNegative = 1.5
    initial_speed_fraction: Fraction = 0.5


class _Best:
    """The position of the highest SPL seen so far, updated batch by batch."""

    __slots__ = ("position", "spl")

    def __init__(self) -> None:
        self.spl = -math.inf
        self.position: Point | None = None

    def update(self, samples: Samples) -> None:
        if len(samples) == 0:
            return
        spl = np.where(np.isfinite(samples.spl), samples.spl, -np.inf)
        index = int(np.argmax(spl))
        if spl[index] > self.spl:
            self.spl = float(spl[index])
            self.position = (float(samples.x[index]), float(samples.y[index]))


class ParticleSwarm(SearchAlgorithm):
    """PSO over the robots' samples; the step is limited to ``max_step_m``, the waypoint
    clipped into the arena, and the velocity kept is the step actually taken (so a wall
    does not keep pushing the particle into it). The initial velocity points in a random
    direction with ``initial_speed_fraction`` of the largest step."""

    name: ClassVar[str] = "pso"
    Params: ClassVar[type[msgspec.Struct]] = PsoParams
    uses_peer_data: ClassVar[bool] = True

    def __init__(self, context: AlgorithmContext, params: msgspec.Struct | None = None) -> None:
        super().__init__(context, params)
        self.settings: PsoParams = self.params
        angle = float(context.rng.uniform(0.0, 2.0 * math.pi))
        speed = self.settings.initial_speed_fraction * context.max_step_m
        self.velocity: Point = (speed * math.cos(angle), speed * math.sin(angle))
        self._own = _Best()
        self._all = _Best()

    @property
    def p_best(self) -> Point | None:
        """Position of this robot's best own sample (None before any)."""
        return self._own.position

    @property
    def g_best(self) -> Point | None:
        """Position of the best sample of the team (None before any)."""
        return self._all.position

    def tell(self, robot: int, samples: Samples) -> None:
        if robot == self.context.robot_id:
            self._own.update(samples)
        self._all.update(samples)

    def ask(self, position: Point, t: float) -> Proposal:
        x, y = float(position[0]), float(position[1])
        p_best = self._own.position or (x, y)
        g_best = self._all.position or (x, y)
        r1, r2 = (float(r) for r in self.context.rng.random(2))
        a, b_l, b_g = self.settings.inertia, self.settings.local, self.settings.social
        vx = a * self.velocity[0] + r1 * b_l * (p_best[0] - x) + r2 * b_g * (g_best[0] - x)
        vy = a * self.velocity[1] + r1 * b_l * (p_best[1] - y) + r2 * b_g * (g_best[1] - y)
        speed = math.hypot(vx, vy)
        max_step = self.context.max_step_m
        if speed > max_step:
            vx, vy = vx * max_step / speed, vy * max_step / speed
        waypoint = self.clip(x + vx, y + vy)
        self.velocity = (waypoint[0] - x, waypoint[1] - y)
        return Proposal(waypoint=waypoint, expected_source=self._all.position)
