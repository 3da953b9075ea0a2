"""The paper's metrics (section 5.1; SPEC section 7) and the statistics it reports.

- ``prediction_error``: Table 4's figure of one run, the mean over its post-warm-up proposals of
  the predictor's relative error (percent) on each new sample before training on it (SPEC 5).
- ``sum_of_medians``: Tables 5 and 7, per test preference the median of its episodes'
  undiscounted scalarized returns, summed over the test preferences.
- ``hypervolume``: Tables 6 and 8, the hypervolume of the test points (one mean vector return
  per test preference) with each objective scaled to [0, 1] by the env's objective bounds,
  against the origin; exact, by moocore. ``hypervolume_raw`` is moocore's value for unscaled
  points and any reference point.
- ``expected_utility``: the mean over a uniform weight grid (``simplex_grid``) of the best
  scalarized value among the points, as morl-baselines reports it (the paper does not).
- ``welch_t_test``: the two-sided Welch t-test p-value the paper reports between methods
  (``scipy.stats.ttest_ind(equal_var=False)``), shown only beside the paper's own numbers.
- ``paired_test``: the comparison our verdicts come from (SPEC 7): run i of every method shares
  its key (layout, moves, test preferences), so two methods are compared on their per-run
  differences: the mean difference with a 95 % bootstrap interval, the paired t-test and the
  Wilcoxon signed-rank test.
- ``tost_paired`` and ``verdict``: SPEC 7's verdicts on the same per-run differences: "better" /
  "worse" when the paired t interval (``paired_t_interval``) excludes 0, "equivalent" by the
  paired two one-sided tests within +-margin, else "inconclusive".
- ``expected_utility_loss`` and ``maximum_utility_loss``: against an exact coverage set, the mean
  and the worst over weights of the utility a method's value vectors lose (Zintgraf et al. 2015).

All take numpy arrays (or anything ``np.asarray`` reads) after a run, outside traced code.
"""

from __future__ import annotations

import itertools
from typing import Sequence, Tuple

import moocore
import numpy as np
from scipy import stats

from immorl_jax import validation


def prediction_error(error: np.ndarray, warmup: np.ndarray) -> np.ndarray:
    """Per-run mean prediction error (percent) over the post-warm-up proposals (Table 4).

    Args:
        error: (..., P) per-proposal errors in percent (``ProposalRecords.error``).
        warmup: (..., P) bool, True for warm-up proposals (not counted).

    Returns:
        (...) float64 mean error per run.
    """
    error = np.asarray(error, np.float64)
    counted = ~np.asarray(warmup, bool)
    if error.shape != counted.shape:
        raise ValueError(f"error and warmup must have the same shape, got {error.shape} and {counted.shape}")
    n = counted.sum(axis=-1)
    if np.any(n == 0):
        raise ValueError("every run needs at least one post-warm-up proposal to score")
    return np.where(counted, error, 0.0).sum(axis=-1) / n


