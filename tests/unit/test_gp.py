"""The fast GP belief (``swarm_agent.gp``): accuracy against the exact GP, the hyperparameter
fit, the cell store, the refit schedule and the naive baseline."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.linalg
from threadpoolctl import threadpool_limits

from sim.bench.data import DecisionData, generate, paper_mission
from sim.source import point_source_spl
from swarm_agent.config import Arena
from swarm_agent.gp import FieldBelief, HyperBounds, Hyperparameters
from swarm_agent.gp.belief import MIN_NOISE_DB
from swarm_agent.gp.cells import CellStore
from swarm_agent.gp.exact import ExactGP
from swarm_agent.gp.hyper import PooledData, Prior, fit_hyperparameters, negative_log_posterior
from swarm_agent.gp.kernel import se_kernel, squared_distances
from swarm_agent.gp.linalg import cholesky_lower, cholesky_solve, solve_lower
from swarm_agent.gp.naive import RefitEveryDecisionBelief
from swarm_agent.gp.sparse import SparseField

FloatArray = np.ndarray
ARENA = Arena()
SOURCE = (0.85, 0.85)
SOURCE_POINT = np.array([SOURCE])


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread() -> Iterator[None]:
    """Multi-threaded BLAS is slower than one thread on a loaded two-core machine."""
    with threadpool_limits(limits=1):
        yield


def _grid(n: int = 41) -> FloatArray:
    """An n x n grid over the arena, shape (n * n, 2)."""
    g = np.linspace(ARENA.x_min, ARENA.x_max, n)
    gx, gy = np.meshgrid(g, g)
    return np.column_stack([gx.ravel(), gy.ravel()])


def _belief(data_x: FloatArray, data_y: FloatArray, spl: FloatArray) -> FieldBelief:
    """A ``FieldBelief`` holding the samples, fitted once."""
    belief = FieldBelief(ARENA)
    belief.add(data_x, data_y, spl)
    assert belief.update()
    return belief


def _rotate(x: FloatArray, y: FloatArray, quarter_turns: int) -> tuple[FloatArray, FloatArray]:
    """Rotate by quarter_turns * 90 degrees about the arena centre (0, 0)."""
    for _ in range(quarter_turns % 4):
        x, y = -y, x
    return x, y


# -- accuracy against the exact GP -------------------------------------------------------

FIT_N = 2000
EXTRA_N = 400
DATA_SEED = 7  # a robot passes 7 cm from the source: the steepest part of the field is in the data
STD_EVERY = 17  # the exact std costs an n x q solve: every 17th grid point (99 points)


@dataclass(frozen=True)
class Snapshot:
    """The fast and the exact posterior on the same samples, hyperparameters and
    normalisation, on the 41 x 41 grid (std on every ``STD_EVERY``-th grid point)."""

    samples: int
    fast_mean: FloatArray
    fast_std: FloatArray
    fast_source: float
    exact_mean: FloatArray
    exact_std: FloatArray
    exact_source: float
    prior_std_db: float


@dataclass(frozen=True)
class Accuracy:
    fitted: Snapshot
    incremental: Snapshot
    fits_after_fit: int
    fits_after_add: int
    refit_after_add: bool
    incremental_mean: FloatArray
    rebuilt_mean: FloatArray


def _exact_mean(exact: ExactGP, points: FloatArray) -> FloatArray:
    """``exact.mean_and_std(points)[0]`` without the O(n^2 q) std solve (41 x 41 queries)."""
    h = exact.hyper
    k = se_kernel(points, exact.points, h.lengthscale, h.signal_var)
    mean: FloatArray = exact.offset + exact.scale * (k @ exact._alpha)
    return mean


def _snapshot(belief: FieldBelief, data: DecisionData, n: int) -> Snapshot:
    grid = _grid()
    points = np.column_stack([data.x[:n], data.y[:n]])
    field = belief.field
    exact = ExactGP(points, data.spl[:n], belief.hyper, field.offset, field.scale)
    exact_mean = _exact_mean(exact, grid)
    _, exact_std = exact.mean_and_std(grid[::STD_EVERY])
    fast_mean, fast_std = belief.mean_and_std(grid)
    np.testing.assert_allclose(  # the shortcut is ExactGP's own mean
        exact_mean[::STD_EVERY], exact.mean_and_std(grid[::STD_EVERY])[0], atol=1e-9
    )
    return Snapshot(
        samples=belief.samples,
        fast_mean=fast_mean,
        fast_std=fast_std[::STD_EVERY],
        fast_source=float(belief.mean(SOURCE_POINT)[0]),
        exact_mean=exact_mean,
        exact_std=exact_std,
        exact_source=float(exact.mean_and_std(SOURCE_POINT)[0][0]),
        prior_std_db=belief.prior_std_db,
    )


@pytest.fixture(scope="module")
def accuracy() -> Accuracy:
    """Fit on 2000 realistic noisy samples, compare; add 400 more without a refit, compare."""
    data = generate(FIT_N + EXTRA_N, DATA_SEED, paper_mission(), noise="noisy", source_xy=SOURCE)
    belief = _belief(data.x[:FIT_N], data.y[:FIT_N], data.spl[:FIT_N])
    cells_at_fit = (
        belief.cells.centroids.copy(),
        belief.cells.sums.copy(),
        belief.cells.count.copy(),
    )
    fitted = _snapshot(belief, data, FIT_N)
    fits_after_fit = belief.fits
    # in a few batches, as robots tell them, with queries in between (a stale cache would show)
    for start in range(FIT_N, FIT_N + EXTRA_N, 100):
        stop = start + 100
        belief.add(data.x[start:stop], data.y[start:stop], data.spl[start:stop])
        belief.mean(SOURCE_POINT)
    refit_after_add = belief.update()  # 2400 < 1.25 * 2000: no refit
    incremental = _snapshot(belief, data, FIT_N + EXTRA_N)
    field = belief.field
    rebuilt = SparseField(ARENA, belief.hyper, field.offset, field.scale)
    rebuilt.add(*cells_at_fit)
    rebuilt.add(np.column_stack([data.x[FIT_N:], data.y[FIT_N:]]), data.spl[FIT_N:])
    return Accuracy(
        fitted=fitted,
        incremental=incremental,
        fits_after_fit=fits_after_fit,
        fits_after_add=belief.fits,
        refit_after_add=refit_after_add,
        incremental_mean=belief.mean(_grid()),
        rebuilt_mean=rebuilt.mean(_grid()),
    )


SNAPSHOTS = ["fitted", "incremental"]


def _pick(accuracy: Accuracy, which: str) -> Snapshot:
    snapshot: Snapshot = getattr(accuracy, which)
    return snapshot


@pytest.mark.parametrize("which", SNAPSHOTS)
def test_fast_mean_at_the_source_is_within_1_db_of_the_exact_gp(
    accuracy: Accuracy, which: str
) -> None:
    """The must-show: same samples, hyperparameters and normalisation, < 1 dB at the source."""
    s = _pick(accuracy, which)
    assert abs(s.fast_source - s.exact_source) < 1.0


@pytest.mark.parametrize("which", SNAPSHOTS)
def test_fast_mean_is_close_to_the_exact_gp_everywhere(accuracy: Accuracy, which: str) -> None:
    """Not only at the source: a small fraction of a dB on the whole grid (sparse.py's claim)."""
    s = _pick(accuracy, which)
    assert float(np.max(np.abs(s.fast_mean - s.exact_mean))) < 0.3


@pytest.mark.parametrize("which", SNAPSHOTS)
def test_fast_argmax_is_within_10_cm_of_the_exact_argmax(accuracy: Accuracy, which: str) -> None:
    """On the whole 41 x 41 grid, and on its interior (0.2 m from the walls), where a
    corner of the arena cannot decide the comparison."""
    s = _pick(accuracy, which)
    grid = _grid()
    assert math.dist(grid[np.argmax(s.fast_mean)], grid[np.argmax(s.exact_mean)]) <= 0.1
    interior = np.all(np.abs(grid) <= 0.8 + 1e-9, axis=1)
    fast = grid[np.argmax(np.where(interior, s.fast_mean, -np.inf))]
    exact = grid[np.argmax(np.where(interior, s.exact_mean, -np.inf))]
    assert math.dist(fast, exact) <= 0.1


@pytest.mark.parametrize("which", SNAPSHOTS)
def test_fast_std_is_close_to_the_exact_gp(accuracy: Accuracy, which: str) -> None:
    """Within 2 % of the prior std everywhere: the planners use the std only through Sigma
    normalised by ``prior_std_db * reach``, so 2 % of the prior std is at most 2 % of the
    Sigma term's range (the DTC std reverts to the prior far from data, like the exact one).
    """
    s = _pick(accuracy, which)
    assert float(np.max(np.abs(s.fast_std - s.exact_std))) <= 0.02 * s.prior_std_db
    assert float(np.max(s.exact_std)) > 0.2 * s.prior_std_db  # the comparison is not all ~0


def test_incremental_add_needs_no_refit_and_equals_a_rebuild(accuracy: Accuracy) -> None:
    """400 samples added one batch at a time (with queries between) give the same posterior
    as a SparseField built afresh from the fit-time cells plus the new samples."""
    assert accuracy.incremental.samples == FIT_N + EXTRA_N
    assert accuracy.fits_after_fit == accuracy.fits_after_add == 1
    assert accuracy.refit_after_add is False
    np.testing.assert_allclose(accuracy.incremental_mean, accuracy.rebuilt_mean, atol=1e-8)
    # and the added samples did move the posterior (the comparison is not vacuous)
    assert float(np.max(np.abs(accuracy.incremental.fast_mean - accuracy.fitted.fast_mean))) > 0.05


# -- hyperparameters -------------------------------------------------------------------


def _pooled(seed: int, p: int = 25) -> PooledData:
    """Random pooled points: counts 1..6, scatter only where a count exceeds one."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(1, 7, p).astype(np.float64)
    scatter = np.where(counts > 1, rng.chisquare(3, p) * 0.1, 0.0)
    return PooledData(
        points=rng.uniform(-1.0, 1.0, (p, 2)),
        counts=counts,
        means=rng.normal(0.0, 1.0, p),
        scatter=scatter,
    )


@pytest.mark.parametrize(
    "theta", [(0.5, 1.3, 0.2), (0.25, 0.3, 0.01), (2.0, 8.0, 1.0)], ids=["mid", "low", "high"]
)
def test_negative_log_posterior_gradient_matches_finite_differences(
    theta: tuple[float, float, float],
) -> None:
    """All three components, central differences in log parameters; ``d2`` changes nothing."""
    data = _pooled(3)
    prior = Prior()
    x = np.log(np.array(theta))
    value, grad = negative_log_posterior(x, data, prior)
    value_d2, grad_d2 = negative_log_posterior(
        x, data, prior, squared_distances(data.points, data.points)
    )
    assert value_d2 == pytest.approx(value, rel=1e-12)
    np.testing.assert_allclose(grad_d2, grad, rtol=1e-10)
    h = 1e-5
    numeric = np.empty(3)
    for i in range(3):
        step = np.zeros(3)
        step[i] = h
        plus, _ = negative_log_posterior(x + step, data, prior)
        minus, _ = negative_log_posterior(x - step, data, prior)
        numeric[i] = (plus - minus) / (2.0 * h)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)


def _inside(hyper: Hyperparameters, bounds: HyperBounds) -> bool:
    pairs = (
        (hyper.lengthscale, bounds.lengthscale),
        (hyper.signal_var, bounds.signal_var),
        (hyper.noise_var, bounds.noise_var),
    )
    return all(low * (1 - 1e-9) <= v <= high * (1 + 1e-9) for v, (low, high) in pairs)


@pytest.mark.parametrize("noise", ["clean", "noisy"])
def test_fitted_hyperparameters_stay_inside_the_bounds(noise: str) -> None:
    """Realistic data of both kinds; clean data drives the noise to its floor, not past it."""
    data = generate(600, 11, paper_mission(), noise=noise)  # type: ignore[arg-type]
    belief = _belief(data.x, data.y, data.spl)
    assert _inside(belief.hyper, belief.bounds)


def test_fit_from_a_start_outside_the_bounds_ends_inside() -> None:
    bounds = HyperBounds()
    start = Hyperparameters(lengthscale=50.0, signal_var=1e-4, noise_var=1e-7)
    assert not _inside(start, bounds)
    fitted = fit_hyperparameters(_pooled(5, p=40), start, bounds)
    assert _inside(fitted, bounds)
    # too little data to fit: the (clipped) start comes back, still inside
    tiny = PooledData(np.zeros((1, 2)), np.ones(1), np.zeros(1), np.zeros(1))
    assert _inside(fit_hyperparameters(tiny, start, bounds), bounds)


def _smooth_field(x: FloatArray, y: FloatArray) -> FloatArray:
    """A known smooth field: length scale around a metre, +-4 dB about 50 dB."""
    return np.asarray(50.0 + 4.0 * np.sin(1.5 * x) * np.cos(1.2 * y))


def test_fitted_noise_is_small_on_clean_data_and_larger_on_noisy_data() -> None:
    """Ordering, not exact values: the noise level (in dB) grows with the data's noise."""
    rng = np.random.default_rng(5)
    x = rng.uniform(-1.0, 1.0, 400)
    y = rng.uniform(-1.0, 1.0, 400)
    clean = _belief(x, y, _smooth_field(x, y))
    noisy = _belief(x, y, _smooth_field(x, y) + rng.normal(0.0, 1.5, 400))

    def noise_db(belief: FieldBelief) -> float:
        return math.sqrt(belief.hyper.noise_var) * belief.field.scale

    assert noise_db(clean) <= MIN_NOISE_DB * 1.05  # at the floor, or near it
    assert noise_db(noisy) > 2.0 * noise_db(clean)
    assert 0.75 < noise_db(noisy) < 3.0  # the right order of magnitude of 1.5 dB


def test_a_quantised_clean_field_keeps_its_length_scale() -> None:
    """The e-puck2's integer amplitudes turn a noise-free field into ~1 dB steps at 40 dB.
    Without the noise floor the fit explained the steps with the shortest length scale
    allowed (0.2 m) and the planner lost the gradient (bs-p clean C3 took twice the ideal)."""
    rng = np.random.default_rng(8)
    x = rng.uniform(-1.0, 0.2, 600)
    y = rng.uniform(-1.0, 0.2, 600)
    true = point_source_spl(0.00495, (0.85, 0.85), x, y)
    amplitude = np.maximum(np.rint(10.0 ** ((true - 17.76) / 20.0)), 1.0)
    belief = _belief(x, y, 17.76 + 20.0 * np.log10(amplitude))
    assert belief.hyper.lengthscale > 2.0 * belief.bounds.lengthscale[0]


def test_fitted_hyperparameters_do_not_depend_on_the_arena_orientation() -> None:
    """Kernel docstring and DESIGN section 7: a rotated field with its data gives the same
    belief rotated; the fitted hyperparameters must therefore be the same."""
    data = generate(3000, 3, paper_mission())
    beliefs = []
    for quarter_turns in (0, 1):
        x, y = _rotate(data.x, data.y, quarter_turns)
        beliefs.append(_belief(x, y, data.spl))
    finest = beliefs[0].pool_factors[0]
    assert len(beliefs[0].cells.coarsened(finest)[1]) > beliefs[0].max_fit_points  # pooled coarser
    np.testing.assert_allclose(beliefs[1].hyper.as_log(), beliefs[0].hyper.as_log(), atol=1e-6)


def test_fitted_hyperparameters_are_rotation_invariant_below_the_pool_limit() -> None:
    """With fewer pooled cells than ``max_fit_points`` the finest pooling is used and a
    90-degree rotation of the data changes the fit only by rounding."""
    data = generate(200, 3, paper_mission())
    hypers = []
    for quarter_turns in (0, 1, 2):
        x, y = _rotate(data.x, data.y, quarter_turns)
        belief = _belief(x, y, data.spl)
        finest = belief.pool_factors[0]
        assert len(belief.cells.coarsened(finest)[1]) <= belief.max_fit_points
        hypers.append(belief.hyper.as_log())
    np.testing.assert_allclose(hypers[1], hypers[0], atol=1e-6)
    np.testing.assert_allclose(hypers[2], hypers[0], atol=1e-6)


# -- cell store ----------------------------------------------------------------------------


def test_cells_hold_counts_sums_and_centroids() -> None:
    """Hand-made samples on a 0.5 m grid (4 x 4 cells)."""
    store = CellStore(ARENA, 0.5)
    assert (store.nx, store.ny) == (4, 4)
    x = np.array([-0.9, -0.7, 0.1, 0.2, 0.3])
    y = np.array([-0.9, -0.6, 0.1, 0.4, 0.2])
    v = np.array([1.0, 3.0, 10.0, 20.0, 60.0])
    store.add(x, y, v)
    assert len(store) == 2
    assert store.samples == 5
    assert store.total == pytest.approx(94.0)
    assert store.total_sq == pytest.approx(1 + 9 + 100 + 400 + 3600)
    order = np.argsort(store.count)
    np.testing.assert_array_equal(store.count[order], [2.0, 3.0])
    np.testing.assert_allclose(store.sums[order], [4.0, 90.0])
    np.testing.assert_allclose(store.sums_sq[order], [10.0, 4100.0])
    np.testing.assert_allclose(store.centroids[order], [[-0.8, -0.75], [0.2, 0.7 / 3]])
    # a second batch into an existing cell accumulates there
    store.add(np.array([-0.95]), np.array([-0.95]), np.array([5.0]))
    assert len(store) == 2
    low = int(np.argmin(store.centroids[:, 0]))
    assert store.count[low] == 3.0
    assert store.sums[low] == pytest.approx(9.0)
    np.testing.assert_allclose(store.centroids[low], [-2.55 / 3, -2.45 / 3])


def test_out_of_arena_samples_go_to_the_border_cell() -> None:
    """A pose a little (or far) outside pools with the nearest border cell's samples."""
    store = CellStore(ARENA, 0.5)
    store.add(np.array([0.9]), np.array([-0.9]), np.array([1.0]))  # cell (3, 0)
    store.add(np.array([1.03, 5.0]), np.array([-1.02, -3.0]), np.array([2.0, 3.0]))
    store.add(np.array([-1.01]), np.array([1.2]), np.array([4.0]))  # cell (0, 3)
    assert len(store) == 2
    order = np.argsort(store.count)
    np.testing.assert_array_equal(store.count[order], [1.0, 3.0])
    np.testing.assert_allclose(store.sums[order], [4.0, 6.0])
    assert store.samples == 4


def test_cell_memory_is_bounded_when_the_same_places_are_sampled_again() -> None:
    """10 000 samples over and over the same 50 spots: memory stays at the cells they hit."""
    rng = np.random.default_rng(2)
    spots = rng.uniform(-1.0, 1.0, (50, 2))
    store = CellStore(ARENA, 0.02)
    for _ in range(200):
        jitter = rng.normal(0.0, 0.001, (50, 2))
        store.add(spots[:, 0] + jitter[:, 0], spots[:, 1] + jitter[:, 1], rng.normal(50, 1, 50))
    assert store.samples == 10_000
    assert len(store) <= 4 * 50  # each spot's jitter touches at most a 2 x 2 block of cells
    everywhere = CellStore(ARENA, 0.25)
    for _ in range(20):
        everywhere.add(rng.uniform(-1.2, 1.2, 500), rng.uniform(-1.2, 1.2, 500), np.ones(500))
    assert len(everywhere) == everywhere.nx * everywhere.ny == 64
    assert float(np.sum(everywhere.count)) == 10_000


@pytest.mark.parametrize(("cell_m", "factor"), [(0.02, 2), (0.4, 2), (0.3, 3), (0.25, 4)])
def test_coarsened_cells_conserve_counts_and_sums(cell_m: float, factor: int) -> None:
    """Also when ``factor`` does not divide the grid: no two coarse blocks share a key."""
    rng = np.random.default_rng(8)
    store = CellStore(ARENA, cell_m)
    x, y = rng.uniform(-1.0, 1.0, 3000), rng.uniform(-1.0, 1.0, 3000)
    v = rng.normal(45.0, 3.0, 3000)
    store.add(x, y, v)
    centroids, counts, sums, sums_sq = store.coarsened(factor)
    assert float(np.sum(counts)) == 3000
    assert float(np.sum(sums)) == pytest.approx(float(np.sum(v)))
    assert float(np.sum(sums_sq)) == pytest.approx(float(np.sum(v * v)))
    np.testing.assert_allclose(centroids.T @ counts, [np.sum(x), np.sum(y)], rtol=1e-9)
    ix = np.clip(((x - ARENA.x_min) / cell_m).astype(int), 0, store.nx - 1) // factor
    iy = np.clip(((y - ARENA.y_min) / cell_m).astype(int), 0, store.ny - 1) // factor
    blocks = {(int(a), int(b)) for a, b in zip(ix, iy, strict=True)}
    assert len(counts) == len(blocks)


def test_coarsened_empty_store_is_empty() -> None:
    centroids, counts, sums, sums_sq = CellStore(ARENA, 0.1).coarsened(2)
    assert centroids.shape == (0, 2)
    assert len(counts) == len(sums) == len(sums_sq) == 0


# -- schedule and input hygiene ------------------------------------------------------------


def _line(n: int, start: int = 0) -> tuple[FloatArray, FloatArray, FloatArray]:
    """n samples along a diagonal, distinct positions, a smooth level."""
    s = np.arange(start, start + n) * 0.01 - 0.9
    return s, 0.5 * s, 50.0 + 3.0 * s


def test_refit_schedule_follows_refit_growth() -> None:
    """First fit at ``min_fit_samples``; then only once samples grew by ``refit_growth``."""
    belief = FieldBelief(ARENA, min_fit_samples=8, refit_growth=1.25)
    taken = 0

    def add(n: int) -> None:
        nonlocal taken
        belief.add(*_line(n, taken))
        taken += n

    add(7)
    assert not belief.ready
    assert belief.update() is False
    assert belief.fits == 0
    add(1)  # 8
    assert belief.ready
    assert belief.update() is True
    assert belief.fits == 1
    assert belief.update() is False  # no new data
    add(1)  # 9 < 1.25 * 8
    assert belief.update() is False
    add(1)  # 10 = 1.25 * 8
    assert belief.update() is True
    assert belief.fits == 2
    add(2)  # 12 < 12.5
    assert belief.update() is False
    add(1)  # 13
    assert belief.update() is True
    add(3)  # 16 < 16.25
    assert belief.update() is False
    assert belief.fits == 3


def test_the_field_fits_once_on_demand_and_needs_two_samples() -> None:
    belief = FieldBelief(ARENA)
    belief.add(np.array([0.0]), np.array([0.0]), np.array([50.0]))
    with pytest.raises(ValueError):
        _ = belief.field
    belief.add(np.array([0.3]), np.array([0.1]), np.array([52.0]))
    assert belief.fits == 0
    assert np.isfinite(belief.mean(SOURCE_POINT)).all()
    assert belief.fits == 1


def test_refit_growth_must_exceed_one() -> None:
    with pytest.raises(ValueError):
        FieldBelief(ARENA, refit_growth=1.0)


def test_non_finite_samples_are_dropped() -> None:
    """NaN and inf in any column are dropped, before and after the first fit; the posterior
    equals that of the finite samples alone."""
    x, y, v = _line(40)
    dirty = FieldBelief(ARENA)
    clean = FieldBelief(ARENA)
    bad_x, bad_y, bad_v = x.copy(), y.copy(), v.copy()
    bad_x[3], bad_y[7], bad_v[11], bad_v[12] = np.nan, np.inf, -np.inf, np.nan
    keep = np.ones(40, dtype=bool)
    keep[[3, 7, 11, 12]] = False
    dirty.add(bad_x[:20], bad_y[:20], bad_v[:20])
    clean.add(x[:20][keep[:20]], y[:20][keep[:20]], v[:20][keep[:20]])
    assert dirty.samples == clean.samples == 16
    assert dirty.update() and clean.update()
    dirty.add(np.array([np.nan, 0.2]), np.array([0.0, np.nan]), np.array([50.0, 51.0]))
    dirty.add(np.array([np.nan]), np.array([np.nan]), np.array([np.nan]))  # nothing left
    dirty.add(x[20:], y[20:], v[20:])
    clean.add(x[20:], y[20:], v[20:])
    assert dirty.samples == clean.samples == 36
    grid = _grid(11)
    mean, std = dirty.mean_and_std(grid)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(std))
    np.testing.assert_allclose(mean, clean.mean(grid), atol=1e-9)
    assert np.isfinite(dirty.cells.total) and np.isfinite(dirty.cells.total_sq)


