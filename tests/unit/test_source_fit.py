"""The point-source fit BS-R takes its expected source from when one source explains the data."""

from __future__ import annotations

import numpy as np
from helpers import algorithm_context

from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import Samples
from swarm_agent.algorithms.bs_robust import BayesSwarmRobust
from swarm_agent.algorithms.source_fit import HeardLevels, fit_point_source
from swarm_agent.config import Arena
from swarm_agent.gp.cells import CellStore

SOURCE = (0.85, 0.85)
REFLECTION = (0.3, -0.6)


def _level(x: np.ndarray, y: np.ndarray, at: tuple[float, float], level_1m: float) -> np.ndarray:
    return level_1m - 20.0 * np.log10(np.hypot(x - at[0], y - at[1]))


def _places() -> tuple[np.ndarray, np.ndarray]:
    """Where robots listened: a cluster at the start and the ends of five legs, one of
    them beside the reflection, all at least 0.7 m from the source."""
    x = np.array([-0.07, 0.07, -0.07, 0.07, 0.8, 0.35, -0.6, 0.9, -0.2])
    y = np.array([-0.07, -0.07, 0.07, 0.07, -0.5, -0.5, -0.4, 0.0, 0.4])
    return x, y


def _grid(step: float = 0.05) -> np.ndarray:
    axis = np.arange(-1.0, 1.0 + 1e-9, step)
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel()])


def test_the_fit_places_a_point_source_beyond_the_data() -> None:
    x, y = _places()
    heard = HeardLevels(np.column_stack([x, y]), np.full(len(x), 20.0), _level(x, y, SOURCE, 45))
    fit = fit_point_source(heard, _grid())
    assert fit is not None
    assert np.hypot(fit.position[0] - SOURCE[0], fit.position[1] - SOURCE[1]) < 1e-6
    assert abs(fit.level_1m_db - 45.0) < 1e-6
    assert fit.rms_db < 1e-6


def test_a_reflection_leaves_residuals_the_planner_does_not_trust() -> None:
    x, y = _places()
    direct = _level(x, y, SOURCE, 45.0)
    image = _level(x, y, REFLECTION, 39.0)
    both = 10.0 * np.log10(10.0 ** (direct / 10.0) + 10.0 ** (image / 10.0))
    fit = fit_point_source(HeardLevels(np.column_stack([x, y]), np.ones(len(x)), both), _grid())
    assert fit is not None
    assert fit.rms_db > 1.0  # BS-R's default fit_rms_db: it keeps the GP's argmax


def test_nothing_to_fit_gives_none() -> None:
    empty = HeardLevels(np.empty((0, 2)), np.empty(0), np.empty(0))
    assert fit_point_source(empty, _grid()) is None
    x, y = _places()
    heard = HeardLevels(np.column_stack([x, y]), np.ones(len(x)), _level(x, y, SOURCE, 45))
    assert fit_point_source(heard, np.empty((0, 2))) is None


def test_heard_levels_are_each_cells_mean() -> None:
    cells = CellStore(Arena(), 0.1)
    cells.add(np.array([0.01, 0.03, 0.55]), np.array([0.02, 0.04, 0.55]), np.array([40.0, 42, 50]))
    heard = HeardLevels.of(cells)
    order = np.argsort(heard.levels)
    assert np.allclose(heard.levels[order], [41.0, 50.0])
    assert np.allclose(heard.counts[order], [2, 1])
    assert np.allclose(heard.positions[order], [[0.02, 0.03], [0.55, 0.55]])


def _tell_places(
    planner: BayesSwarmRobust, x: np.ndarray, y: np.ndarray, levels: np.ndarray
) -> None:
    """Each place heard at its level for 20 samples, standing still, by the robots in turn."""
    n = 20
    for index, (px, py, level) in enumerate(zip(x, y, levels, strict=True)):
        planner.tell(
            index % 4,
            Samples(
                t=(index + 0.02 * np.arange(n)).astype(np.float64),
                x=np.full(n, px),
                y=np.full(n, py),
                spl=np.full(n, level),
                drive=np.zeros(n),
            ),
        )


def _planner(**params: float) -> BayesSwarmRobust:
    algorithm = registry.create("bs-r", algorithm_context(0, 7), {"min_samples": 0, **params})
    assert isinstance(algorithm, BayesSwarmRobust)
    return algorithm


def _bs_r(**params: float) -> BayesSwarmRobust:
    """A planner that heard the point source alone at the places above."""
    planner = _planner(**params)
    x, y = _places()
    _tell_places(planner, x, y, _level(x, y, SOURCE, 45.0))
    return planner


def _distance_to_source(point: tuple[float, float] | None) -> float:
    assert point is not None
    return float(np.hypot(point[0] - SOURCE[0], point[1] - SOURCE[1]))


def test_bs_r_expects_the_source_where_the_fit_puts_it() -> None:
    planner = _bs_r()
    fitted = planner.ask((0.45, 0.3), 10.0)
    # the candidates are every second grid point, 0.1 m apart: the nearest is 0.07 m off
    assert _distance_to_source(fitted.expected_source) < 0.08
    assert fitted.expected_source == planner._fitted_source()
    off = _bs_r(fit_rms_db=0.0)
    assert off._fitted_source() is None
    assert off.ask((0.45, 0.3), 10.0).expected_source != fitted.expected_source


def test_bs_r_does_not_fit_places_too_close_together() -> None:
    planner = _bs_r(fit_spread_m=3.0)
    assert planner._fitted_source() is None
    assert _bs_r()._fitted_source() is not None


def test_bs_r_fits_the_source_beside_a_decoy_it_has_marked() -> None:
    x, y = _places()
    x, y = np.append(x, [0.3, 0.25, 0.4]), np.append(y, [-0.65, -0.55, -0.6])
    planner = _planner()
    direct = _level(x, y, SOURCE, 45.0)
    image = _level(x, y, REFLECTION, 36.0)  # 9 dB below the source
    _tell_places(planner, x, y, 10.0 * np.log10(10.0 ** (direct / 10.0) + 10.0 ** (image / 10.0)))
    assert planner._fitted_source() is None  # the places beside the reflection hear it
    # marked as _note_decoy marks it
    planner.decoys.append(REFLECTION)
    points = planner.coverage.points
    planner._decoys |= np.hypot(points[:, 0] - REFLECTION[0], points[:, 1] - REFLECTION[1]) <= 0.5
    # the reflection's tail still pulls the fit outwards, to the corner (1, 1)
    assert _distance_to_source(planner._fitted_source()) < 0.25
