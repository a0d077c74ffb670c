"""Signal maps from scattered samples: the CSV format, pooling and RBF interpolation.

Pure (no plotting, no network): ``swarm-map`` draws what this computes, and the
simulator's ``measured`` source (``sim.source.SoundField``) reads its field from it.

The CSV has a header line ``x,y,spl`` and one sample per line: position in metres, level
in dB, as ``swarm-mission scan`` writes it. The interpolation follows the paper (section
VI): ``scipy.interpolate.RBFInterpolator`` with a linear kernel. Samples are first pooled
into small square cells (mean position and mean level per cell), which averages out
repeated samples of one spot (a robot standing still samples the same position many
times, and equal positions would make the RBF system singular) and keeps the system
small; beyond ``GLOBAL_LIMIT`` cells each query uses only its ``NEIGHBOURS`` nearest.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarm_agent.errors import SwarmSearchError

FloatArray = NDArray[np.float64]

HEADER = ("x", "y", "spl")
POOL_CELL_M = 0.02
"""Default pooling cell (m): finer than the e-puck2's 7 cm body, coarser than its jitter."""
GLOBAL_LIMIT = 1500
"""Up to this many pooled points one global RBF system is solved; beyond, local ones."""
NEIGHBOURS = 64
"""Nearest points per query when the system is local."""
MIN_POINTS = 3
CHUNK = 2000


class MapDataError(SwarmSearchError):
    """A samples file cannot be used; the message is one line naming the file and line."""