# -- the naive baseline ----------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_naive_belief_agrees_with_the_field_belief() -> None:
    """Same model family, bounds and normalisation: at the source (which the data passes
    13 cm from) and at the samples themselves the two means agree within 1.5 dB, and both
    report the field's std (noise removed), which at the samples is well below the 1.5 dB
    sample noise."""
    data = generate(120, DATA_SEED, paper_mission())
    fast = _belief(data.x, data.y, data.spl)
    naive = RefitEveryDecisionBelief(np.random.default_rng(1), _grid(11))
    naive.add(data.x, data.y, data.spl)
    assert naive.ready
    assert naive.update()
    assert naive.fits == 1
    assert _inside(naive.hyper, naive.bounds)
    assert abs(float(naive.mean(SOURCE_POINT)[0]) - float(fast.mean(SOURCE_POINT)[0])) < 1.5
    at_samples = np.column_stack([data.x, data.y])
    naive_mean, naive_std = naive.mean_and_std(at_samples)
    fast_mean, fast_std = fast.mean_and_std(at_samples)
    assert float(np.max(np.abs(naive_mean - fast_mean))) < 1.5
    assert float(np.max(naive_std)) < 1.0
    assert float(np.max(fast_std)) < 1.0
    assert naive.fixed_mean().shape == (121,)
    assert naive.prior_std_db == pytest.approx(fast.prior_std_db, rel=0.5)


