"""The pieces of the Bayes-Swarm acquisition (DESIGN section 7), as pure array functions.

score(x) = (alpha * Omega(x) + (1 - alpha) * beta * Sigma(x)) * Gamma(x), maximised over
the points a robot can reach before its next decision, |x - x_t| <= V*T.

- ``omega``: closeness to the expected source location (the belief's argmax), scaled to
  [0, 1] over the reachable disc.
- ``path_sigma``: the posterior standard deviation integrated along the straight path from
  x_t to x, sampled at points that start at x_t (the public implementation forgot that
  offset and integrated along a path through the origin).
- ``local_penalty`` (Gonzalez et al. 2016) and ``bsp_penalty`` (the paper's BS-P term):
  Gamma, which keeps robots from planning where peers already plan to go, as logs, and
  ``log_score`` puts the terms together.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.special import log_ndtr

FloatArray = NDArray[np.float64]
StdFunction = Callable[[FloatArray], FloatArray]


def polar_candidates(
    origin: tuple[float, float], reach: float, rays: int, rings: int, offset: float
) -> FloatArray:
    """Points on ``rays`` rays (starting at angle ``offset``) at ``rings`` equal steps up to
    ``reach``; shape (rays, rings, 2), ordered outwards along each ray."""
    angles = offset + 2.0 * math.pi * np.arange(rays) / rays
    radii = reach * np.arange(1, rings + 1) / rings
    x = origin[0] + np.cos(angles)[:, None] * radii[None, :]
    y = origin[1] + np.sin(angles)[:, None] * radii[None, :]
    return np.stack([x, y], axis=-1)


def ray_sigma(std_along_rays: FloatArray, step: float) -> FloatArray:
    """Sigma for every ray point at once: the path integral is the running sum along the
    ray (each point stands for the ``step`` before it). Shape (rays, rings) in, same out."""
    return np.cumsum(std_along_rays, axis=1) * step


def path_sigma(
    origin: tuple[float, float], targets: FloatArray, std: StdFunction, points: int
) -> FloatArray:
    """Sigma for arbitrary ``targets`` (n, 2): ``points`` samples at (i / points) of the
    way from ``origin``, i = 1..points, each weighted by the step length."""
    if len(targets) == 0:
        return np.empty(0)
    start = np.asarray(origin, dtype=np.float64)
    fractions = np.arange(1, points + 1) / points
    along = start + (targets - start)[:, None, :] * fractions[None, :, None]
    values = std(along.reshape(-1, 2)).reshape(len(targets), points)
    lengths = np.linalg.norm(targets - start, axis=1)
    return values.sum(axis=1) * lengths / points


def omega(
    points: FloatArray, expected: tuple[float, float], origin: tuple[float, float], reach: float
) -> FloatArray:
    """Closeness to the expected source location x*, scaled to [0, 1] over the reachable
    disc: 1 at the nearest reachable distance to x*, 0 at the farthest. Scaling to the disc,
    not to the arena, keeps the pull as strong when x* is far as when it is near."""
    target = np.asarray(expected, dtype=np.float64)
    start = math.dist(origin, expected)
    nearest, farthest = max(start - reach, 0.0), start + reach
    return (farthest - np.linalg.norm(points - target, axis=-1)) / (farthest - nearest)


def local_penalty(
    points: FloatArray,
    peers: FloatArray,
    *,
    peer_mean: FloatArray,
    peer_std: FloatArray,
    lipschitz: float,
    best: float,
) -> FloatArray:
    """The log of Gonzalez et al.'s local penalisation, summed over the peers' planned
    points x_j: ``phi_j(x) = erfc(-z) / 2``, ``z = (L |x - x_j| - M + mu(x_j)) /
    sqrt(2 sigma(x_j)^2)``, with M the best value and L a Lipschitz constant of the field.
    At x_j the factor is below one half and it rises to one at the radius where the field
    could not still hold the maximum. (M enters with a minus sign; the public
    implementation had it flipped.) In logs because a confident belief puts z far below
    zero everywhere near a peer, where the factor itself underflows to 0 and every
    candidate would score the same."""
    if len(peers) == 0:
        return np.zeros(points.shape[:-1])
    distance = np.linalg.norm(points[..., None, :] - peers, axis=-1)
    scale = np.sqrt(2.0) * np.maximum(peer_std, 1e-6)
    z = (lipschitz * distance - best + peer_mean) / scale
    return np.sum(log_ndtr(np.sqrt(2.0) * z), axis=-1)  # erfc(-z) / 2 = Phi(sqrt(2) z)


def bsp_penalty(points: FloatArray, peers: FloatArray, diagonal: float) -> FloatArray:
    """The log of the paper's BS-P term, summed over the peers' planned points x_p:
    ``gamma = 1 + |x - x_p| / (1 + |x_U - x_L|)``, with |x_U - x_L| the arena diagonal."""
    if len(peers) == 0:
        return np.zeros(points.shape[:-1])
    distance = np.linalg.norm(points[..., None, :] - peers, axis=-1)
    return np.sum(np.log1p(distance / (1.0 + diagonal)), axis=-1)


def log_score(
    alpha: float,
    beta: float,
    omega_values: FloatArray,
    sigma_values: FloatArray,
    log_gamma: FloatArray,
) -> FloatArray:
    """``log((alpha * Omega + (1 - alpha) * beta * Sigma) * Gamma)``; -inf where the
    weighted sum is zero. Compared in logs so that tiny penalties still rank."""
    weighted = alpha * omega_values + (1.0 - alpha) * beta * sigma_values
    with np.errstate(divide="ignore"):
        return np.log(np.maximum(weighted, 0.0)) + log_gamma


def as_points(values: Sequence[tuple[float, float]]) -> FloatArray:
    """A (n, 2) float array, also for n = 0."""
    return np.asarray(values, dtype=np.float64).reshape(-1, 2)
