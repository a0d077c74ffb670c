"""A sparse GP on a fixed grid of inducing points, updated sample by sample.

The deterministic-training-conditional approximation (DTC; Quinonero-Candela and
Rasmussen 2005) summarises every sample in three running sums over the m inducing points:
``G = sum k k^T``, ``u = sum k`` and ``h = sum k y``, with ``k`` the kernel between the
sample and the inducing points. A new sample costs O(m^2); a decision solves one m x m
system, O(m^3), whatever the number of samples. Targets are normalised with a mean and a
scale that stay fixed until the next hyperparameter fit, so the sums stay in raw units.

The inducing points form a square grid over the arena with a spacing of at most 0.6
length scales, which keeps the posterior mean within a small fraction of a decibel of
the exact GP's (checked by the tests against ``swarm_agent.gp.exact``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from swarm_agent.config import Arena
from swarm_agent.gp.kernel import Hyperparameters, se_kernel
from swarm_agent.gp.linalg import cholesky_lower, solve_lower

FloatArray = NDArray[np.float64]

MAX_INDUCING_PER_AXIS = 18
MIN_INDUCING_PER_AXIS = 5
SPACING_IN_LENGTHSCALES = 0.6
JITTER = 1e-6


def inducing_grid(arena: Arena, lengthscale: float) -> FloatArray:
    """Grid points covering the arena, spaced by at most 0.6 length scales (capped)."""

    def axis(low: float, high: float) -> FloatArray:
        count = math.ceil((high - low) / (SPACING_IN_LENGTHSCALES * lengthscale)) + 1
        count = min(max(count, MIN_INDUCING_PER_AXIS), MAX_INDUCING_PER_AXIS)
        return np.linspace(low, high, count)

    gx, gy = np.meshgrid(axis(arena.x_min, arena.x_max), axis(arena.y_min, arena.y_max))
    return np.column_stack([gx.ravel(), gy.ravel()])


class SparseField:
    """DTC posterior of a normalised field for fixed hyperparameters and normalisation."""

    def __init__(
        self,
        arena: Arena,
        hyper: Hyperparameters,
        offset: float,
        scale: float,
        fixed_points: FloatArray | None = None,
    ) -> None:
        self.hyper = hyper
        self.offset = offset
        self.scale = scale
        self.inducing = inducing_grid(arena, hyper.lengthscale)
        m = len(self.inducing)
        k_mm = self._k(self.inducing)
        k_mm[np.diag_indices(m)] += JITTER * hyper.signal_var
        self._chol_mm = cholesky_lower(k_mm)
        self._inv_chol_mm = solve_lower(self._chol_mm, np.eye(m))
        self._g = np.zeros((m, m))
        self._u = np.zeros(m)
        self._h = np.zeros(m)
        self._fixed = fixed_points
        self._k_fixed = self._k(fixed_points) if fixed_points is not None else None
        self._dirty = True
        self._weights = np.zeros(m)
        self._cov_correction = np.zeros((m, m))

    def _k(self, points: FloatArray) -> FloatArray:
        return se_kernel(points, self.inducing, self.hyper.lengthscale, self.hyper.signal_var)

    def add(self, points: FloatArray, values: FloatArray, counts: FloatArray | None = None) -> None:
        """Fold samples (or pooled cells with ``counts`` and value ``values`` = sums) in."""
        if len(points) == 0:
            return
        k = self._k(points)
        weights = np.ones(len(points)) if counts is None else counts
        self._g += k.T @ (k * weights[:, None])
        self._u += k.T @ weights
        self._h += k.T @ values
        self._dirty = True

    def _solve(self) -> None:
        if not self._dirty:
            return
        m = len(self.inducing)
        noise = self.hyper.noise_var
        inner = self._inv_chol_mm @ self._g @ self._inv_chol_mm.T / noise
        inner[np.diag_indices(m)] += 1.0
        chol_b = cholesky_lower(inner)
        p2 = solve_lower(chol_b, self._inv_chol_mm)
        b = (self._h - self.offset * self._u) / (self.scale * noise)
        self._weights = p2.T @ (p2 @ b)
        self._cov_correction = self._inv_chol_mm.T @ self._inv_chol_mm - p2.T @ p2
        self._dirty = False

    def mean(self, points: FloatArray) -> FloatArray:
        """Posterior mean in dB at ``points`` (n, 2)."""
        self._solve()
        return self.offset + self.scale * (self._k(points) @ self._weights)

    def mean_and_std(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Posterior mean and standard deviation of the field (not of a sample) in dB."""
        self._solve()
        k = self._k(points)
        var = self.hyper.signal_var - np.einsum("ij,ij->i", k @ self._cov_correction, k)
        std = np.sqrt(np.maximum(var, 0.0))
        return self.offset + self.scale * (k @ self._weights), self.scale * std

    def fixed_mean(self) -> FloatArray:
        """Posterior mean in dB at the ``fixed_points`` given at construction (cached kernel)."""
        if self._k_fixed is None:
            raise ValueError("no fixed points were given")
        self._solve()
        return self.offset + self.scale * (self._k_fixed @ self._weights)
