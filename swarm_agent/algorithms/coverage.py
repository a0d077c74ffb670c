"""Where the source cannot be: everywhere a robot has already been.

The mission ends as soon as any robot comes within the success radius of the source, so
while it runs the source is not within that radius of any position a robot has sampled
at. Taking the belief's argmax only over the rest of the arena is what lets a planner
leave a local optimum (a reflection, a noise bump): once robots have been there, the
argmax moves on. The map is a boolean grid, stamped disc by disc as samples arrive.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from swarm_agent.config import Arena

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def inside_arena(points: FloatArray, arena: Arena, margin: float) -> BoolArray:
    """Which of ``points`` (n, 2) lie in the arena minus ``margin``. A nanometre of slack
    keeps grid coordinates (which carry rounding) alike at both borders."""
    x, y, tol = points[:, 0], points[:, 1], 1e-9
    inside = (x >= arena.x_min + margin - tol) & (x <= arena.x_max - margin + tol)
    return inside & (y >= arena.y_min + margin - tol) & (y <= arena.y_max - margin + tol)


class CoverageGrid:
    """A square grid over the arena; a grid point is ``visited`` once a sample lies within
    ``radius`` of it."""

    def __init__(self, arena: Arena, step: float, radius: float) -> None:
        if step <= 0 or radius < 0:
            raise ValueError("step must be positive and radius non-negative")
        self.arena = arena
        self.step = step
        self.radius = radius
        self.xs = np.linspace(
            arena.x_min, arena.x_max, round((arena.x_max - arena.x_min) / step) + 1
        )
        self.ys = np.linspace(
            arena.y_min, arena.y_max, round((arena.y_max - arena.y_min) / step) + 1
        )
        gx, gy = np.meshgrid(self.xs, self.ys, indexing="ij")
        self.points = np.column_stack([gx.ravel(), gy.ravel()])
        self.visited = np.zeros((len(self.xs), len(self.ys)), dtype=bool)
        reach = math.ceil(radius / step) + 1
        offsets = np.arange(-reach, reach + 1)
        self._di, self._dj = (a.ravel() for a in np.meshgrid(offsets, offsets, indexing="ij"))

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.xs), len(self.ys)

    def stamp(self, x: FloatArray, y: FloatArray) -> None:
        """Mark every grid point within ``radius`` of a sample."""
        if len(x) == 0 or self.radius == 0:
            return
        ci = np.rint((x - self.arena.x_min) / self.step).astype(np.int64)
        cj = np.rint((y - self.arena.y_min) / self.step).astype(np.int64)
        i = ci[:, None] + self._di[None, :]
        j = cj[:, None] + self._dj[None, :]
        inside = (i >= 0) & (i < len(self.xs)) & (j >= 0) & (j < len(self.ys))
        i, j = np.where(inside, i, 0), np.where(inside, j, 0)
        near = (self.xs[i] - x[:, None]) ** 2 + (self.ys[j] - y[:, None]) ** 2 <= self.radius**2
        hit = inside & near
        self.visited[i[hit], j[hit]] = True

    def open_mask(self, margin: float) -> BoolArray:
        """Flat mask of the grid points not visited and inside the arena minus ``margin``."""
        return inside_arena(self.points, self.arena, margin) & ~self.visited.ravel()
