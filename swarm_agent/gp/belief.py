"""``FieldBelief``: the GP over a mission's samples that planners query at every decision.

Three parts with one job each: ``CellStore`` (bounded memory), ``SparseField`` (the
posterior for fixed hyperparameters, updated sample by sample) and ``fit_hyperparameters``
(MAP on pooled points). The schedule ties them together: hyperparameters and the target
normalisation are refit when the number of samples has grown by ``refit_growth`` since
the last fit (warm-started there), and the sparse sums are then rebuilt from the cells.
Between fits a decision costs one m x m solve plus the queries. Early in a mission
(little data) a fit happens at almost every decision and is cheap; late in a long one
fits are rare and still bounded by ``max_fit_points``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from swarm_agent.config import Arena
from swarm_agent.gp.cells import CellStore
from swarm_agent.gp.hyper import PooledData, Prior, fit_hyperparameters
from swarm_agent.gp.kernel import HyperBounds, Hyperparameters
from swarm_agent.gp.sparse import SparseField

FloatArray = NDArray[np.float64]


class Belief(Protocol):
    """What a planner asks of a belief; ``FieldBelief`` and the naive baseline both fit."""

    hyper: Hyperparameters
    fits: int

    @property
    def samples(self) -> int: ...

    @property
    def ready(self) -> bool: ...

    @property
    def prior_std_db(self) -> float: ...

    def add(self, x: FloatArray, y: FloatArray, spl: FloatArray) -> None: ...

    def update(self) -> bool: ...

    def mean(self, points: FloatArray) -> FloatArray: ...

    def mean_and_std(self, points: FloatArray) -> tuple[FloatArray, FloatArray]: ...

    def fixed_mean(self) -> FloatArray: ...


CELL_M = 0.02
"""Side of the cells samples are pooled into (m), for the paper's 2 m arena."""

MIN_SCALE_DB = 1.0
"""Floor of the target scale: a near-flat start must not blow the noise up into dB."""

MIN_NOISE_DB = 0.5
"""Floor of the noise standard deviation in dB, whatever the fit says. The e-puck2's raw
amplitudes are integers, and at 40 dB a step of one is almost 1 dB: even a noise-free
field reaches the planner as a staircase, and a GP allowed to fit those steps shrinks its
length scale to the bound and loses the gradient."""


class FieldBelief:
    """A GP belief over the SPL field from every sample told to it, own and peers'."""

    def __init__(
        self,
        arena: Arena,
        *,
        fixed_points: FloatArray | None = None,
        cell_m: float = CELL_M,
        pool_factors: tuple[int, ...] = (2, 3, 4, 5, 6, 8, 10),
        max_fit_points: int = 80,
        refit_growth: float = 1.25,
        min_fit_samples: int = 8,
        bounds: HyperBounds | None = None,
        prior: Prior | None = None,
    ) -> None:
        if refit_growth <= 1.0:
            raise ValueError("refit_growth must be above 1")
        if not pool_factors or min(pool_factors) < 1:
            raise ValueError("pool_factors must be positive integers")
        self.arena = arena
        self.bounds = bounds or HyperBounds()
        self.prior = prior or Prior()
        self.cells = CellStore(arena, cell_m)
        self.pool_factors = tuple(sorted(pool_factors))
        self.max_fit_points = max_fit_points
        self.refit_growth = refit_growth
        self.min_fit_samples = min_fit_samples
        self.fixed_points = fixed_points
        self.hyper = Hyperparameters()
        self.fits = 0
        self._fitted_at = 0
        self._field: SparseField | None = None
        self._pool_index = 0

    @property
    def samples(self) -> int:
        return self.cells.samples

    def add(self, x: FloatArray, y: FloatArray, spl: FloatArray) -> None:
        """Take in samples; non-finite ones are dropped here."""
        keep = np.isfinite(x) & np.isfinite(y) & np.isfinite(spl)
        if not np.all(keep):
            x, y, spl = x[keep], y[keep], spl[keep]
        if len(x) == 0:
            return
        self.cells.add(x, y, spl)
        if self._field is not None:
            self._field.add(np.column_stack([x, y]), spl)

    @property
    def ready(self) -> bool:
        """True once there is a posterior to query (at least ``min_fit_samples`` samples)."""
        return self._field is not None or self.samples >= self.min_fit_samples

    def update(self) -> bool:
        """Refit if the schedule says so; True if it did. Call once per decision."""
        if self.samples < self.min_fit_samples:
            return False
        if self._field is not None and self.samples < self.refit_growth * self._fitted_at:
            return False
        self.refit()
        return True

    def normalisation(self) -> tuple[float, float]:
        """Target offset and scale (dB) from every sample so far."""
        n = self.cells.samples
        mean = self.cells.total / n
        var = max(self.cells.total_sq / n - mean * mean, 0.0)
        return mean, max(math.sqrt(var), MIN_SCALE_DB)

    def pooled(self, offset: float, scale: float) -> PooledData:
        """The cells pooled coarsely enough to give at most ``max_fit_points`` points
        (trying the ``pool_factors`` in turn), normalised, for the likelihood. Pooling on
        the grid, not subsampling, keeps the fit the same when the arena is turned."""
        # Cells are only ever added, so the factor never shrinks: start from the last one.
        for factor in self.pool_factors[self._pool_index :]:
            points, counts, sums, sums_sq = self.cells.coarsened(factor)
            if len(counts) <= self.max_fit_points:
                break
            self._pool_index = min(self._pool_index + 1, len(self.pool_factors) - 1)
        means = sums / counts
        scatter = np.maximum(sums_sq - sums * means, 0.0) / (scale * scale)
        return PooledData(points, counts, (means - offset) / scale, scatter)

    def refit(self) -> None:
        """Fit hyperparameters and normalisation now, and rebuild the posterior."""
        offset, scale = self.normalisation()
        data = self.pooled(offset, scale)
        first = self.fits == 0
        extra = (
            (Hyperparameters(lengthscale=0.3), Hyperparameters(lengthscale=1.2)) if first else ()
        )
        self.hyper = fit_hyperparameters(
            data,
            self.hyper,
            self.bounds_for(scale),
            self.prior,
            extra_starts=extra,
            max_iterations=40 if first else 15,
        )
        field = SparseField(self.arena, self.hyper, offset, scale, self.fixed_points)
        field.add(self.cells.centroids, self.cells.sums, self.cells.count)
        self._field = field
        self._fitted_at = self.samples
        self.fits += 1

    def bounds_for(self, scale: float) -> HyperBounds:
        """The bounds with the noise floor (``MIN_NOISE_DB``) in this normalisation's units."""
        low, high = self.bounds.noise_var
        floor = min((MIN_NOISE_DB / scale) ** 2, high)
        return replace(self.bounds, noise_var=(max(low, floor), high))

    @property
    def field(self) -> SparseField:
        """The current posterior; fits once if there is none yet."""
        if self._field is None:
            if self.samples < 2:
                raise ValueError("the belief holds fewer than two samples")
            self.refit()
        assert self._field is not None
        return self._field

    def mean(self, points: FloatArray) -> FloatArray:
        return self.field.mean(points)

    def mean_and_std(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self.field.mean_and_std(points)

    def fixed_mean(self) -> FloatArray:
        return self.field.fixed_mean()

    @property
    def prior_std_db(self) -> float:
        """The posterior's standard deviation far from any data, in dB."""
        return self.field.scale * math.sqrt(self.hyper.signal_var)
