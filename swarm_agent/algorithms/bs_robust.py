"""BS-R: BS-P made to survive a lab's noise (docs/algorithms.md, "BS-R").

What a real room adds to the paper's simulation is, above all, the robots' own motors:
while an e-puck2 drives, its motors raise the level its microphones hear by a floor near
50 dB, louder than the source itself beyond half a metre. Samples heard while driving
then show the motors, not the field, and a belief fitted on them loses the gradient
(on the lab-like field BS-P needed 2.4 to 4.2 x the ideal time; with the motor floor
taken out of that field, 1.4).

BS-R knows how fast its wheels turned while each sample was heard (``Samples.drive``)
and uses that:

- it calibrates from the mission's own data whether driving makes the robots hear
  louder (``DriveBias``: samples heard driving against those heard standing still in the
  same 10 cm cell). While it does not know, or while driving adds more than
  ``bias_tolerance_db``, only samples heard standing still (at most ``still_below`` of
  the wheels' limit) go into the belief; once driving is shown not to matter, every
  sample does, the held ones too;
- at each arrival the robot listens standing still for ``listen_s`` before it plans the
  next leg, so every leg ends in samples the motors did not touch.

Everything else is BS-P's.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

import msgspec
import numpy as np

from swarm_agent.algorithms.base import FloatArray, Point, Proposal
from swarm_agent.algorithms.bayes_swarm import BayesSwarmP, BayesSwarmParams
from swarm_agent.config import Arena
from swarm_agent.gp.cells import CellStore

Fraction = Annotated[float, msgspec.Meta(ge=0, le=1)]
NonNegative = Annotated[float, msgspec.Meta(ge=0)]

LISTENED_WITHIN_M = 0.05
"""A robot this close to where it last listened does not listen again before moving."""


class RobustParams(BayesSwarmParams, forbid_unknown_fields=True, frozen=True):
    """``[algorithms.bs-r]``: BS-P's settings and two of its own."""

    listen_s: NonNegative = 0.45
    still_below: Fraction = 0.05
    bias_tolerance_db: NonNegative = 1.5
    bias_pairs: Annotated[int, msgspec.Meta(ge=1)] = 40


class DriveBias:
    """How much louder robots hear while driving than standing still at the same place.

    Still samples are pooled in ``cell_m`` cells; each driving sample that falls in a cell
    with still samples adds one difference. ``bias_db`` is their mean once there are
    ``pairs`` of them (None before).
    """

    def __init__(self, arena: Arena, *, pairs: int, cell_m: float = 0.1) -> None:
        self.still = CellStore(arena, cell_m)
        self.pairs = pairs
        self._count = 0
        self._sum = 0.0

    def add(self, x: FloatArray, y: FloatArray, spl: FloatArray, moving: np.ndarray) -> None:
        if np.any(~moving):
            self.still.add(x[~moving], y[~moving], spl[~moving])
        if np.any(moving):
            reference = self.still.means_at(x[moving], y[moving])
            paired = np.isfinite(reference)
            self._count += int(np.sum(paired))
            self._sum += float(np.sum(spl[moving][paired] - reference[paired]))

    @property
    def bias_db(self) -> float | None:
        return self._sum / self._count if self._count >= self.pairs else None


class BayesSwarmRobust(BayesSwarmP):
    """BS-P that listens standing still and discounts what it heard while driving."""

    name: ClassVar[str] = "bs-r"
    Params: ClassVar[type[msgspec.Struct]] = RobustParams

    def __init__(self, context, params=None) -> None:  # type: ignore[no-untyped-def]
        super().__init__(context, params)
        self.robust: RobustParams = self.params
        self.bias = DriveBias(context.arena, pairs=self.robust.bias_pairs)
        # samples heard driving, until the data say whether they count
        self._held: list[tuple[FloatArray, FloatArray, FloatArray]] = []
        self._listened_at: Point | None = None

    def _believe(self, x: FloatArray, y: FloatArray, spl: FloatArray, drive: FloatArray) -> None:
        moving = drive > self.robust.still_below
        self.bias.add(x, y, spl, moving)
        if np.any(moving):
            self._held.append((x[moving], y[moving], spl[moving]))
        if np.any(~moving):
            self.belief.add(x[~moving], y[~moving], spl[~moving])
        bias = self.bias.bias_db
        if bias is not None and bias <= self.robust.bias_tolerance_db and self._held:
            for held in self._held:
                self.belief.add(*held)
            self._held.clear()

    @property
    def driving_counts(self) -> bool:
        """True once the data show that driving does not bias what the robots hear."""
        bias = self.bias.bias_db
        return bias is not None and bias <= self.robust.bias_tolerance_db

    def ask(self, position: Point, t: float) -> Proposal:
        here = (float(position[0]), float(position[1]))
        listen = self.robust.listen_s > 0.0 and not self.driving_counts
        if listen and self.moved and not self._listened_here(here):
            self._listened_at = here
            return Proposal(waypoint=here, wait_s=self.robust.listen_s)
        return super().ask(position, t)

    def _listened_here(self, here: Point) -> bool:
        last = self._listened_at
        return last is not None and math.dist(last, here) <= LISTENED_WITHIN_M
