"""Bayes-Swarm and BS-P (DESIGN section 7): GP-belief planners that decide in milliseconds.

Every robot keeps its own GP belief over all samples, own and peers' (``FieldBelief``),
and at each arrival maximises

    (alpha * Omega + (1 - alpha) * beta * Sigma) * Gamma   subject to |x - x_t| <= V*T

over a polar set of reachable points (rays of equal angle from the robot, so that the
choice turns with the arena), then refines around the best one. Omega pulls towards the
expected source location, Sigma rewards uncertainty along the way there, Gamma keeps
robots apart (Gonzalez's local penalty for Bayes-Swarm, the paper's linear term for
BS-P). alpha moves from ``alpha_start`` to ``alpha_end`` with time constant
``alpha_tau_s``.

Two choices beyond the papers, both documented in ``docs/algorithms.md``:

- The expected source location is the belief's argmax over the arena *minus every place a
  robot has sampled within the success radius* (``CoverageGrid``): while the mission
  runs, the source is not there. That is the escape from a local optimum: once robots
  have been at one, the argmax moves on.
- Before the first move a robot waits (in steps of ``wait_step_s``, at most
  ``max_wait_s``) until it holds ``min_samples`` samples from every robot of the team
  (or the robots' levels already differ by ``clear_spread_db``): the start formation is
  then a small sensor array that shows the gradient, instead of a first leg in a blind
  direction. The robots then leave one after the other, the one hearing the loudest
  first, ``stagger_s`` apart, so that each sees the others' plans.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Annotated, ClassVar

import msgspec
import numpy as np

from swarm_agent.algorithms import acquisition
from swarm_agent.algorithms.base import (
    AlgorithmContext,
    BeliefMap,
    FloatArray,
    Point,
    Proposal,
    Samples,
    SearchAlgorithm,
)
from swarm_agent.algorithms.coverage import CoverageGrid, inside_arena
from swarm_agent.config import Arena
from swarm_agent.gp import Belief, FieldBelief, HyperBounds
from swarm_agent.gp.belief import CELL_M
from swarm_agent.gp.hyper import Prior

Fraction = Annotated[float, msgspec.Meta(ge=0, le=1)]
NonNegative = Annotated[float, msgspec.Meta(ge=0)]
Positive = Annotated[float, msgspec.Meta(gt=0)]


class BayesSwarmParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """``[algorithms.bayes-swarm]`` / ``[algorithms.bs-p]``; see docs/algorithms.md."""

    alpha_start: Fraction = 0.6
    alpha_end: Fraction = 0.9
    alpha_tau_s: Positive = 30.0
    beta: NonNegative = 1.0
    rays: Annotated[int, msgspec.Meta(ge=8, le=360, multiple_of=4)] = 24
    rings: Annotated[int, msgspec.Meta(ge=2, le=64)] = 8
    path_points: Annotated[int, msgspec.Meta(ge=2, le=64)] = 8
    grid_step_m: Annotated[float, msgspec.Meta(gt=0, le=0.5)] = 0.05
    exclusion_fraction: Fraction = 0.9
    min_samples: Annotated[int, msgspec.Meta(ge=0)] = 5
    max_wait_s: NonNegative = 3.0
    wait_step_s: Positive = 0.1
    stagger_s: NonNegative = 0.3
    clear_spread_db: NonNegative = 4.0
    refit_growth: Annotated[float, msgspec.Meta(gt=1)] = 1.25
    fit_points: Annotated[int, msgspec.Meta(ge=16, le=2000)] = 80  # see docs/algorithms.md
    explore_alpha: Fraction = 0.1
    explore_epsilon_m: NonNegative = 0.1


PAPER_HALF_WIDTH_M = 1.0
"""Half the side of the paper's arena, the size the belief's defaults were chosen for."""


def arena_scale(arena: Arena) -> float:
    """How many times the paper's arena this one is (its larger half side over 1 m, at
    least 1). Length-scale bounds and prior, belief cells and the candidate grid grow
    with it, so a 10 m arena is planned like the paper's 2 m one, only larger; the
    paper's arena and smaller ones keep the defaults exactly."""
    half = max(arena.x_max - arena.x_min, arena.y_max - arena.y_min) / 2.0
    return max(1.0, half / PAPER_HALF_WIDTH_M)


