"""Random walk: the paper's lower baseline. Each waypoint is uniform in the arena.

No information is used or shared, so any success is chance; it is the yardstick that
informed algorithms must clearly beat.
"""

from __future__ import annotations

from typing import ClassVar

from swarm_agent.algorithms.base import Proposal, Samples, SearchAlgorithm


class RandomWalk(SearchAlgorithm):
    """Waypoints drawn uniformly from the arena minus the margin, from ``context.rng``.

    The step is not limited to ``max_step_m``: as in the paper, the next waypoint may be
    anywhere in the arena.
    """

    name: ClassVar[str] = "random-walk"
    uses_peer_data: ClassVar[bool] = False

    def tell(self, robot: int, samples: Samples) -> None:
        """Samples are ignored: a random walk keeps no belief."""

    def ask(self, position: tuple[float, float], t: float) -> Proposal:
        arena, margin = self.context.arena, self.context.margin_m
        x = self.context.rng.uniform(arena.x_min + margin, arena.x_max - margin)
        y = self.context.rng.uniform(arena.y_min + margin, arena.y_max - margin)
        return Proposal(waypoint=self.clip(float(x), float(y)))
