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
  next leg, so every leg ends in samples the motors did not touch; legs are ``leg_s``
  long at the nominal speed (8 s, twice the paper's V*T), so there are fewer stops;
- a peak of the belief reached ``decoy_visits`` times without the mission ending is a
  decoy (a reflection, a weaker second source): the argmax leaves it out; but only once
  the robots have covered ``decoy_surround`` of the disc around it. A peak at the edge of
  the data may be the flank of the true source (the field rises on beyond it): marked a
  decoy, it shut the source out of the argmax in the lab-like field;
- when one point source explains what the swarm heard (``source_fit``: the law
  ``L1 - 20 log10(r)`` fits the mean levels of 10 cm places beside the decoys within
  ``fit_rms_db``), the expected source is where that source would be, not the GP's
  argmax, which never lies beyond the data.

Everything else is BS-P's.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Annotated, ClassVar

import msgspec
import numpy as np

from swarm_agent.algorithms.base import AlgorithmContext, FloatArray, Point, Proposal
from swarm_agent.algorithms.bayes_swarm import BayesSwarmP, BayesSwarmParams, Fraction, NonNegative
from swarm_agent.algorithms.source_fit import HeardLevels, fit_point_source
from swarm_agent.config import Arena
from swarm_agent.gp.cells import CellStore

LISTENED_WITHIN_M = 0.05
"""A robot this close to where it last listened does not listen again before moving."""

PLACE_M = 0.1
"""Side of the cells whose mean levels the point-source fit weighs (m, times
``arena_scale``): a fit over the belief's 2 cm cells cost 5 ms a decision at 32,000
samples, most of it pooling them."""

MAX_HELD_SAMPLES = 100_000
"""Samples heard driving kept for the case that driving proves harmless; beyond this the
oldest go (the belief's memory is bounded, and so is this)."""


class RobustParams(BayesSwarmParams, forbid_unknown_fields=True, frozen=True):
    """``[algorithms.bs-r]``: BS-P's settings and its own."""

    listen_s: NonNegative = 0.45
    leg_s: Annotated[float, msgspec.Meta(gt=0)] = 8.0
    still_below: Fraction = 0.05
    bias_tolerance_db: NonNegative = 1.5
    bias_pairs: Annotated[int, msgspec.Meta(ge=1)] = 20
    decoy_radius_m: NonNegative = 0.5
    decoy_peak_db: NonNegative = 3.0
    decoy_visits: Annotated[int, msgspec.Meta(ge=1)] = 2
    decoy_surround: Fraction = 0.6
    fit_rms_db: NonNegative = 1.0
    fit_min_places: Annotated[int, msgspec.Meta(ge=3)] = 6
    fit_spread_m: NonNegative = 0.3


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

    def __init__(self, context: AlgorithmContext, params: msgspec.Struct | None = None) -> None:
        super().__init__(context, params)
        self.robust: RobustParams = self.params
        self.bias = DriveBias(context.arena, pairs=self.robust.bias_pairs)
        # samples heard driving, until the data say whether they count
        self._held: deque[tuple[FloatArray, FloatArray, FloatArray]] = deque()
        self._held_count = 0
        # True once the data show driving does not bias what the robots hear
        self.driving_counts = False
        self._listened_at: Point | None = None
        self._decoys = np.zeros(len(self.coverage.points), dtype=bool)
        self._expected_index: int | None = None
        self._visited_peaks: list[FloatArray] = []
        self.decoys: list[Point] = []  # where decoys were found, for reports and tests
        # what the point-source fit weighs: mean levels in cells coarser than the
        # belief's 2 cm (at most 400 in the arena, however many samples there are)
        self.places = CellStore(context.arena, PLACE_M * self.scale)
        nx, ny = self.coverage.shape
        self._fit_candidates = np.arange(nx * ny).reshape(nx, ny)[::2, ::2].ravel()

    def _believe(self, x: FloatArray, y: FloatArray, spl: FloatArray, drive: FloatArray) -> None:
        moving = drive > self.robust.still_below
        if self.driving_counts:
            self._add_to_belief(x, y, spl)
            return
        self.bias.add(x, y, spl, moving)
        if np.any(moving):
            self._held.append((x[moving], y[moving], spl[moving]))
            self._held_count += int(np.sum(moving))
            while self._held_count > MAX_HELD_SAMPLES:
                self._held_count -= len(self._held.popleft()[0])
        if np.any(~moving):
            self._add_to_belief(x[~moving], y[~moving], spl[~moving])
        bias = self.bias.bias_db
        if bias is not None and abs(bias) <= self.robust.bias_tolerance_db:
            self.driving_counts = True  # decided for the mission: no half-mixed belief
            for held in self._held:
                self._add_to_belief(*held)
            self._held.clear()
            self._held_count = 0

    def _add_to_belief(self, x: FloatArray, y: FloatArray, spl: FloatArray) -> None:
        """Samples for the belief, and for the places the point-source fit weighs."""
        self.belief.add(x, y, spl)
        keep = np.isfinite(x) & np.isfinite(y) & np.isfinite(spl)
        self.places.add(x[keep], y[keep], spl[keep])

    def _open_argmax(self, grid_mean: FloatArray) -> int | None:
        """The argmax's grid index over the open arena minus every decoy (None when
        nothing is left open)."""
        open_points = self.coverage.open_mask(self.context.margin_m) & ~self._decoys
        if not np.any(open_points):
            return None
        return int(np.argmax(np.where(open_points, grid_mean, -np.inf)))

    def _expected_source(self, grid_mean: FloatArray) -> Point:
        """Where one point source would be, if one explains the data (``_fitted_source``);
        else the argmax over the open arena minus every decoy: a peak of the belief that a
        robot reached without ending the mission (a reflection, a second, weaker source).
        The paper's exclusion of visited places removes only the success radius around
        it, and the swarm then circles the peak's loud neighbourhood cell by cell."""
        fitted = self._fitted_source()
        if fitted is not None:
            return fitted
        index = self._open_argmax(grid_mean)
        if index is None:
            return super()._expected_source(grid_mean)
        x, y = self.coverage.points[index]
        return float(x), float(y)

    def _fitted_source(self) -> Point | None:
        """The open grid point (every second one, minus decoys) where a point source fits
        the places beside the decoys best, if the fit is within ``fit_rms_db``;
        None while the data are too few or too close together to place a source (the
        start's cluster of robots fits a source anywhere along the gradient)."""
        params = self.robust
        if params.fit_rms_db <= 0.0:
            return None
        heard = self._heard_beside_decoys()
        if len(heard.levels) < params.fit_min_places:
            return None
        spread = params.fit_spread_m * self.scale
        if np.ptp(heard.positions[:, 0]) < spread and np.ptp(heard.positions[:, 1]) < spread:
            return None
        open_points = self.coverage.open_mask(self.context.margin_m) & ~self._decoys
        every_second = self._fit_candidates[open_points[self._fit_candidates]]
        fit = fit_point_source(heard, self.coverage.points[every_second])
        if fit is None or fit.rms_db > params.fit_rms_db:
            return None
        return fit.position

    def _heard_beside_decoys(self) -> HeardLevels:
        """The places' mean levels minus those within ``decoy_radius_m`` of a decoy: they
        hear the decoy, and with them in, no single source fits (reflection C3 over seeds
        0-9, places of 2 cm: median 2.28 x the ideal with them, 2.09 without)."""
        heard = HeardLevels.of(self.places)
        if not self.decoys:
            return heard
        radius = self.robust.decoy_radius_m * self.scale
        x, y = heard.positions[:, 0], heard.positions[:, 1]
        keep = np.ones(len(heard.levels), dtype=bool)
        for cx, cy in self.decoys:
            keep &= np.hypot(x - cx, y - cy) > radius
        return HeardLevels(heard.positions[keep], heard.counts[keep], heard.levels[keep])

    def _before_argmax(self, grid_mean: FloatArray) -> None:
        self._note_decoy(grid_mean)
        self._expected_index = self._open_argmax(grid_mean)

    def _note_decoy(self, grid_mean: FloatArray) -> None:
        """The last expected source is visited and was a peak of the belief. The
        ``decoy_visits``-th such visited peak within ``decoy_radius_m`` of the others marks
        a decoy around their centre: a swarm that reached a peak and found nothing circles
        it, while a peak only slightly off the true source is followed by the source."""
        last = self._expected_index
        if last is None or not self.coverage.visited.ravel()[last]:
            return
        if grid_mean[last] < float(np.median(grid_mean)) + self.robust.decoy_peak_db:
            return  # the argmax of a flat belief, not a peak
        radius = self.robust.decoy_radius_m * self.scale
        point = self.coverage.points[last]
        near = [p for p in self._visited_peaks if np.hypot(*(p - point)) <= radius]
        self._visited_peaks = [*near, point]
        if len(self._visited_peaks) < self.robust.decoy_visits:
            return
        centre = np.mean(self._visited_peaks, axis=0)
        around = np.sum((self.coverage.points - centre) ** 2, axis=1) <= radius**2
        if np.mean(self.coverage.visited.ravel()[around]) < self.robust.decoy_surround:
            return  # a peak at the edge of the data: the field may rise beyond it (kept)
        self._visited_peaks = []
        self._decoys |= np.sum((self.coverage.points - centre) ** 2, axis=1) <= radius**2
        self.decoys.append((float(centre[0]), float(centre[1])))

    @property
    def reach(self) -> float:
        """Legs of ``leg_s`` at the nominal speed, not the agent's V*T: every leg ends
        in a stop to listen, and fewer, longer legs waste less of the mission on them.
        Once driving is shown not to matter there are no stops: BS-P's V*T."""
        if self.driving_counts:
            return self.context.max_step_m
        return self.context.nominal_speed_mps * self.robust.leg_s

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
