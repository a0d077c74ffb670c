"""The squared-exponential kernel and the hyperparameters that shape it.

Isotropic on purpose: the belief must not care how the arena is oriented, so a field
rotated with its data gives the same decisions rotated (DESIGN section 7).
Hyperparameters live in normalised target units (targets are centred and scaled before
fitting), so the same bounds mean the same thing in a quiet lab and a loud one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Hyperparameters:
    """Length scale (m), signal variance and noise variance (normalised target units)."""

    lengthscale: float = 0.5
    signal_var: float = 1.0
    noise_var: float = 0.1

    def as_log(self) -> FloatArray:
        return np.log([self.lengthscale, self.signal_var, self.noise_var])

    @classmethod
    def from_log(cls, theta: FloatArray) -> Hyperparameters:
        lengthscale, signal_var, noise_var = (float(v) for v in np.exp(theta))
        return cls(lengthscale, signal_var, noise_var)


@dataclass(frozen=True)
class HyperBounds:
    """What a 2 m arena can mean: no wiggles finer than ``lengthscale[0]`` (the field of a
    point source changes on the scale of the distance to it, and the success radius is
    0.2 m), nothing flatter than a few arena widths, and a noise floor so that the fit
    never explains noise as structure."""

    lengthscale: tuple[float, float] = (0.2, 3.0)
    signal_var: tuple[float, float] = (0.05, 20.0)
    noise_var: tuple[float, float] = (1e-3, 2.0)

    def log_bounds(self) -> list[tuple[float, float]]:
        return [
            (math.log(self.lengthscale[0]), math.log(self.lengthscale[1])),
            (math.log(self.signal_var[0]), math.log(self.signal_var[1])),
            (math.log(self.noise_var[0]), math.log(self.noise_var[1])),
        ]

    def clip(self, hyper: Hyperparameters) -> Hyperparameters:
        low, high = zip(*self.log_bounds(), strict=True)
        return Hyperparameters.from_log(np.clip(hyper.as_log(), low, high))


def squared_distances(a: FloatArray, b: FloatArray) -> FloatArray:
    """Pairwise squared distances between the rows of ``a`` (n, 2) and ``b`` (m, 2)."""
    # |a|^2 + |b|^2 - 2 a.b, evaluated in that order, in place: one n x m array, not four
    # (the planner builds these at every refit; the same bits as the plain expression).
    d = np.einsum("ij,ij->i", a, a)[:, None] + np.einsum("ij,ij->i", b, b)[None, :]
    cross = a @ b.T
    cross *= 2.0
    d -= cross
    return np.maximum(d, 0.0, out=d)


def se_kernel(a: FloatArray, b: FloatArray, lengthscale: float, signal_var: float) -> FloatArray:
    """``signal_var * exp(-|a - b|^2 / (2 lengthscale^2))`` for every pair of rows."""
    k = squared_distances(a, b)
    k *= -0.5 / (lengthscale * lengthscale)
    np.exp(k, out=k)
    k *= signal_var
    return k
