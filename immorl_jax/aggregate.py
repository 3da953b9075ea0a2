"""Aggregates over (run, preference) cells and their intervals (SPEC 7, "Aggregates"), as
Agarwal et al. 2021 ("Deep RL at the edge of the statistical precipice") define them and the
``rliable`` package computes them; the tests check every number here against rliable's own.

Scores are one (env, condition, method)'s ``(runs, preferences)`` array of cell scores (SPEC 7:
0 = a random walk, 1 = optimal). Each test preference plays the part of one of rliable's
"tasks": a column, a stratum of the bootstrap.

- ``iqm``: the interquartile mean of all cells (``rliable.metrics.aggregate_iqm``);
- ``mean`` and ``optimality_gap`` (``aggregate_mean``, ``aggregate_optimality_gap``);
- ``stratified_bootstrap_ci``: an interval of any of them by rliable's stratified bootstrap:
  each rep resamples the runs, with replacement, independently in every preference column
  (``rliable.library.StratifiedBootstrap``), and the interval is the percentile interval of
  the reps (``get_interval_estimates``' default, arch's ``conf_int(method="percentile")``);
- ``performance_profile`` and ``performance_profile_ci``: the share of cells scoring above each
  threshold (``create_performance_profile`` with its default score distribution);
- ``probability_of_improvement`` and ``probability_of_improvement_ci``: P(X > Y), the
  Mann-Whitney U statistic per preference over all pairs of runs (ties count half), averaged over
  preferences (``rliable.metrics.probability_of_improvement``), with rliable's interval for it
  (``StratifiedIndependentBootstrap``: each method's runs resampled on their own).

Seeding: rliable draws its resamples from NumPy's *global* legacy generator
(``np.random.choice`` inside ``update_indices``; the ``random_state`` it takes is arch's and is
never used for them), one ``choice(runs, (runs, preferences))`` per rep, each method's in turn.
Here the same draws come from a private ``np.random.RandomState(seed)``, so ``seed=s`` gives
rliable's numbers after ``np.random.seed(s)`` without touching the global generator.

All take numpy arrays (or anything ``np.asarray`` reads) after a run, outside traced code.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy import stats

from immorl_jax import validation

BOOTSTRAP_REPS = 2000  # rliable's default for performance profiles; enough for a 95 % interval
CONFIDENCE = 0.95


class Interval(NamedTuple):
    """A point estimate and its interval: floats for a scalar aggregate, (k,) arrays for a
    vector one (a performance profile)."""

    estimate: float | np.ndarray
    low: float | np.ndarray
    high: float | np.ndarray


def check_scores(field: str, scores) -> np.ndarray:
    """A (runs, preferences) float64 array with at least one of each, finite."""
    arr = validation.as_float_array(field, scores)
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{field} must be a (runs, preferences) array with at least one of each, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} must be finite (no NaN or inf)")
    return arr


def iqm(scores) -> float:
    """Interquartile mean of all (run, preference) cells: the mean of the middle 50 % after
    dropping the lowest and highest 25 % (``scipy.stats.trim_mean(x, 0.25)`` of the flattened
    cells, as ``rliable.metrics.aggregate_iqm``; Agarwal et al. 2021, section 4)."""
    x = check_scores("scores", scores)
    return float(stats.trim_mean(x, proportiontocut=0.25, axis=None))


def mean(scores) -> float:
    """Mean over preferences of the per-preference mean over runs (``aggregate_mean``; for a
    full (runs, preferences) array, the mean of all cells)."""
    x = check_scores("scores", scores)
    return float(np.mean(np.mean(x, axis=0)))


def optimality_gap(scores, gamma: float = 1.0) -> float:
    """How far the cells fall short of ``gamma`` on average, with cells above it counting as
    ``gamma``: ``gamma - mean(min(x, gamma))`` = mean(max(gamma - x, 0))
    (``aggregate_optimality_gap``; with SPEC 7's score, ``gamma = 1`` is optimal)."""
    x = check_scores("scores", scores)
    validation.check_number("gamma", gamma, scalar=True)
    return float(gamma - np.mean(np.minimum(x, gamma)))


AGGREGATES = {"iqm": iqm, "mean": mean, "optimality_gap": optimality_gap}


def _iqm_batch(x: np.ndarray) -> np.ndarray:
    # trim_mean's cut on each (runs, preferences) rep: int(0.25 n) cells off each end
    flat = np.sort(x.reshape(x.shape[0], -1), axis=1)
    cut = int(0.25 * flat.shape[1])
    return np.mean(flat[:, cut:flat.shape[1] - cut], axis=1)


# The built-in aggregates over a stack of reps, (reps, runs, preferences) -> (reps,).
_BATCHED = {iqm: _iqm_batch, mean: lambda x: np.mean(np.mean(x, axis=1), axis=1),
            optimality_gap: lambda x: 1.0 - np.mean(np.minimum(x, 1.0), axis=(1, 2))}


def _check_bootstrap(reps, confidence, seed) -> np.random.RandomState:
    validation.check_positive_int("reps", reps)
    validation.check_number("confidence", confidence, low=0.0, high=1.0, low_open=True, high_open=True,
                            scalar=True)
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}")
    return np.random.RandomState(int(seed))


