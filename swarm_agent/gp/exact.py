"""The exact GP with given hyperparameters: the yardstick for the fast belief (tests only).

O(n^3); it takes raw samples, normalised with the same offset and scale as the belief.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve

from swarm_agent.gp.kernel import Hyperparameters, se_kernel

FloatArray = NDArray[np.float64]


class ExactGP:
    def __init__(
        self,
        points: FloatArray,
        spl: FloatArray,
        hyper: Hyperparameters,
        offset: float,
        scale: float,
    ) -> None:
        self.points = points
        self.hyper = hyper
        self.offset = offset
        self.scale = scale
        k = se_kernel(points, points, hyper.lengthscale, hyper.signal_var)
        k[np.diag_indices_from(k)] += hyper.noise_var
        self._factor = cho_factor(k, lower=True)
        self._alpha = cho_solve(self._factor, (spl - offset) / scale)

    def mean_and_std(self, query: FloatArray) -> tuple[FloatArray, FloatArray]:
        k = se_kernel(query, self.points, self.hyper.lengthscale, self.hyper.signal_var)
        mean = self.offset + self.scale * (k @ self._alpha)
        v = cho_solve(self._factor, k.T)
        var = self.hyper.signal_var - np.einsum("ij,ji->i", k, v)
        return mean, self.scale * np.sqrt(np.maximum(var, 0.0))