def test_the_in_place_kernel_gives_the_bits_of_the_plain_expression() -> None:
    # Recorded missions replay only while the planner's kernel rounds as it always did.
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-5, 5, (int(rng.integers(1, 500)), 2))
        b = rng.uniform(-5, 5, (int(rng.integers(1, 100)), 2))
        lengthscale, signal_var = rng.uniform(0.1, 3.0), rng.uniform(0.1, 10.0)
        plain = np.maximum(
            np.einsum("ij,ij->i", a, a)[:, None]
            + np.einsum("ij,ij->i", b, b)[None, :]
            - 2.0 * (a @ b.T),
            0.0,
        )
        assert np.array_equal(squared_distances(a, b), plain)
        expected = signal_var * np.exp(plain * (-0.5 / (lengthscale * lengthscale)))
        assert np.array_equal(se_kernel(a, b, lengthscale, signal_var), expected)


def test_the_direct_lapack_calls_give_scipy_linalgs_bits() -> None:
    rng = np.random.default_rng(3)
    for size in (1, 5, 25, 80):
        a = rng.normal(size=(size, size))
        spd = a @ a.T + size * np.eye(size)
        b = rng.normal(size=(size, 3))
        lower = scipy.linalg.cholesky(spd, lower=True, check_finite=False)
        assert np.array_equal(cholesky_lower(spd), lower)
        factor = scipy.linalg.cho_factor(spd, lower=True, check_finite=False)
        assert np.array_equal(np.tril(cholesky_lower(spd, clean=False)), np.tril(factor[0]))
        assert np.array_equal(
            cholesky_solve(lower, b), scipy.linalg.cho_solve((lower, True), b, check_finite=False)
        )
        assert np.array_equal(
            solve_lower(lower, b),
            scipy.linalg.solve_triangular(lower, b, lower=True, check_finite=False),
        )
    with pytest.raises(np.linalg.LinAlgError):
        cholesky_lower(-np.eye(3))