@dataclass(frozen=True, eq=False)
class FieldSamples:
    """Scattered samples of a field: positions (m) and levels (dB), equal lengths."""

    x: FloatArray
    y: FloatArray
    spl: FloatArray

    def __post_init__(self) -> None:
        for name in ("x", "y", "spl"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        if not self.x.shape == self.y.shape == self.spl.shape or self.x.ndim != 1:
            raise ValueError("x, y and spl must be 1-D arrays of one length")

    def __len__(self) -> int:
        return len(self.x)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the sample positions."""
        return (
            float(self.x.min()),
            float(self.x.max()),
            float(self.y.min()),
            float(self.y.max()),
        )


def load_samples(path: str | Path) -> FieldSamples:
    """Read an ``x,y,spl`` CSV. Every problem is a ``MapDataError`` naming the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise MapDataError(f"{path}: cannot read: {error.strerror}") from None
    except UnicodeDecodeError:
        raise MapDataError(f"{path}: not a text file") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise MapDataError(f"{path}: empty file; expected a header line 'x,y,spl'")
    header = tuple(cell.strip().lower() for cell in rows[0])
    if header != HEADER:
        raise MapDataError(f"{path}:1: header is {','.join(rows[0])!r}; expected 'x,y,spl'")
    values: list[tuple[float, float, float]] = []
    for number, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != 3:
            raise MapDataError(f"{path}:{number}: expected 3 columns (x,y,spl), got {len(row)}")
        try:
            x, y, spl = (float(cell) for cell in row)
        except ValueError:
            raise MapDataError(f"{path}:{number}: not a number in {','.join(row)!r}") from None
        if not all(math.isfinite(v) for v in (x, y, spl)):
            raise MapDataError(f"{path}:{number}: non-finite value in {','.join(row)!r}")
        values.append((x, y, spl))
    if len(values) < MIN_POINTS:
        raise MapDataError(f"{path}: {len(values)} samples; a map needs at least {MIN_POINTS}")
    data = np.asarray(values, dtype=np.float64)
    return FieldSamples(x=data[:, 0], y=data[:, 1], spl=data[:, 2])


def write_samples(path: str | Path, samples: FieldSamples) -> Path:
    """Write ``samples`` as an ``x,y,spl`` CSV (mm and 0.01 dB resolution)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [",".join(HEADER)]
    lines += [
        f"{x:.4f},{y:.4f},{spl:.2f}"
        for x, y, spl in zip(samples.x, samples.y, samples.spl, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def pool(samples: FieldSamples, cell_m: float = POOL_CELL_M) -> FieldSamples:
    """One point per occupied ``cell_m`` square: the mean position and mean level in it."""
    if cell_m <= 0:
        raise ValueError("cell_m must be positive")
    ix = np.floor(samples.x / cell_m).astype(np.int64)
    iy = np.floor(samples.y / cell_m).astype(np.int64)
    _, inverse, counts = np.unique(
        np.stack([ix, iy], axis=1), axis=0, return_inverse=True, return_counts=True
    )
    inverse = inverse.ravel()

    def mean(values: FloatArray) -> FloatArray:
        return np.bincount(inverse, weights=values) / counts

    return FieldSamples(x=mean(samples.x), y=mean(samples.y), spl=mean(samples.spl))


class FieldInterpolator:
    """The field between samples: RBF (linear kernel) through the pooled samples.

    Outside the samples' bounding box a query is moved onto the box, and every value is
    clamped to the range of the pooled levels, so extrapolation never invents a level
    louder or quieter than what was measured.
    """

    def __init__(
        self,
        samples: FieldSamples,
        *,
        cell_m: float = POOL_CELL_M,
        smoothing: float = 0.0,
        neighbours: int | None = None,
    ) -> None:
        pooled = pool(samples, cell_m) if cell_m > 0 else samples
        if len(pooled) < MIN_POINTS:
            raise ValueError(f"{len(pooled)} distinct positions; a map needs {MIN_POINTS}")
        points = np.stack([pooled.x, pooled.y], axis=1)
        if neighbours is None and len(pooled) > GLOBAL_LIMIT:
            neighbours = NEIGHBOURS
        if neighbours is not None:
            neighbours = min(neighbours, len(pooled))
        self.pooled = pooled
        self.bounds = pooled.bounds
        self.low = float(pooled.spl.min())
        self.high = float(pooled.spl.max())
        # scipy.interpolate costs half a second to import: only those who draw a map pay it.
        from scipy.interpolate import RBFInterpolator  # noqa: PLC0415

        self._rbf = RBFInterpolator(
            points, pooled.spl, kernel="linear", degree=1, smoothing=smoothing, neighbors=neighbours
        )

    def __call__(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Levels (dB) at the points ``(x, y)``, arrays of any one shape."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        x0, x1, y0, y1 = self.bounds
        query = np.stack([np.clip(x, x0, x1).ravel(), np.clip(y, y0, y1).ravel()], axis=1)
        # In chunks: one evaluation holds a (queries x points) matrix.
        values = np.concatenate(
            [self._rbf(query[i : i + CHUNK]) for i in range(0, len(query), CHUNK)] or [np.empty(0)]
        )
        return np.clip(values, self.low, self.high).reshape(x.shape)


def interpolate(
    samples: FieldSamples,
    grid_x: FloatArray,
    grid_y: FloatArray,
    *,
    cell_m: float = POOL_CELL_M,
) -> FloatArray:
    """The field on the grid ``grid_x`` x ``grid_y`` (1-D axes): shape (ny, nx)."""
    gx, gy = np.meshgrid(np.asarray(grid_x, dtype=np.float64), np.asarray(grid_y, dtype=np.float64))
    return FieldInterpolator(samples, cell_m=cell_m)(gx, gy)


def grid_axes(
    x_min: float, x_max: float, y_min: float, y_max: float, resolution: float
) -> tuple[FloatArray, FloatArray]:
    """Grid axes from the low to the high edge, at most ``resolution`` apart, edges included."""
    if resolution <= 0:
        raise ValueError("resolution must be positive")
    nx = max(2, math.ceil((x_max - x_min) / resolution - 1e-9) + 1)
    ny = max(2, math.ceil((y_max - y_min) / resolution - 1e-9) + 1)
    return np.linspace(x_min, x_max, nx), np.linspace(y_min, y_max, ny)


class GriddedField:
    """A field sampled once on a regular grid, read back by bilinear interpolation.

    This is how the simulator uses a measured map: the RBF is evaluated once on a fine
    grid when the world is built, and each microphone reading costs four lookups in plain
    Python (the simulator reads 4 microphones per robot per tick). Queries outside the
    grid take the value at the nearest edge.
    """

    def __init__(self, x_axis: FloatArray, y_axis: FloatArray, values: FloatArray) -> None:
        self.x0, self.y0 = float(x_axis[0]), float(y_axis[0])
        self.nx, self.ny = len(x_axis), len(y_axis)
        if self.nx < 2 or self.ny < 2 or values.shape != (self.ny, self.nx):
            raise ValueError("values must have shape (len(y_axis), len(x_axis)), both >= 2")
        self.dx = (float(x_axis[-1]) - self.x0) / (self.nx - 1)
        self.dy = (float(y_axis[-1]) - self.y0) / (self.ny - 1)
        self._rows: list[list[float]] = [[float(v) for v in row] for row in values]
        self._values = np.asarray(values, dtype=np.float64)

    @classmethod
    def from_samples(
        cls,
        samples: FieldSamples,
        bounds: tuple[float, float, float, float],
        resolution: float = 0.01,
        *,
        cell_m: float = POOL_CELL_M,
    ) -> GriddedField:
        """The RBF of ``samples`` on a ``resolution`` grid over ``bounds`` (x0, x1, y0, y1)."""
        gx, gy = grid_axes(*bounds, resolution)
        return cls(gx, gy, interpolate(samples, gx, gy, cell_m=cell_m))

    def at(self, x: float, y: float) -> float:
        """The level at one point (plain floats)."""
        fx = min(max((x - self.x0) / self.dx, 0.0), self.nx - 1.0)
        fy = min(max((y - self.y0) / self.dy, 0.0), self.ny - 1.0)
        ix = min(int(fx), self.nx - 2)
        iy = min(int(fy), self.ny - 2)
        tx, ty = fx - ix, fy - iy
        row0, row1 = self._rows[iy], self._rows[iy + 1]
        low = row0[ix] + (row0[ix + 1] - row0[ix]) * tx
        high = row1[ix] + (row1[ix + 1] - row1[ix]) * tx
        return low + (high - low) * ty

    def values(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """``at`` for arrays of points (any one shape)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        fx = np.clip((x - self.x0) / self.dx, 0.0, self.nx - 1.0)
        fy = np.clip((y - self.y0) / self.dy, 0.0, self.ny - 1.0)
        ix = np.minimum(fx.astype(np.int64), self.nx - 2)
        iy = np.minimum(fy.astype(np.int64), self.ny - 2)
        tx, ty = fx - ix, fy - iy
        v = self._values
        low = v[iy, ix] + (v[iy, ix + 1] - v[iy, ix]) * tx
        high = v[iy + 1, ix] + (v[iy + 1, ix + 1] - v[iy + 1, ix]) * tx
        return np.asarray(low + (high - low) * ty, dtype=np.float64)
