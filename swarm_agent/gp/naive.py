"""The naive baseline belief: scikit-learn's GP refit from scratch at every decision.

This is what published Bayes-Swarm implementations do (DESIGN section 7): all raw samples,
hyperparameters optimised anew each time, O(n^3) per decision. It is here to be measured
against (``swarm-bench decision``, planner ``naive-gp``), with the same kernel family,
bounds (noise floor included) and normalisation as ``FieldBelief`` so that only the method differs.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from swarm_agent.gp.belief import MIN_NOISE_DB
from swarm_agent.gp.kernel import HyperBounds, Hyperparameters

FloatArray = NDArray[np.float64]


class RefitEveryDecisionBelief:
    """The ``FieldBelief`` interface on top of ``GaussianProcessRegressor``."""

    def __init__(
        self, rng: np.random.Generator, fixed_points: FloatArray, bounds: HyperBounds | None = None
    ) -> None:
        self.rng = rng
        self.fixed_points = fixed_points
        self.bounds = bounds or HyperBounds()
        self.hyper = Hyperparameters()
        self.fits = 0
        self._x: list[FloatArray] = []
        self._spl: list[FloatArray] = []
        self._samples = 0
        self._model: GaussianProcessRegressor | None = None

    @property
    def samples(self) -> int:
        return self._samples

    @property
    def ready(self) -> bool:
        return self._samples >= 8

    def add(self, x: FloatArray, y: FloatArray, spl: FloatArray) -> None:
        keep = np.isfinite(x) & np.isfinite(y) & np.isfinite(spl)
        if np.any(keep):
            self._x.append(np.column_stack([x[keep], y[keep]]))
            self._spl.append(spl[keep])
            self._samples += int(np.sum(keep))

    def update(self) -> bool:
        """Refit everything, hyperparameters included: the baseline's whole point."""
        if self._samples < 2:
            return False
        b = self.bounds
        spl = np.concatenate(self._spl)
        scale = float(np.std(spl)) or 1.0  # what normalize_y divides by
        noise_low = min(max(b.noise_var[0], (MIN_NOISE_DB / scale) ** 2), b.noise_var[1])
        noise_start = min(max(self.hyper.noise_var, noise_low), b.noise_var[1])
        kernel = ConstantKernel(self.hyper.signal_var, b.signal_var) * RBF(
            self.hyper.lengthscale, b.lengthscale
        ) + WhiteKernel(noise_start, (noise_low, b.noise_var[1]))
        model = GaussianProcessRegressor(
            kernel=kernel,
            normalize_y=True,
            random_state=int(self.rng.integers(2**31)),
        )
        model.fit(np.concatenate(self._x), spl)
        self._model = model
        params = model.kernel_.get_params()
        self.hyper = Hyperparameters(
            lengthscale=float(params["k1__k2__length_scale"]),
            signal_var=float(params["k1__k1__constant_value"]),
            noise_var=float(params["k2__noise_level"]),
        )
        self.fits += 1
        return True

    @property
    def model(self) -> GaussianProcessRegressor:
        if self._model is None:
            self.update()
        if self._model is None:
            raise ValueError("the belief holds fewer than two samples")
        return self._model

    def mean(self, points: FloatArray) -> FloatArray:
        return np.asarray(self.model.predict(points), dtype=np.float64)

    def mean_and_std(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean and the field's (noise-free) standard deviation, like ``FieldBelief``."""
        mean, std = self.model.predict(points, return_std=True)
        noise = self.hyper.noise_var * self._scale() ** 2
        return np.asarray(mean, dtype=np.float64), np.sqrt(
            np.maximum(np.asarray(std) ** 2 - noise, 0.0)
        )

    def fixed_mean(self) -> FloatArray:
        return self.mean(self.fixed_points)

    def _scale(self) -> float:
        return float(np.atleast_1d(self.model._y_train_std)[0])

    @property
    def prior_std_db(self) -> float:
        return self._scale() * math.sqrt(self.hyper.signal_var)
