"""Fitting the hyperparameters: maximum a posteriori on a bounded set of pooled points.

The exact marginal likelihood costs O(p^3) in the number of points, so it is evaluated on
cells pooled to a few centimetres and at most ``max_points`` of them: a few milliseconds
per evaluation however long the mission. Each pooled point is a cell mean whose noise
shrinks with its count; the scatter inside the cells enters too, which is what pins the
noise level down. Weak log-normal priors keep a handful of early samples from pushing the
length scale to a bound (the failure DESIGN section 7 describes: a flat belief).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotri
from scipy.optimize import minimize

from swarm_agent.gp.kernel import HyperBounds, Hyperparameters, squared_distances
from swarm_agent.gp.linalg import cholesky_lower, cholesky_solve

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Prior:
    """Log-normal priors: the centre (natural units) and the spread (in log units)."""

    lengthscale: tuple[float, float] = (0.6, 0.75)
    signal_var: tuple[float, float] = (1.0, 1.5)
    noise_var: tuple[float, float] = (0.05, 2.0)

    def centres(self) -> FloatArray:
        return np.log([self.lengthscale[0], self.signal_var[0], self.noise_var[0]])

    def spreads(self) -> FloatArray:
        return np.array([self.lengthscale[1], self.signal_var[1], self.noise_var[1]])


@dataclass(frozen=True)
class PooledData:
    """Pooled points in normalised units: centroids (p, 2), counts, means, and the summed
    squared deviations from the mean inside each point."""

    points: FloatArray
    counts: FloatArray
    means: FloatArray
    scatter: FloatArray


def negative_log_posterior(
    theta: FloatArray, data: PooledData, prior: Prior, d2: FloatArray | None = None
) -> tuple[float, FloatArray]:
    """-log p(theta | data) up to a constant, and its gradient in log parameters.

    ``d2`` (the pairwise squared distances of ``data.points``) may be passed in: it does
    not change between the evaluations of one fit.

    The gradient uses ``tr(K^-1 dK)`` and ``alpha^T dK alpha`` without forming
    ``K^-1 - alpha alpha^T``: the signal-variance term needs only the diagonal of
    ``K^-1`` (``tr(K^-1 K_signal) = p - tr(K^-1 D)``, ``D`` the diagonal noise), and the
    length-scale term one product with the lower triangle. Four p x p temporaries instead
    of a dozen: at 300 points an evaluation is several times faster.
    """
    lengthscale, signal_var, noise_var = np.exp(theta)
    if d2 is None:
        d2 = squared_distances(data.points, data.points)
    p = len(data.means)
    r = d2 * (-0.5 / lengthscale**2)
    np.exp(r, out=r)  # the unit-variance kernel
    k = r * signal_var
    diagonal = noise_var / data.counts + 1e-8
    k.flat[:: p + 1] += diagonal
    factor = cholesky_lower(k, overwrite=True, clean=False)
    alpha = cholesky_solve(factor, data.means)
    log_det = 2.0 * float(np.sum(np.log(np.diag(factor))))
    k_inv, info = dpotri(factor, lower=1, overwrite_c=1)
    if info != 0:
        raise np.linalg.LinAlgError("kernel matrix inverse failed")
    inv_diag = np.diag(k_inv).copy()
    # sum_ij K^-1_ij r_ij d2_ij over the whole matrix: twice the strict lower triangle
    # (d2 is zero on the diagonal); dpotri leaves the upper triangle undefined.
    r *= d2
    trace_length = 2.0 * float(np.einsum("ij,ij->", np.tril(k_inv, -1), r))
    quad_length = float(alpha @ (r @ alpha))
    within_dof = float(np.sum(data.counts - 1.0))
    within = float(np.sum(data.scatter))
    fit = float(data.means @ alpha)
    value = 0.5 * fit + 0.5 * log_det
    value += 0.5 * within_dof * math.log(noise_var) + 0.5 * within / noise_var
    trace_signal = p - float(inv_diag @ diagonal)
    quad_signal = fit - float((alpha * alpha) @ diagonal)
    noise_diag = noise_var / data.counts
    grad = np.array(
        [
            0.5 * signal_var / lengthscale**2 * (trace_length - quad_length),
            0.5 * (trace_signal - quad_signal),
            0.5 * float((inv_diag - alpha * alpha) @ noise_diag)
            + 0.5 * within_dof
            - 0.5 * within / noise_var,
        ]
    )
    z = (theta - prior.centres()) / prior.spreads()
    value += 0.5 * float(z @ z)
    grad += z / prior.spreads()
    return value, grad


FIT_FTOL = 1e-6
"""L-BFGS-B stops when the objective changes by less than this, relative. Its default
(2e-9) keeps a warm-started fit creeping for a dozen more evaluations towards changes of
the length scale far below a percent, and each evaluation is a Cholesky factorisation in
the decision that triggers the refit."""


def fit_hyperparameters(
    data: PooledData,
    start: Hyperparameters,
    bounds: HyperBounds,
    prior: Prior | None = None,
    *,
    extra_starts: tuple[Hyperparameters, ...] = (),
    max_iterations: int = 40,
) -> Hyperparameters:
    """The MAP hyperparameters, warm-started at ``start`` (and ``extra_starts``)."""
    prior = prior or Prior()
    if len(data.means) < 2:
        return bounds.clip(start)
    d2 = squared_distances(data.points, data.points)
    best: tuple[float, FloatArray] | None = None
    for candidate in (start, *extra_starts):
        x0 = bounds.clip(candidate).as_log()
        try:
            result = minimize(
                negative_log_posterior,
                x0,
                args=(data, prior, d2),
                jac=True,
                method="L-BFGS-B",
                bounds=bounds.log_bounds(),
                options={"maxiter": max_iterations, "ftol": FIT_FTOL},
            )
        except (np.linalg.LinAlgError, ValueError):
            continue
        if np.all(np.isfinite(result.x)) and (best is None or result.fun < best[0]):
            best = (float(result.fun), result.x)
    if best is None:
        return bounds.clip(start)
    return bounds.clip(Hyperparameters.from_log(best[1]))
