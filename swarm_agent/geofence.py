"""The geofence: no command may drive a robot out of the arena plus a margin.

Sans-IO and pure, so that the agent (after its navigator) and the e-puck2 bridge (before
the wheels) apply the same rule to the same fence, the arena grown by
``arena.geofence_margin_m``. The rule, wall by wall (the fence is a rectangle):

- Only linear motion is ever cut; the turn rate passes unchanged, so a robot at or beyond
  the fence can still turn round. Cutting scales ``v`` down, which also never raises a
  wheel's speed.
- The robot moves along its heading, or the opposite one when reversing (``v < 0``).
  While the command holds for ``horizon_s`` the heading sweeps ``omega * horizon_s``; the
  worst direction of that sweep is taken, so a robot turning towards a wall is judged by
  where it turns to.
- Towards a wall it is inside of, the robot may cover at most its distance to the wall
  within the horizon: ``v`` is scaled down until it would just reach it. Towards a wall it
  is at or beyond, no motion at all: ``v`` is zero. Along or away from a wall, no limit.

So the distance outside the fence never grows while a command holds for the horizon, and
a robot inside stays inside. A non-finite pose or command gives a stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from swarm_agent.config import Arena

TWO_PI = 2.0 * math.pi
PARALLEL_EPS = 1e-9
"""An outward direction cosine below this counts as parallel to the wall (rounding)."""


class FencedTwist(NamedTuple):
    """The twist that is safe to drive, and whether the fence changed the command."""

    v: float
    omega: float
    limited: bool


STOP = FencedTwist(0.0, 0.0, True)


def _max_cos(start: float, sweep: float) -> float:
    """The largest ``cos(a)`` for ``a`` between ``start`` and ``start + sweep``."""
    lo, hi = (start, start + sweep) if sweep >= 0.0 else (start + sweep, start)
    if hi - lo >= TWO_PI or TWO_PI * math.ceil(lo / TWO_PI) <= hi:
        return 1.0
    return max(math.cos(lo), math.cos(hi))


@dataclass(frozen=True)
class Geofence:
    """A rectangle no command may take a robot across (metres), and the look-ahead (s)."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    horizon_s: float

    def __post_init__(self) -> None:
        bounds = (self.x_min, self.x_max, self.y_min, self.y_max)
        if not all(math.isfinite(b) for b in bounds):
            raise ValueError("geofence bounds must be finite")
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError("geofence bounds are empty")
        if not (math.isfinite(self.horizon_s) and self.horizon_s > 0.0):
            raise ValueError("geofence horizon must be positive")

    @classmethod
    def around(cls, arena: Arena) -> Geofence:
        """The fence of a mission file: its arena plus ``geofence_margin_m`` all round."""
        margin = arena.geofence_margin_m
        return cls(
            x_min=arena.x_min - margin,
            x_max=arena.x_max + margin,
            y_min=arena.y_min - margin,
            y_max=arena.y_max + margin,
            horizon_s=arena.geofence_horizon_s,
        )

    def outside(self, x: float, y: float) -> float:
        """How far ``(x, y)`` is outside the fence (m); zero inside or on it."""
        dx = max(self.x_min - x, 0.0, x - self.x_max)
        dy = max(self.y_min - y, 0.0, y - self.y_max)
        return math.hypot(dx, dy)

    def limit(self, x: float, y: float, yaw: float, v: float, omega: float) -> FencedTwist:
        """The command ``(v, omega)`` for a robot at ``(x, y, yaw)``, cut by the fence."""
        finite = math.isfinite
        if not (finite(x) and finite(y) and finite(yaw) and finite(v) and finite(omega)):
            return STOP
        if v == 0.0:
            return FencedTwist(0.0, omega, False)
        horizon = self.horizon_s
        if min(self.x_max - x, x - self.x_min, self.y_max - y, y - self.y_min) > abs(v) * horizon:
            # Farther from every wall than the look-ahead can go: nothing to cut (the rule
            # below gives the same; this skips it on every step of a normal mission).
            return FencedTwist(v, omega, False)
        motion = yaw if v > 0.0 else yaw + math.pi
        sweep = omega * horizon
        speed = abs(v)
        scale = 1.0
        # (outward normal's direction, distance to the wall: negative beyond it)
        for normal, slack in (
            (0.0, self.x_max - x),
            (math.pi, x - self.x_min),
            (0.5 * math.pi, self.y_max - y),
            (-0.5 * math.pi, y - self.y_min),
        ):
            outward = _max_cos(motion - normal, sweep)
            if outward <= PARALLEL_EPS:
                continue
            allowed = max(slack, 0.0) / (outward * horizon)
            scale = min(scale, allowed / speed)
        if scale >= 1.0:
            return FencedTwist(v, omega, False)
        return FencedTwist(v * scale if scale > 0.0 else 0.0, omega, True)
