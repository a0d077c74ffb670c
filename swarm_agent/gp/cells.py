"""Samples pooled into small square cells: the belief's bounded memory.

A robot samples every 1.2 cm at 10 Hz and the swarm passes the same places again and
again, so after a long mission most samples fall where others already are. A cell keeps
the count, the sum of positions and the sums of values and squared values of its samples;
that is all a GP with a length scale far above the cell size needs from them (the cell
mean at the samples' centroid, its noise shrinking with the count, and the scatter inside
for the noise level). Memory is bounded by the arena's area, not by the mission's length.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from swarm_agent.config import Arena

FloatArray = NDArray[np.float64]


class CellStore:
    """Per-cell sufficient statistics of (x, y, value) samples on a square grid.

    Positions outside the arena are pooled into the nearest border cell (a pose can be a
    centimetre outside after a bump). Arrays grow by doubling; ``count`` etc. are views of
    the filled part.
    """

    def __init__(self, arena: Arena, cell_m: float) -> None:
        if cell_m <= 0:
            raise ValueError("cell size must be positive")
        self.arena = arena
        self.cell_m = cell_m
        self.nx = max(1, math.ceil((arena.x_max - arena.x_min) / cell_m))
        self.ny = max(1, math.ceil((arena.y_max - arena.y_min) / cell_m))
        self._index = np.full(self.nx * self.ny, -1, dtype=np.int64)
        self._size = 0
        capacity = 256
        self._count = np.zeros(capacity)
        self._sum_xy = np.zeros((capacity, 2))
        self._sum = np.zeros(capacity)
        self._sum_sq = np.zeros(capacity)
        self.samples = 0
        self.total = 0.0
        self.total_sq = 0.0

    def __len__(self) -> int:
        return self._size

    def add(self, x: FloatArray, y: FloatArray, value: FloatArray) -> None:
        """Pool samples; non-finite ones must have been dropped by the caller."""
        if len(x) == 0:
            return
        flat = self._cell_of(x, y)
        slots = self._index[flat]
        new = np.unique(flat[slots < 0])
        if len(new):
            self._grow(self._size + len(new))
            self._index[new] = np.arange(self._size, self._size + len(new))
            self._size += len(new)
            slots = self._index[flat]
        np.add.at(self._count, slots, 1.0)
        np.add.at(self._sum_xy, slots, np.column_stack([x, y]))
        np.add.at(self._sum, slots, value)
        np.add.at(self._sum_sq, slots, value * value)
        self.samples += len(x)
        self.total += float(np.sum(value))
        self.total_sq += float(np.sum(value * value))

    def _cell_of(self, x: FloatArray, y: FloatArray) -> np.ndarray:
        """The flat grid cell of each point; points outside go to the nearest border cell."""
        ix = np.clip(((x - self.arena.x_min) / self.cell_m).astype(np.int64), 0, self.nx - 1)
        iy = np.clip(((y - self.arena.y_min) / self.cell_m).astype(np.int64), 0, self.ny - 1)
        return ix * self.ny + iy

    def _grow(self, needed: int) -> None:
        capacity = len(self._count)
        if needed <= capacity:
            return
        while capacity < needed:
            capacity *= 2
        extra = capacity - len(self._count)
        self._count = np.concatenate([self._count, np.zeros(extra)])
        self._sum_xy = np.concatenate([self._sum_xy, np.zeros((extra, 2))])
        self._sum = np.concatenate([self._sum, np.zeros(extra)])
        self._sum_sq = np.concatenate([self._sum_sq, np.zeros(extra)])

    @property
    def count(self) -> FloatArray:
        return self._count[: self._size]

    @property
    def centroids(self) -> FloatArray:
        """Mean position of each cell's samples, shape (cells, 2)."""
        return self._sum_xy[: self._size] / self._count[: self._size, None]

    @property
    def sums(self) -> FloatArray:
        return self._sum[: self._size]

    @property
    def sums_sq(self) -> FloatArray:
        return self._sum_sq[: self._size]

    def coarsened(self, factor: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The cells pooled ``factor`` x ``factor`` at a time: centroids, counts, sums, sums of
        squares. Used to fit hyperparameters on a few hundred points instead of thousands."""
        if self._size == 0:
            return np.empty((0, 2)), np.empty(0), np.empty(0), np.empty(0)
        occupied = np.flatnonzero(self._index >= 0)
        slots = self._index[occupied]
        coarse_key = (occupied // self.ny // factor) * (self.ny // factor + 1) + (
            occupied % self.ny
        ) // factor
        keys, inverse = np.unique(coarse_key, return_inverse=True)
        count = np.zeros(len(keys))
        sum_xy = np.zeros((len(keys), 2))
        total = np.zeros(len(keys))
        total_sq = np.zeros(len(keys))
        np.add.at(count, inverse, self._count[slots])
        np.add.at(sum_xy, inverse, self._sum_xy[slots])
        np.add.at(total, inverse, self._sum[slots])
        np.add.at(total_sq, inverse, self._sum_sq[slots])
        return sum_xy / count[:, None], count, total, total_sq

    def means_at(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """The mean value of the cell each point falls in; NaN where a cell is empty."""
        slots = self._index[self._cell_of(x, y)]
        out = np.full(len(slots), np.nan)
        held = slots >= 0
        out[held] = self._sum[slots[held]] / self._count[slots[held]]
        return out