def _no_penalty(points: FloatArray) -> FloatArray:
    return np.zeros(points.shape[:-1])


@dataclass(frozen=True)
class _Frame:
    """What one decision scores candidates against."""

    here: Point
    expected: Point
    log_gamma: Callable[[FloatArray], FloatArray]
    alpha: float
    prior_std: float
    reach: float


class BayesSwarm(SearchAlgorithm):
    """Bayes-Swarm (Ghassemi and Chowdhury 2020, 2022) with Gonzalez's local penalty."""

    name: ClassVar[str] = "bayes-swarm"
    Params: ClassVar[type[msgspec.Struct]] = BayesSwarmParams
    uses_peer_data: ClassVar[bool] = True
    explore_trigger: ClassVar[bool] = False

    def __init__(self, context: AlgorithmContext, params: msgspec.Struct | None = None) -> None:
        super().__init__(context, params)
        self.settings: BayesSwarmParams = self.params
        arena = context.arena
        self.scale = arena_scale(arena)
        self.coverage = CoverageGrid(
            arena,
            self.settings.grid_step_m * self.scale,
            self.settings.exclusion_fraction * context.success_radius_m,
        )
        self.belief = self._make_belief()
        self.last_position: dict[int, Point] = {}
        self.level_sum: dict[int, float] = {}
        self.count: dict[int, int] = {}
        self.moved = False
        self.ready_since: float | None = None
        self.expected_source: Point | None = None

    def _make_belief(self) -> Belief:
        f, bounds, prior = self.scale, HyperBounds(), Prior()
        (low, high), (centre, spread) = bounds.lengthscale, prior.lengthscale
        return FieldBelief(
            self.context.arena,
            cell_m=CELL_M * f,
            bounds=replace(bounds, lengthscale=(low * f, high * f)),
            prior=replace(prior, lengthscale=(centre * f, spread)),
            fixed_points=self.coverage.points,
            refit_growth=self.settings.refit_growth,
            max_fit_points=self.settings.fit_points,
        )

    # -- data ---------------------------------------------------------------------------

    def tell(self, robot: int, samples: Samples) -> None:
        finite = np.isfinite(samples.x) & np.isfinite(samples.y) & np.isfinite(samples.spl)
        x, y, spl = samples.x[finite], samples.y[finite], samples.spl[finite]
        if len(x) == 0:
            return
        self._believe(x, y, spl, samples.drive[finite])
        self.coverage.stamp(x, y)
        self.last_position[robot] = (float(x[-1]), float(y[-1]))
        self.level_sum[robot] = self.level_sum.get(robot, 0.0) + float(np.sum(spl))
        self.count[robot] = self.count.get(robot, 0) + len(x)

    def _believe(self, x: FloatArray, y: FloatArray, spl: FloatArray, drive: FloatArray) -> None:
        """Put samples into the belief; the paper's planners take every one alike."""
        self.belief.add(x, y, spl)

    def forget(self, robot: int) -> None:
        super().forget(robot)
        self.last_position.pop(robot, None)

    # -- deciding -----------------------------------------------------------------------

    def alpha(self, t: float) -> float:
        s = self.settings
        return s.alpha_end + (s.alpha_start - s.alpha_end) * math.exp(-max(t, 0.0) / s.alpha_tau_s)

    def _waiting(self, t: float) -> bool:
        """Hold at the start until the team's first samples are in, then leave in turn."""
        s = self.settings
        if self.moved or t > s.max_wait_s + self.context.robots * s.stagger_s:
            return False  # only at the start; a robot that joins late does not wait
        if not self._start_is_informative() and t < s.max_wait_s:
            return True
        if self.ready_since is None:
            self.ready_since = t
        return t < self.ready_since + self._rank() * s.stagger_s

    def _start_is_informative(self) -> bool:
        """Every robot has ``min_samples`` samples in, or the robots' levels already differ
        by ``clear_spread_db`` (robots far apart: one sample each shows the gradient)."""
        s, me = self.settings, self.context.robot_id
        if self.count.get(me, 0) == 0 or len(self.count) < self.context.robots:
            return False
        if all(count >= s.min_samples for count in self.count.values()):
            return True
        levels = [self.level_sum[r] / self.count[r] for r in self.count]
        return max(levels) - min(levels) >= s.clear_spread_db

    def _rank(self) -> int:
        """How many robots heard a louder start than this one (ties by id)."""
        me = self.context.robot_id
        mean = {r: self.level_sum[r] / self.count[r] for r in self.count if self.count[r]}
        mine = mean.get(me, -math.inf)
        return sum(1 for r, level in mean.items() if (level, -r) > (mine, -me))

    def _peer_points(self) -> FloatArray:
        """Peers' planned waypoints; a peer with none counts where it was last seen."""
        points = dict(self.last_position)
        points.pop(self.context.robot_id, None)
        points.update(self.peer_plans)
        return acquisition.as_points(list(points.values()))

    def _expected_source(self, grid_mean: FloatArray) -> Point:
        open_points = self.coverage.open_mask(self.context.margin_m)
        if not np.any(open_points):
            open_points = np.ones_like(open_points)
        index = int(np.argmax(np.where(open_points, grid_mean, -np.inf)))
        x, y = self.coverage.points[index]
        return float(x), float(y)

    def _before_argmax(self, grid_mean: FloatArray) -> None:
        """Called by ``ask`` only (never by ``belief_map``: exporting the belief must not
        change what the planner does); the paper's planners keep no state here."""

    def log_penalty(
        self, peers: FloatArray, grid_mean: FloatArray
    ) -> Callable[[FloatArray], FloatArray]:
        """log Gamma as a function of candidate points: the local penalty of Gonzalez et al.
        around each peer's planned point. Its inputs (the belief at the peers' points, L and
        M) are taken once per decision, not once per batch of candidates."""
        if len(peers) == 0:
            return _no_penalty
        peer_mean, peer_std = self.belief.mean_and_std(peers)
        lipschitz, best = self._lipschitz(grid_mean), float(np.max(grid_mean))

        def log_gamma(points: FloatArray) -> FloatArray:
            return acquisition.local_penalty(
                points,
                peers,
                peer_mean=peer_mean,
                peer_std=peer_std,
                lipschitz=lipschitz,
                best=best,
            )

        return log_gamma

    def _lipschitz(self, grid_mean: FloatArray) -> float:
        """The largest slope of the posterior mean on the grid (dB per metre)."""
        values = grid_mean.reshape(self.coverage.shape)
        gx, gy = np.gradient(values, self.coverage.step)
        return max(float(np.max(np.hypot(gx, gy))), 1e-6)

    def ask(self, position: Point, t: float) -> Proposal:
        here = (float(position[0]), float(position[1]))
        if self._waiting(t) or not self.belief.ready:
            return Proposal(waypoint=here, wait_s=self.settings.wait_step_s)
        self.belief.update()
        grid_mean = self.belief.fixed_mean()
        self._before_argmax(grid_mean)
        expected = self._expected_source(grid_mean)
        self.expected_source = expected
        frame = _Frame(
            here=here,
            expected=expected,
            log_gamma=self.log_penalty(self._peer_points(), grid_mean),
            alpha=self.alpha(t),
            prior_std=max(self.belief.prior_std_db, 1e-9),
            reach=self.reach,
        )
        waypoint = self._best_point(frame)
        if self.explore_trigger and math.dist(waypoint, here) < self.settings.explore_epsilon_m:
            waypoint = self._best_point(replace(frame, alpha=self.settings.explore_alpha))
        self.moved = True
        return Proposal(waypoint=self.clip(*waypoint), expected_source=expected)

    @property
    def reach(self) -> float:
        """How far the next waypoint may be: ``context.max_step_m`` (V*T)."""
        return self.context.max_step_m

    def belief_map(self, nx: int, ny: int) -> BeliefMap | None:
        if not self.moved:
            return None  # no belief fitted yet; fitting here would shift the decisions
        a = self.context.arena
        gx, gy = np.meshgrid(np.linspace(a.x_min, a.x_max, nx), np.linspace(a.y_min, a.y_max, ny))
        mean, std = self.belief.mean_and_std(np.column_stack([gx.ravel(), gy.ravel()]))
        return BeliefMap(
            mean_db=mean.reshape(ny, nx),
            std_db=std.reshape(ny, nx),
            expected_source=self._expected_source(self.belief.fixed_mean()),
            samples=self.belief.samples,
        )

    def _best_point(self, frame: _Frame) -> Point:
        """The acquisition's maximiser: a polar sweep, then two rounds of local refinement."""
        s = self.settings
        here, reach = frame.here, frame.reach
        offset = float(self.context.rng.uniform(0.0, 2.0 * math.pi / s.rays))
        rays = acquisition.polar_candidates(here, reach, s.rays, s.rings, offset)
        flat = rays.reshape(-1, 2)
        _, std = self.belief.mean_and_std(flat)
        sigma = acquisition.ray_sigma(std.reshape(s.rays, s.rings), reach / s.rings).ravel()
        inside = self._feasible(flat)
        extra = self._towards(here, frame.expected, reach)
        points = np.vstack([flat[inside], extra])
        sigma = np.concatenate([sigma[inside], self._path_sigma(here, extra)])
        scores = self._score(frame, points, sigma)
        best = points[int(np.argmax(scores))]
        top = float(np.max(scores))
        radius_step, angle_step = reach / s.rings, 2.0 * math.pi / s.rays
        for _ in range(2):
            radius_step, angle_step = radius_step / 2.0, angle_step / 2.0
            local = self._around(here, best, radius_step, angle_step, reach)
            local = local[self._feasible(local)]
            if len(local) == 0:
                break
            local_scores = self._score(frame, local, self._path_sigma(here, local))
            if float(np.max(local_scores)) > top:
                best = local[int(np.argmax(local_scores))]
                top = float(np.max(local_scores))
        return float(best[0]), float(best[1])

    def _score(self, frame: _Frame, points: FloatArray, sigma: FloatArray) -> FloatArray:
        omega = acquisition.omega(points, frame.expected, frame.here, frame.reach)
        sigma_norm = sigma / (frame.prior_std * frame.reach)
        return acquisition.log_score(
            frame.alpha, self.settings.beta, omega, sigma_norm, frame.log_gamma(points)
        )

    def _path_sigma(self, here: Point, targets: FloatArray) -> FloatArray:
        def std(points: FloatArray) -> FloatArray:
            return self.belief.mean_and_std(points)[1]

        return acquisition.path_sigma(here, targets, std, self.settings.path_points)

    def _feasible(self, points: FloatArray) -> np.ndarray:
        return inside_arena(points, self.context.arena, self.context.margin_m)

    @staticmethod
    def _towards(here: Point, target: Point, reach: float) -> FloatArray:
        """The expected source itself if reachable, else the reachable point towards it."""
        distance = math.dist(here, target)
        if distance <= reach or distance == 0.0:
            return acquisition.as_points([target])
        f = reach / distance
        return acquisition.as_points(
            [(here[0] + f * (target[0] - here[0]), here[1] + f * (target[1] - here[1]))]
        )

    @staticmethod
    def _around(
        here: Point, best: FloatArray, radius_step: float, angle_step: float, reach: float
    ) -> FloatArray:
        """A 3 x 3 polar patch around ``best`` (radius and bearing from ``here``), in reach."""
        dx, dy = best[0] - here[0], best[1] - here[1]
        radius, angle = math.hypot(dx, dy), math.atan2(dy, dx)
        radii = np.clip(radius + radius_step * np.array([-1.0, 0.0, 1.0]), 0.0, reach)
        angles = angle + angle_step * np.array([-1.0, 0.0, 1.0])
        r, a = np.meshgrid(radii, angles)
        return np.column_stack(
            [here[0] + (r * np.cos(a)).ravel(), here[1] + (r * np.sin(a)).ravel()]
        )


class BayesSwarmP(BayesSwarm):
    """BS-P: the paper's linear penalty ``1 + |x - x_p| / (1 + |x_U - x_L|)`` per peer, and
    its exploration trigger (a next step shorter than ``explore_epsilon_m`` is replanned
    with ``alpha = explore_alpha``)."""

    name: ClassVar[str] = "bs-p"
    explore_trigger: ClassVar[bool] = True

    def log_penalty(
        self, peers: FloatArray, grid_mean: FloatArray
    ) -> Callable[[FloatArray], FloatArray]:
        diagonal = self.context.arena.diagonal
        return lambda points: acquisition.bsp_penalty(points, peers, diagonal)
