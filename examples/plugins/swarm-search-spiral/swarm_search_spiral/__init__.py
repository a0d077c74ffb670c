"""An example search algorithm from outside the swarm-search repository.

Each robot walks an outward Archimedean spiral (``r = growth_m * angle / 2 pi``) around a
centre. The centre starts at the first sample the team takes. Whenever the team's loudest
sample beats the level at the current centre by ``recentre_db``, the spiral starts again
around that sample. Every spiral starts half a turn out (radius ``growth_m / 2``), and
robots share the centre but start at different angles (``2 pi * robot_id / robots``), so
they sweep different sides of it instead of queueing at its middle.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

import msgspec
import numpy as np

from swarm_agent.algorithms.base import AlgorithmContext, Point, Proposal, Samples, SearchAlgorithm

__all__ = ["Spiral", "SpiralParams"]

START_ANGLE = math.pi
"""Where every spiral starts: half a turn, so the first point is ``growth_m / 2`` out."""


class SpiralParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """``[algorithms.spiral]`` of a mission file."""

    turn_deg: Annotated[float, msgspec.Meta(gt=0, le=180)] = 60.0
    """Largest angle around the centre between two spiral points (degrees)."""

    growth_m: Annotated[float, msgspec.Meta(gt=0)] = 0.25
    """How much the radius grows per full turn (metres)."""

    recentre_db: Annotated[float, msgspec.Meta(ge=0)] = 1.0
    """Restart the spiral at the loudest sample when it is this much louder (dB)."""

    reach_m: Annotated[float, msgspec.Meta(gt=0)] = 0.06
    """A spiral point counts as reached within this distance (metres)."""


class Spiral(SearchAlgorithm):
    """Outward spiral around the loudest sample seen so far by the team."""

    name: ClassVar[str] = "spiral"
    Params: ClassVar[type[msgspec.Struct]] = SpiralParams
    uses_peer_data: ClassVar[bool] = True

    def __init__(self, context: AlgorithmContext, params: msgspec.Struct | None = None) -> None:
        super().__init__(context, params)
        self.settings: SpiralParams = self.params
        self.phase = 2.0 * math.pi * context.robot_id / max(context.robots, 1)
        # The only random draw: which way this robot turns. It comes from context.rng.
        self.direction = 1.0 if context.rng.random() < 0.5 else -1.0
        self.best_spl = -math.inf
        self.best: Point | None = None
        self.centre: Point | None = None
        self.centre_spl = -math.inf
        self.angle = START_ANGLE
        self.target: Point | None = None
        self.asks_left = 0

    def tell(self, robot: int, samples: Samples) -> None:
        """Keep only the loudest sample of the team (own and peers' samples alike)."""
        if len(samples) == 0:
            return
        spl = np.where(np.isfinite(samples.spl), samples.spl, -np.inf)
        index = int(np.argmax(spl))
        if spl[index] > self.best_spl:
            self.best_spl = float(spl[index])
            self.best = (float(samples.x[index]), float(samples.y[index]))

    def ask(self, position: Point, t: float) -> Proposal:
        x, y = float(position[0]), float(position[1])
        if self.centre is None:
            self.centre = (x, y)
        if self.best is not None and self.best_spl > self.centre_spl + self.settings.recentre_db:
            self.centre, self.centre_spl = self.best, self.best_spl
            self.angle, self.target = START_ANGLE, None
        # Move on when the point is reached, or when it took more steps than it should
        # (a peer parked on it, or the navigator gave up on the waypoint).
        if (
            self.target is None
            or self.asks_left <= 0
            or math.hypot(self.target[0] - x, self.target[1] - y) <= self.settings.reach_m
        ):
            self.target = self._next_point()
            distance = math.hypot(self.target[0] - x, self.target[1] - y)
            self.asks_left = math.ceil(distance / self.context.max_step_m) + 1
        self.asks_left -= 1
        step = self._step_towards((x, y), self.target)
        return Proposal(waypoint=step, expected_source=self.best)

    def _radius(self, angle: float) -> float:
        return self.settings.growth_m * angle / (2.0 * math.pi)

    def _next_point(self) -> Point:
        """The spiral point at the current angle; then move the angle on by one step."""
        assert self.centre is not None
        radius = self._radius(self.angle)
        heading = self.phase + self.direction * self.angle
        cx, cy = self.centre
        point = self.clip(cx + radius * math.cos(heading), cy + radius * math.sin(heading))
        # At most turn_deg, and at most one step of arc, so consecutive points stay close.
        turn = math.radians(self.settings.turn_deg)
        self.angle += min(turn, self.context.max_step_m / max(radius, 1e-6))
        if self._radius(self.angle) > self.context.arena.diagonal:
            self.angle = START_ANGLE
        return point

    def _step_towards(self, start: Point, goal: Point) -> Point:
        """``goal``, or the point ``max_step_m`` along the way to it, inside the arena."""
        dx, dy = goal[0] - start[0], goal[1] - start[1]
        distance = math.hypot(dx, dy)
        limit = self.context.max_step_m
        if distance > limit:
            dx, dy = dx * limit / distance, dy * limit / distance
        return self.clip(start[0] + dx, start[1] + dy)