def _as_result(field: str, value) -> np.ndarray:
    """An aggregate's value as a 1-D float64 array (arch's ``results`` row)."""
    try:
        arr = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must return a number or a 1-D array of numbers, got {value!r}") from None
    if arr.ndim > 1 or arr.size == 0:
        raise ValueError(f"{field} must return a number or a 1-D array of numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} returned a non-finite value: {arr.tolist()}")
    return arr.reshape(-1)


def _percentile_interval(base: np.ndarray, results: np.ndarray, confidence: float, scalar: bool) -> Interval:
    """arch's percentile interval: per column, the (1 - c) / 2 and (1 + c) / 2 percentiles of
    the reps (numpy's default linear interpolation), from the same floats arch computes."""
    alpha = (1.0 - confidence) / 2
    low, high = np.percentile(results, [100 * alpha, 100 * (1.0 - alpha)], axis=0)
    if scalar:
        return Interval(float(base[0]), float(low[0]), float(high[0]))
    return Interval(base, low, high)


def _stratified_indices(rng: np.random.RandomState, shape) -> tuple:
    """One rep's cell indices: a run drawn with replacement for every (run, preference) cell,
    each column from its own runs (rliable's ``StratifiedBootstrap.update_indices``)."""
    return rng.choice(shape[0], shape, replace=True), np.arange(shape[1])[None, :]


