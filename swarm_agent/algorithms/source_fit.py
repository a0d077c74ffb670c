"""Where one point source would have to be to explain the levels the swarm heard.

A GP belief does not extrapolate: beyond the data its mean falls back to the prior, so
its argmax sits at the loudest place heard so far, and a swarm that follows it creeps
up to the source one short leg at a time (lab-like C3: median 1.56 x the ideal over
seeds 0-9). A point source in free field falls off as ``20 log10(r)``: the levels heard
at a handful of places fix where it is, and a fit of that law sends the robots there in
long legs. Where the law does not hold (a reflection, a second source, a room's
measured field) the fit leaves residuals of several dB, and the caller keeps the GP's
argmax.

Pure numpy, no I/O: ``fit_point_source`` tries every candidate position at once.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarm_agent.algorithms.base import FloatArray
from swarm_agent.gp.cells import CellStore

NEAR_FIELD_M = 0.05
"""Distances below this count as this: the law has no meaning at the source itself, and
an e-puck2 is 7 cm across."""


class PointSourceFit(NamedTuple):
    """The best candidate position for a point source, its level at 1 m and how well the
    law fits there (the weighted RMS residual, dB)."""

    position: tuple[float, float]
    level_1m_db: float
    rms_db: float


class HeardLevels(NamedTuple):
    """Mean levels heard per place: positions (n, 2), sample counts (n,), levels (n,) in dB."""

    positions: FloatArray
    counts: FloatArray
    levels: FloatArray

    @classmethod
    def of(cls, cells: CellStore) -> HeardLevels:
        """Each cell's sample centroid, sample count and mean level."""
        return cls(cells.centroids, cells.count, cells.sums / cells.count)


def fit_point_source(heard: HeardLevels, candidates: FloatArray) -> PointSourceFit | None:
    """The candidate (shape (m, 2)) where ``L = L1 - 20 log10(r)`` fits ``heard`` best,
    weighting each place by its sample count; None without places or candidates.

    For a fixed position the best ``L1`` is a weighted mean, so only the position is
    searched: one (m, n) array, about 2 ms for a 21 x 21 grid and 200 places.
    """
    positions, counts, levels = heard
    if len(levels) == 0 or len(candidates) == 0:
        return None
    # 10 log10(d^2) is 20 log10(d) without the square root; every step works in place:
    # this runs at every decision (400 places: 11 ms with temporaries, 4.4 ms in place).
    at_1m = (positions[None, :, 0] - candidates[:, 0, None]) ** 2
    at_1m += (positions[None, :, 1] - candidates[:, 1, None]) ** 2
    np.maximum(at_1m, NEAR_FIELD_M**2, out=at_1m)
    np.log10(at_1m, out=at_1m)
    at_1m *= 10.0
    at_1m += levels[None, :]  # what each place says the level at 1 m is
    weights = counts / float(np.sum(counts))
    level_1m = at_1m @ weights
    mean_square = np.maximum((at_1m * at_1m) @ weights - level_1m * level_1m, 0.0)
    best = int(np.argmin(mean_square))
    x, y = candidates[best]
    return PointSourceFit(
        (float(x), float(y)), float(level_1m[best]), float(np.sqrt(mean_square[best]))
    )