def welch_t_test(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided p-value of Welch's unequal-variance t-test between samples ``a`` and ``b``:
    the test the paper reports (section 6), used only beside its numbers (SPEC 7)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.ndim != 1 or b.ndim != 1 or a.size < 2 or b.size < 2:
        raise ValueError(f"welch_t_test needs two 1-D samples of >= 2 values, got sizes {a.size} and {b.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("welch_t_test samples must be finite (no NaN or inf)")
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        return 1.0 if a[0] == b[0] else 0.0  # no spread: equal samples or certainly different
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


BOOTSTRAP_SAMPLES = 10_000


def paired_test(a: Sequence[float], b: Sequence[float], *, n_boot: int = BOOTSTRAP_SAMPLES, seed: int = 0) -> dict:
    """``a`` against ``b``, paired run by run (SPEC 7): ``{"n", "mean_difference", "ci95",
    "p_t", "p_wilcoxon"}``.

    ``mean_difference`` is mean(a - b); ``ci95`` its 95 % percentile bootstrap interval
    (``n_boot`` resamples of the runs, drawn from ``seed``, so the same inputs give the same
    interval); ``p_t`` the two-sided paired t-test (``scipy.stats.ttest_rel``) and
    ``p_wilcoxon`` the two-sided Wilcoxon signed-rank test (``scipy.stats.wilcoxon``; exact
    for small samples without ties). Where every difference is 0 both p-values are 1.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.ndim != 1 or a.shape != b.shape or a.size < 2:
        raise ValueError(f"paired_test needs two 1-D samples of the same length >= 2, got shapes {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("paired_test samples must be finite (no NaN or inf)")
    validation.check_positive_int("n_boot", n_boot)
    d = a - b
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, d.size, size=(n_boot, d.size))].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    if np.all(d == 0):
        p_t = p_w = 1.0
    elif np.ptp(d) == 0:  # a constant non-zero difference: certainly different
        p_t, p_w = 0.0, float(stats.wilcoxon(d).pvalue)
    else:
        p_t = float(stats.ttest_rel(a, b).pvalue)
        p_w = float(stats.wilcoxon(d).pvalue)
    return {"n": int(d.size), "mean_difference": float(d.mean()), "ci95": [float(lo), float(hi)],
            "p_t": p_t, "p_wilcoxon": p_w}


def sum_of_medians(scalar_returns: np.ndarray) -> np.ndarray:
    """Sum over test preferences of the median episode return (Tables 5 and 7).

    Args:
        scalar_returns: (..., P, E) undiscounted scalarized returns of E episodes at each of P
            test preferences.

    Returns:
        (...) float64 per run.
    """
    x = np.asarray(scalar_returns, np.float64)
    if x.ndim < 2:
        raise ValueError(f"scalar_returns must have shape (..., preferences, episodes), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("scalar_returns must be finite (no NaN or inf)")
    return np.median(x, axis=-1).sum(axis=-1)


def hypervolume_raw(points, ref) -> float:
    """Exact hypervolume of ``points`` (n, M), maximising every objective, above ``ref`` (M,)
    (SPEC 7's hypervolume before scaling; SPEC 9's moocore reference).

    moocore's implementation (points not strictly better than ``ref`` add nothing).
    """
    pts = validation.check_points("points", points)
    ref = validation.as_float_array("ref", ref)
    if ref.shape != (pts.shape[1],) or not np.all(np.isfinite(ref)):
        raise ValueError(f"ref must be {pts.shape[1]} finite numbers, got {ref.tolist()}")
    better = np.all(pts > ref, axis=1)  # moocore wants points that dominate the reference
    if not np.any(better):
        return 0.0
    return float(moocore.hypervolume(pts[better], ref=ref, maximise=True))


def scale_to_bounds(points, objective_bounds: Tuple[Sequence[float], Sequence[float]]) -> np.ndarray:
    """Each objective mapped to [0, 1] by ``(lo, hi)`` (``env.objective_bounds(params)``),
    clipped: SPEC 7's scaling of the hypervolume's points."""
    try:
        lo, hi = (validation.as_float_array("objective_bounds", b) for b in objective_bounds)
    except (TypeError, ValueError):
        raise ValueError(f"objective_bounds must be (lo, hi), two sequences of M numbers, got {objective_bounds!r}") from None
    if lo.ndim != 1 or lo.shape != hi.shape or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"objective_bounds must be (lo, hi), two sequences of M finite numbers, got {objective_bounds!r}")
    pts = validation.check_points("points", points, lo.shape[0])
    if np.any(hi <= lo):
        raise ValueError(f"objective_bounds must have hi > lo for every objective, got {lo.tolist()}, {hi.tolist()}")
    return np.clip((pts - lo) / (hi - lo), 0.0, 1.0)


def hypervolume(points, objective_bounds) -> float:
    """Hypervolume in [0, 1] of ``points`` (n, M) scaled by ``objective_bounds``, against the
    origin (SPEC 7; Tables 6 and 8). Dominated points add nothing, so no filter is needed."""
    scaled = scale_to_bounds(points, objective_bounds)
    return hypervolume_raw(scaled, np.zeros(scaled.shape[1]))


def simplex_grid(n_objectives: int, divisions: int) -> np.ndarray:
    """Every weight vector with entries in {0, 1/d, ..., 1} summing to 1: (C(d+M-1, M-1), M).
    The uniform weight grid ``expected_utility`` is taken over (SPEC 7's utility measures)."""
    if validation.check_positive_int("n_objectives", n_objectives) < 2:
        raise ValueError(f"n_objectives must be an integer >= 2, got {n_objectives!r}")
    validation.check_positive_int("divisions", divisions)
    rows = [c for c in itertools.product(range(divisions + 1), repeat=n_objectives - 1) if sum(c) <= divisions]
    grid = np.array([list(c) + [divisions - sum(c)] for c in rows], np.float64)
    return grid / divisions


def expected_utility(points, weights) -> float:
    """Mean over ``weights`` (k, M) of max over ``points`` (n, M) of ``w . v`` (the expected
    utility beside SPEC 7's utility loss; not a paper metric).

    The morl-baselines definition (it uses raw, unscaled values), over the grid the caller
    passes (e.g. ``simplex_grid(M, 10)``).
    """
    pts = validation.check_points("points", points)
    w = validation.check_preference("weights", validation.check_points("weights", weights, pts.shape[1]), pts.shape[1])
    return float(np.mean(np.max(w @ pts.T, axis=1)))


def _paired_differences(a, b, field: str) -> np.ndarray:
    """Per-run differences a - b: (runs,) inputs as they are, (runs, T) ones reduced to each
    run's mean over its T cells first; >= 2 runs, finite."""
    a, b = validation.as_float_array("a", a), validation.as_float_array("b", b)
    if a.shape != b.shape or a.ndim not in (1, 2) or a.shape[0] < 2 or (a.ndim == 2 and a.shape[1] == 0):
        raise ValueError(f"a and b must have one shape, (runs,) or (runs, T) with runs >= 2 ({field}), "
                         f"got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError(f"a and b must be finite, no NaN or inf ({field})")
    d = a - b
    return d.mean(axis=1) if d.ndim == 2 else d


def _check_margin_alpha(margin, alpha) -> None:
    validation.check_number("margin", margin, low=0.0, low_open=True, scalar=True)
    validation.check_number("alpha", alpha, low=0.0, high=0.5, low_open=True, high_open=True, scalar=True)


def tost_paired(a, b, margin: float, alpha: float = 0.05) -> dict:
    """Paired two one-sided tests (Schuirmann 1987) that mean(a - b) lies within ``+-margin``
    (SPEC 7's "equivalent"): ``{"n", "mean_difference", "t_lower", "t_upper", "p_lower",
    "p_upper", "p", "ci", "confidence", "margin", "equivalent"}``.

    On the per-run differences d (``a``, ``b`` of shape (runs,), or (runs, T) reduced to each
    run's mean first), with mean m, standard error se = sd(d, ddof=1) / sqrt(n) and n - 1
    degrees of freedom (``scipy.stats.t``):

    - ``t_lower = (m + margin) / se``, ``p_lower = P(T >= t_lower)``: against mean <= -margin;
    - ``t_upper = (m - margin) / se``, ``p_upper = P(T <= t_upper)``: against mean >= +margin;
    - ``p = max(p_lower, p_upper)``; ``ci`` the (1 - 2 alpha) t interval m +- t_{1-alpha} se
      (90 % for alpha = 0.05); ``equivalent = p < alpha``, which holds exactly when ``ci`` lies
      inside (-margin, margin).

    Zero variance (every difference the same value c) leaves the t statistics undefined; then
    the mean is known exactly: each null is rejected (p = 0) when c lies strictly on the
    alternative's side of its bound and kept (p = 1) otherwise, ``ci`` is [c, c], and
    ``equivalent`` is ``-margin < c < margin``.
    """
    d = _paired_differences(a, b, "tost_paired")
    _check_margin_alpha(margin, alpha)
    n, m = d.size, float(d.mean())
    level = 1.0 - 2.0 * alpha
    if np.ptp(d) == 0:
        m = float(d[0])  # the exact value, not a sum's rounding
        t_lower = t_upper = float("nan")
        p_lower = 0.0 if m > -margin else 1.0
        p_upper = 0.0 if m < margin else 1.0
        lo = hi = m
    else:
        se = float(d.std(ddof=1)) / np.sqrt(n)
        t_lower, t_upper = (m + margin) / se, (m - margin) / se
        p_lower = float(stats.t.sf(t_lower, n - 1))
        p_upper = float(stats.t.cdf(t_upper, n - 1))
        half = float(stats.t.ppf(1.0 - alpha, n - 1)) * se
        lo, hi = m - half, m + half
    p = max(p_lower, p_upper)
    return {"n": int(n), "mean_difference": m, "t_lower": t_lower, "t_upper": t_upper,
            "p_lower": p_lower, "p_upper": p_upper, "p": p, "ci": [lo, hi], "confidence": level,
            "margin": float(margin), "equivalent": bool(p < alpha)}


def paired_t_interval(a, b, confidence: float = 0.95) -> list:
    """The paired t interval of mean(a - b): m +- t_{(1+c)/2, n-1} sd / sqrt(n), the interval
    ``verdict``'s better / worse come from (inputs as ``tost_paired``'s). It excludes 0 exactly
    when the two-sided paired t-test (``paired_test``'s ``p_t``) is below 1 - confidence. With
    zero variance it is [c, c]."""
    d = _paired_differences(a, b, "paired_t_interval")
    validation.check_number("confidence", confidence, low=0.0, high=1.0, low_open=True, high_open=True,
                            scalar=True)
    if np.ptp(d) == 0:
        return [float(d[0]), float(d[0])]
    m, se = float(d.mean()), float(d.std(ddof=1)) / np.sqrt(d.size)
    half = float(stats.t.ppf(0.5 + confidence / 2, d.size - 1)) * se
    return [m - half, m + half]


VERDICTS = ("better", "worse", "equivalent", "inconclusive")


def verdict(a, b, margin: float, alpha: float = 0.05) -> str:
    """SPEC 7's verdict of ``a`` against ``b``, paired run by run: one of ``VERDICTS``.

    - "better" / "worse": the paired (1 - alpha) t interval of mean(a - b)
      (``paired_t_interval``, 95 % for alpha = 0.05) lies above / below 0;
    - else "equivalent": the paired TOST within ``+-margin`` rejects both nulls at ``alpha``
      (``tost_paired``: its (1 - 2 alpha) interval inside (-margin, margin));
    - else "inconclusive".

    Why the t interval and not ``paired_test``'s bootstrap ``ci95``: the verdict's two halves
    then stand on one model (the same mean, standard error and t distribution), so the 95 %
    interval for better / worse nests the TOST's 90 % one, and better / worse agree exactly
    with ``paired_test``'s ``p_t < alpha``. The percentile bootstrap of a mean of 15 runs is
    narrower than the t interval (it uses the sample's own spread, a factor sqrt((n-1)/n), and
    normal-like tails in place of t's), so it would call "better" on weaker evidence than the
    test it is reported beside. The bootstrap ``ci95`` stays as a description of the spread.

    A clearly positive but small difference is "better", not "equivalent": better / worse are
    decided first, and "on par" needs "equivalent" (SPEC 7).
    """
    _check_margin_alpha(margin, alpha)
    lo, hi = paired_t_interval(a, b, 1.0 - alpha)
    if lo > 0:
        return "better"
    if hi < 0:
        return "worse"
    return "equivalent" if tost_paired(a, b, margin, alpha)["equivalent"] else "inconclusive"


def _utility_gaps(values, coverage_set, weights) -> np.ndarray:
    """Per weight w: max over the coverage set of w . v minus max over ``values`` of w . u."""
    cs = validation.check_points("coverage_set", coverage_set)
    vals = validation.check_points("values", values, cs.shape[1])
    w = validation.check_preference("weights", validation.check_points("weights", weights, cs.shape[1]), cs.shape[1])
    return np.max(w @ cs.T, axis=1) - np.max(w @ vals.T, axis=1)


def expected_utility_loss(values, coverage_set, weights) -> float:
    """Expected utility loss (Zintgraf et al. 2015; SPEC 7): the mean over ``weights`` (k, M)
    of max_{v in coverage_set} w . v - max_{u in values} w . u.

    ``values`` (n, M) are the method's value vectors (one per policy it holds), the
    ``coverage_set`` (c, M) the exact one (a linear-utility coverage set, e.g. the CCS). 0 means
    the method holds an optimal policy for every weight. Not clipped at 0: a negative loss
    means the method beat the "exact" set at some weight, a sign that set is not exact.
    """
    return float(np.mean(_utility_gaps(values, coverage_set, weights)))


def maximum_utility_loss(values, coverage_set, weights) -> float:
    """Maximum utility loss (Zintgraf et al. 2015; SPEC 7): the worst, over ``weights``, of
    max_{v in coverage_set} w . v - max_{u in values} w . u (morl-baselines'
    ``maximum_utility_loss`` with ``np.dot``; arguments as ``expected_utility_loss``)."""
    return float(np.max(_utility_gaps(values, coverage_set, weights)))