def _resamples(rng: np.random.RandomState, x: np.ndarray, reps: int):
    """``reps`` stratified resamples of ``x`` (as ``_stratified_indices`` draws them), in chunks
    of ``(stop - start, runs, preferences)`` arrays with ``(start, stop)``: one draw per chunk
    reads the legacy stream in the order one call per rep would, so the reps are the same; a
    chunk holds about 2**24 values."""
    n, p = x.shape
    chunk = max(1, 2**24 // x.size)
    for start in range(0, reps, chunk):
        stop = min(reps, start + chunk)
        yield start, stop, x[rng.choice(n, (stop - start, n, p), replace=True), np.arange(p)]


def stratified_bootstrap_ci(scores, aggregate: str | Callable = "iqm", reps: int = BOOTSTRAP_REPS,
                            confidence: float = CONFIDENCE, seed: int = 0) -> Interval:
    """``aggregate`` of ``scores`` with its stratified bootstrap percentile interval (SPEC 7).

    Each of ``reps`` resamples draws, for every preference column on its own, ``runs`` runs
    with replacement (rliable's ``StratifiedBootstrap``: the uncertainty of repeating the study
    with other seeds on the same preferences); the interval is the ``confidence`` percentile
    interval of the aggregate over the resamples (rliable's ``get_interval_estimates(...,
    method="percentile")``). Equal to rliable's numbers after ``np.random.seed(seed)``.

    Args:
        scores: (runs, preferences) cell scores.
        aggregate: ``"iqm"``, ``"mean"``, ``"optimality_gap"`` or a function of a (runs,
            preferences) array returning a number or a 1-D array.
        reps: bootstrap resamples.
        confidence: the interval's coverage, in (0, 1).
        seed: seeds the resamples (a legacy ``RandomState``, as rliable's global one).

    Returns:
        ``Interval(estimate, low, high)``: ``aggregate(scores)`` and the interval's ends.
    """
    x = check_scores("scores", scores)
    if isinstance(aggregate, str):
        aggregate = AGGREGATES[validation.check_choice("aggregate", aggregate, list(AGGREGATES))]
    elif not callable(aggregate):
        raise ValueError(f"aggregate must be one of {list(AGGREGATES)} or a function, got {aggregate!r}")
    rng = _check_bootstrap(reps, confidence, seed)
    first = aggregate(x)
    base = _as_result("aggregate", first)
    if aggregate in _BATCHED:
        # the reps a chunk at a time, with the same aggregate: 50x faster than a loop
        results = np.concatenate([_BATCHED[aggregate](drawn) for _, _, drawn in _resamples(rng, x, reps)])
        return _percentile_interval(base, results[:, None], confidence, True)
    results = np.empty((reps, base.size))
    for r in range(reps):
        results[r] = _as_result("aggregate", aggregate(x[_stratified_indices(rng, x.shape)]))
    return _percentile_interval(base, results, confidence, np.ndim(first) == 0)


def _check_taus(taus) -> np.ndarray:
    t = np.atleast_1d(validation.as_float_array("taus", taus))
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError(f"taus must be a non-empty 1-D array of finite thresholds, got {np.asarray(taus).tolist()}")
    return t


def _profile(x: np.ndarray, taus: np.ndarray) -> np.ndarray:
    return np.array([np.mean(x > tau) for tau in taus])


def performance_profile(scores, taus) -> np.ndarray:
    """Per threshold in ``taus``, the share of (run, preference) cells scoring strictly above it
    (Agarwal et al. 2021, section 4; rliable's ``run_score_deviation``, ``np.mean(scores >
    tau)``: a cell equal to tau does not count).

    Returns:
        (len(taus),) float64 in [0, 1], non-increasing in tau.
    """
    x = check_scores("scores", scores)
    return _profile(x, _check_taus(taus))


def performance_profile_ci(scores, taus, reps: int = BOOTSTRAP_REPS, confidence: float = CONFIDENCE,
                           seed: int = 0) -> Interval:
    """``performance_profile`` with a stratified bootstrap percentile interval at each
    threshold (rliable's ``create_performance_profile``, whose ``reps`` default is 2000;
    equal to it after ``np.random.seed(seed)``).

    Returns:
        ``Interval(estimate, low, high)`` of (len(taus),) arrays.
    """
    x = check_scores("scores", scores)
    t = _check_taus(taus)
    rng = _check_bootstrap(reps, confidence, seed)
    # A cell lies above exactly the taus below it: with the taus sorted, the first k of them,
    # k = searchsorted(sorted taus, cell). So each rep resamples the cells' k (the same draws as
    # resampling the scores) and counts them, and a reversed cumulative sum of the counts is the
    # number of cells above each tau: no (reps, cells, taus) comparison, 10x faster for the
    # report's 91 taus. A share is that count over the cells' number, the float the comparison's
    # mean gives.
    order = np.argsort(t, kind="stable")
    k = np.searchsorted(t[order], x, side="left")
    bins = t.size + 1
    results = np.empty((reps, t.size))
    for start, stop, drawn in _resamples(rng, k, reps):
        m = stop - start
        flat = drawn.reshape(m, -1) + bins * np.arange(m)[:, None]  # rep r's k in bins [r * bins, (r + 1) * bins)
        counts = np.bincount(flat.ravel(), minlength=m * bins).reshape(m, bins)
        results[start:stop, order] = np.cumsum(counts[:, ::-1], axis=1)[:, ::-1][:, 1:] / x.size
    return _percentile_interval(_profile(x, t), results, confidence, False)


def _check_pair(x, y):
    x, y = check_scores("x", x), check_scores("y", y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must score the same preferences (columns), got {x.shape[1]} and {y.shape[1]}")
    return x, y


def _improvement(x: np.ndarray, y: np.ndarray) -> float:
    # Per column, over all (i, j) pairs: 1 where x_i > y_j, 1/2 where they tie (the
    # Mann-Whitney U of x over nx * ny).
    gt = (x[:, None, :] > y[None, :, :]).sum(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).sum(axis=(0, 1))
    return float(np.mean((gt + 0.5 * eq) / (x.shape[0] * y.shape[0])))


def probability_of_improvement(x, y) -> float:
    """P(X > Y): per preference, the chance that a run of X scores above a run of Y (ties
    counting half: the Mann-Whitney U statistic over nx * ny), averaged over preferences
    (Agarwal et al. 2021, section 4; ``rliable.metrics.probability_of_improvement``).

    An independent-samples measure: it compares every run of X with every run of Y and ignores
    that run i of both shares its key (SPEC 7); the paired comparison is
    ``metrics.verdict``'s. ``x`` (nx, P) and ``y`` (ny, P) may have different numbers of runs.
    """
    x, y = _check_pair(x, y)
    return _improvement(x, y)


def probability_of_improvement_ci(x, y, reps: int = BOOTSTRAP_REPS, confidence: float = CONFIDENCE,
                                  seed: int = 0) -> Interval:
    """``probability_of_improvement`` with rliable's interval: each rep resamples X's runs and
    then Y's, each independently per preference column (``StratifiedIndependentBootstrap``);
    the percentile interval of the reps. Equal to ``get_interval_estimates({k: [x, y]},
    probability_of_improvement, reps=reps)`` after ``np.random.seed(seed)``.

    Returns:
        ``Interval(estimate, low, high)`` of floats in [0, 1].
    """
    x, y = _check_pair(x, y)
    rng = _check_bootstrap(reps, confidence, seed)
    if x.shape == y.shape:
        # every rep at once: X's draws then Y's, rep after rep, read from one call in the order
        # the loop below reads them (the same bound, so the same numbers)
        n, p = x.shape
        rows = rng.choice(n, (reps, 2, n, p), replace=True)
        cols = np.arange(p)
        # A rep's count #(x > y) + #(x = y)/2 per column, from the n x n comparisons of the
        # original runs, weighted by how often the rep drew each run of X and of Y: the same
        # half-integer _improvement counts (every product and sum is exact in float64), so the
        # same floats, without comparing n^2 drawn pairs in every rep
        pair = (x[:, None, :] > y[None, :, :]) + 0.5 * (x[:, None, :] == y[None, :, :])  # (n, n, p)
        flat = (np.arange(reps)[:, None, None, None] * 2 + np.arange(2)[None, :, None, None]) * n + rows
        counts = np.bincount((flat * p + cols).ravel(), minlength=reps * 2 * n * p).reshape(reps, 2, n, p)
        u = (np.einsum("rac,abc->rbc", counts[:, 0].astype(np.float64), pair) * counts[:, 1]).sum(axis=1)
        results = np.mean(u / (n * n), axis=1)[:, None]
        return _percentile_interval(np.array([_improvement(x, y)]), results, confidence, True)
    results = np.empty((reps, 1))
    for r in range(reps):
        xi = _stratified_indices(rng, x.shape)
        yi = _stratified_indices(rng, y.shape)
        results[r] = _improvement(x[xi], y[yi])
    return _percentile_interval(np.array([_improvement(x, y)]), results, confidence, True)
