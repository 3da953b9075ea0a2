"""SPEC 7's aggregates and verdicts: ``immorl_jax.aggregate`` against rliable (Agarwal et al.
2021's own package) on one fixture, the same cells and the same seed; the TOST, the verdicts and
the utility losses against numbers worked out by hand; and the bad inputs each function refuses.

rliable draws its bootstrap resamples from NumPy's global legacy generator, so every rliable
call here follows ``np.random.seed(SEED)`` and is compared with ours at ``seed=SEED``.
"""

import re

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics as rly_metrics

from immorl_jax import aggregate, metrics

TIGHT = {"rtol": 1e-12, "atol": 1e-15}
SEED = 3


def _fixture():
    """Two methods' (15 runs x 10 preferences) cell scores, with ties within and across them."""
    rng = np.random.default_rng(20)
    x = np.clip(rng.normal(0.6, 0.3, (15, 10)), -0.2, 1.0)  # clipping at 1 makes ties at the top
    y = np.clip(rng.normal(0.5, 0.3, (15, 10)), -0.2, 1.0)
    x[3, 2] = y[4, 2]  # a tie across methods
    y[:, 7] = x[:, 7]  # a column where the two are the same (rliable's 0.5 branch)
    return x, y


X, Y = _fixture()


# ----- against rliable ----------------------------------------------------------------------

def test_point_aggregates_equal_rliable():
    for s in (X, Y):
        np.testing.assert_allclose(aggregate.iqm(s), rly_metrics.aggregate_iqm(s), **TIGHT)
        np.testing.assert_allclose(aggregate.mean(s), rly_metrics.aggregate_mean(s), **TIGHT)
        for gamma in (1.0, 0.5):
            np.testing.assert_allclose(aggregate.optimality_gap(s, gamma),
                                       rly_metrics.aggregate_optimality_gap(s, gamma), **TIGHT)
    np.testing.assert_allclose(aggregate.probability_of_improvement(X, Y),
                               rly_metrics.probability_of_improvement(X, Y), **TIGHT)
    np.testing.assert_allclose(aggregate.probability_of_improvement(Y, X),
                               rly_metrics.probability_of_improvement(Y, X), **TIGHT)
    # Different run counts are allowed, as in rliable.
    np.testing.assert_allclose(aggregate.probability_of_improvement(X[:9], Y),
                               rly_metrics.probability_of_improvement(X[:9], Y), **TIGHT)


@pytest.mark.parametrize("name, func", [("iqm", rly_metrics.aggregate_iqm), ("mean", rly_metrics.aggregate_mean),
                                        ("optimality_gap", rly_metrics.aggregate_optimality_gap)])
def test_stratified_bootstrap_interval_equals_rliable(name, func):
    ours = aggregate.stratified_bootstrap_ci(X, name, reps=2000, seed=SEED)
    np.random.seed(SEED)
    point, ci = rly.get_interval_estimates({"m": X}, lambda s: np.array([func(s)]), reps=2000)
    np.testing.assert_allclose(ours.estimate, point["m"][0], **TIGHT)
    np.testing.assert_allclose([ours.low, ours.high], ci["m"][:, 0], **TIGHT)
    assert ours.low < ours.estimate < ours.high


def test_stratified_bootstrap_at_another_confidence_and_seed_equals_rliable():
    ours = aggregate.stratified_bootstrap_ci(Y, aggregate.iqm, reps=500, confidence=0.8, seed=11)
    np.random.seed(11)
    _, ci = rly.get_interval_estimates({"m": Y}, lambda s: np.array([rly_metrics.aggregate_iqm(s)]), reps=500,
                                       confidence_interval_size=0.8)
    np.testing.assert_allclose([ours.low, ours.high], ci["m"][:, 0], **TIGHT)


def test_performance_profile_and_its_interval_equal_rliable():
    taus = np.linspace(-0.2, 1.0, 13)  # includes 1.0, where the clipped cells sit exactly
    ours = aggregate.performance_profile_ci(X, taus, reps=2000, seed=SEED)
    np.random.seed(SEED)
    profiles, cis = rly.create_performance_profile({"m": X}, taus, reps=2000)
    np.testing.assert_allclose(aggregate.performance_profile(X, taus), profiles["m"], **TIGHT)
    np.testing.assert_allclose(ours.estimate, profiles["m"], **TIGHT)
    np.testing.assert_allclose(ours.low, cis["m"][0], **TIGHT)
    np.testing.assert_allclose(ours.high, cis["m"][1], **TIGHT)


def test_the_profile_interval_at_unsorted_and_repeated_taus_equals_rliable():
    # the interval counts cells against the taus sorted; each tau's column is put back in place
    taus = np.array([0.5, -0.1, 1.0, 0.5, 0.0, 2.0, -3.0])
    ours = aggregate.performance_profile_ci(X, taus, reps=700, confidence=0.9, seed=3)
    np.random.seed(3)
    profiles, cis = rly.create_performance_profile({"m": X}, taus, reps=700, confidence_interval_size=0.9)
    np.testing.assert_allclose(ours.estimate, profiles["m"], **TIGHT)
    np.testing.assert_allclose(ours.low, cis["m"][0], **TIGHT)
    np.testing.assert_allclose(ours.high, cis["m"][1], **TIGHT)


def test_probability_of_improvement_interval_equals_rliable():
    # rliable's Mann-Whitney per rep is slow (~10 ms); 300 reps check the same draws as 2000.
    ours = aggregate.probability_of_improvement_ci(X, Y, reps=300, seed=SEED)
    np.random.seed(SEED)
    point, ci = rly.get_interval_estimates({"xy": [X, Y]}, rly_metrics.probability_of_improvement, reps=300)
    np.testing.assert_allclose(ours.estimate, point["xy"], **TIGHT)
    np.testing.assert_allclose([ours.low, ours.high], ci["xy"][:, 0], **TIGHT)


def test_bootstrap_leaves_the_global_generator_alone_and_is_reproducible():
    np.random.seed(5)
    before = np.random.get_state()[1].copy()
    a = aggregate.stratified_bootstrap_ci(X, "iqm", reps=50, seed=1)
    assert np.array_equal(np.random.get_state()[1], before)
    assert aggregate.stratified_bootstrap_ci(X, "iqm", reps=50, seed=1) == a
    assert aggregate.stratified_bootstrap_ci(X, "iqm", reps=50, seed=2) != a


def test_resampling_is_stratified_by_preference_column():
    # Column j of every resample holds only column j's values (runs are redrawn within a column).
    x = np.arange(12.0).reshape(4, 3)

    def stays_in_column(s):
        return float(all(np.isin(s[:, j], x[:, j]).all() for j in range(x.shape[1])))

    assert aggregate.stratified_bootstrap_ci(x, stays_in_column, reps=200).low == 1.0


# ----- by hand ------------------------------------------------------------------------------

def test_point_aggregates_by_hand():
    # Cells 1..8: drop the lowest 2 and the highest 2, mean of 3, 4, 5, 6 = 4.5.
    assert aggregate.iqm(np.arange(1.0, 9.0).reshape(4, 2)) == pytest.approx(4.5)
    # Shortfalls below 1 of 0.5, 1.2, 0.8, 1.0: 0.5, 0, 0.2, 0 -> mean 0.175.
    s = np.array([[0.5, 1.2], [0.8, 1.0]])
    assert aggregate.optimality_gap(s) == pytest.approx(0.175)
    assert aggregate.mean(s) == pytest.approx(0.875)
    # Strictly above tau: cells 0, 0.5, 1, 0.5 -> above 0: 3/4, above 0.5: 1/4, above 1: 0.
    np.testing.assert_allclose(aggregate.performance_profile([[0.0, 0.5], [1.0, 0.5]], [0.0, 0.5, 1.0]),
                               [0.75, 0.25, 0.0])
    # Pairs (x, y): (1, 2) no, (1, 3) no, (3, 2) yes, (3, 3) a tie, half -> 1.5 / 4.
    assert aggregate.probability_of_improvement([[1.0], [3.0]], [[2.0], [3.0]]) == pytest.approx(0.375)
    assert aggregate.probability_of_improvement(X, X) == pytest.approx(0.5)


B = np.array([0.5, 0.4, 0.6, 0.3, 0.7])
D = np.array([0.01, 0.03, -0.01, 0.02, 0.00])


def test_tost_by_hand():
    # d = 0.01, 0.03, -0.01, 0.02, 0.00: mean 0.01; squared deviations 0, 4, 4, 1, 1 (x 1e-4)
    # sum to 1e-3, so var = 2.5e-4, se = sqrt(2.5e-4 / 5) = 0.01 / sqrt(2); 4 degrees of freedom.
    # Student's t with 4 d.o.f. has F(t) = 1/2 + (3/4) u (1 - u^2 / 3), u = t / sqrt(4 + t^2).
    def cdf4(t):
        u = t / np.sqrt(4.0 + t * t)
        return 0.5 + 0.75 * u * (1.0 - u * u / 3.0)

    # margin 0.05: t_lower = 0.06 / se = 6 sqrt(2), p_lower = 1/2 - 117 sqrt(2) / (76 sqrt(19))
    # = 0.000528; t_upper = -0.04 / se = -4 sqrt(2), p_upper = 1/2 - 19 sqrt(2) / 54 = 0.002406.
    r = metrics.tost_paired(B + D, B, margin=0.05)
    assert r["n"] == 5 and r["mean_difference"] == pytest.approx(0.01)
    assert r["t_lower"] == pytest.approx(6 * np.sqrt(2)) and r["t_upper"] == pytest.approx(-4 * np.sqrt(2))
    assert r["p_lower"] == pytest.approx(0.5 - 117 * np.sqrt(2) / (76 * np.sqrt(19)), rel=1e-9)
    assert r["p_upper"] == pytest.approx(0.5 - 19 * np.sqrt(2) / 54, rel=1e-9)
    assert r["p_lower"] == pytest.approx(1 - cdf4(6 * np.sqrt(2)), rel=1e-9)
    assert r["p"] == r["p_upper"] and r["equivalent"]
    # The 90 % interval: 0.01 +- t_{0.95, 4} se = 0.01 +- 2.131847 * 0.00707107 = 0.01 +- 0.015075.
    assert r["confidence"] == pytest.approx(0.9)
    np.testing.assert_allclose(r["ci"], [0.01 - 2.1318468 * 0.01 / np.sqrt(2), 0.01 + 2.1318468 * 0.01 / np.sqrt(2)],
                               rtol=1e-7)
    assert -0.05 < r["ci"][0] and r["ci"][1] < 0.05
    # margin 0.02: t_upper = -0.01 / se = -sqrt(2), p_upper = 1/2 - 2 / (3 sqrt(3)) = 0.1151: the
    # upper null stands; t_lower = 3 sqrt(2), p_lower = 1/2 - 18 / (11 sqrt(11)) = 0.0066.
    r = metrics.tost_paired(B + D, B, margin=0.02)
    assert r["p_upper"] == pytest.approx(0.5 - 2 / (3 * np.sqrt(3)), rel=1e-9)
    assert r["p_lower"] == pytest.approx(0.5 - 18 / (11 * np.sqrt(11)), rel=1e-9)
    assert r["p"] == r["p_upper"] and not r["equivalent"]
    assert r["ci"][1] > 0.02  # p >= alpha exactly when the 90 % interval leaves the margin
    # (runs, T) inputs are reduced to each run's mean first.
    r2 = metrics.tost_paired(np.stack([B + D + 0.1, B + D - 0.1], 1), np.stack([B, B], 1), margin=0.02)
    assert r2["p"] == pytest.approx(r["p"], rel=1e-9)


def test_tost_matches_statsmodels():
    weightstats = pytest.importorskip("statsmodels.stats.weightstats")
    rng = np.random.default_rng(1)
    a, b = rng.normal(0.3, 0.1, 15), rng.normal(0.3, 0.1, 15)
    p, lower, upper = weightstats.ttost_paired(a, b, -0.05, 0.05)
    r = metrics.tost_paired(a, b, 0.05)
    assert r["p"] == pytest.approx(p, rel=1e-9)
    assert r["p_lower"] == pytest.approx(lower[1], rel=1e-9) and r["p_upper"] == pytest.approx(upper[1], rel=1e-9)


def test_tost_with_zero_variance():
    # Every difference 0.125 (exact in binary): the mean is known exactly.
    b = np.full(5, 0.25)
    r = metrics.tost_paired(b + 0.125, b, margin=0.25)
    assert r["ci"] == [0.125, 0.125] and r["p_lower"] == 0.0 and r["p_upper"] == 0.0 and r["equivalent"]
    # On the margin itself: mean >= margin is not rejected.
    r = metrics.tost_paired(b + 0.25, b, margin=0.25)
    assert r["p_upper"] == 1.0 and r["p_lower"] == 0.0 and not r["equivalent"]
    r = metrics.tost_paired(b - 0.5, b, margin=0.25)
    assert r["p_lower"] == 1.0 and r["p_upper"] == 0.0 and not r["equivalent"]
    assert metrics.tost_paired(b, b, margin=0.25)["equivalent"]


def test_tost_and_t_interval_agree_with_their_intervals_and_the_t_test():
    # equivalent <=> the 90 % interval inside (-margin, margin); the 95 % interval excludes 0 <=>
    # the two-sided paired t-test's p < 0.05: on samples spread across both boundaries.
    rng = np.random.default_rng(2)
    for _ in range(60):
        b = rng.normal(0.5, 0.1, 8)
        a = b + rng.normal(rng.uniform(-0.08, 0.08), rng.uniform(0.005, 0.08), 8)
        r = metrics.tost_paired(a, b, 0.05)
        assert r["equivalent"] == (-0.05 < r["ci"][0] and r["ci"][1] < 0.05)
        lo, hi = metrics.paired_t_interval(a, b)
        assert (lo > 0 or hi < 0) == (metrics.paired_test(a, b, n_boot=1)["p_t"] < 0.05)


def test_verdict_one_case_per_word():
    up = np.array([0.10, 0.12, 0.09, 0.11, 0.08])
    assert metrics.verdict(B + up, B, margin=0.05) == "better"
    assert metrics.verdict(B - up, B, margin=0.05) == "worse"
    # D's 95 % interval, 0.01 +- 2.776445 * 0.00707107 = [-0.0096, 0.0296], holds 0: not better.
    assert metrics.verdict(B + D, B, margin=0.05) == "equivalent"
    assert metrics.verdict(B + D, B, margin=0.02) == "inconclusive"
    lo, hi = metrics.paired_t_interval(B + D, B)
    assert lo == pytest.approx(0.01 - 2.7764451 * 0.01 / np.sqrt(2), rel=1e-7) and hi > 0
    # Better / worse agree with the paired t-test's p-value.
    assert metrics.paired_test(B + up, B)["p_t"] < 0.05 and metrics.paired_test(B + D, B)["p_t"] >= 0.05
    # Zero variance: a constant gain is better, no difference at all is equivalent.
    b = np.full(5, 0.25)
    assert metrics.verdict(b + 0.125, b, margin=0.25) == "better"
    assert metrics.verdict(b - 0.125, b, margin=0.25) == "worse"
    assert metrics.verdict(b, b, margin=0.25) == "equivalent"
    assert set(metrics.VERDICTS) == {"better", "worse", "equivalent", "inconclusive"}


def test_utility_losses_by_hand():
    weights = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    cs = np.array([[1.0, 0.0], [0.0, 1.0]])  # best utilities per weight: 1, 0.5, 1
    # One point (0.5, 0.5): utilities 0.5, 0.5, 0.5 -> losses 0.5, 0, 0.5.
    assert metrics.expected_utility_loss([[0.5, 0.5]], cs, weights) == pytest.approx(1 / 3)
    assert metrics.maximum_utility_loss([[0.5, 0.5]], cs, weights) == pytest.approx(0.5)
    # (1, 0) and (0.2, 0.6): utilities 1, max(0.5, 0.4) = 0.5, 0.6 -> losses 0, 0, 0.4.
    values = [[1.0, 0.0], [0.2, 0.6]]
    assert metrics.expected_utility_loss(values, cs, weights) == pytest.approx(0.4 / 3)
    assert metrics.maximum_utility_loss(values, cs, weights) == pytest.approx(0.4)
    # Holding the coverage set itself loses nothing.
    assert metrics.expected_utility_loss(cs, cs, weights) == 0.0
    assert metrics.maximum_utility_loss(cs, cs, weights) == 0.0


# ----- bad inputs ---------------------------------------------------------------------------

NAN = np.array([[0.1, np.nan], [0.2, 0.3]])


@pytest.mark.parametrize("call, field", [
    (lambda: aggregate.iqm(NAN), "scores"),
    (lambda: aggregate.iqm([0.1, 0.2]), "scores"),
    (lambda: aggregate.mean(np.zeros((0, 3))), "scores"),
    (lambda: aggregate.optimality_gap(X, gamma=np.nan), "gamma"),
    (lambda: aggregate.stratified_bootstrap_ci(NAN, "iqm"), "scores"),
    (lambda: aggregate.stratified_bootstrap_ci(X, "iqr"), "aggregate"),
    (lambda: aggregate.stratified_bootstrap_ci(X, 3), "aggregate"),
    (lambda: aggregate.stratified_bootstrap_ci(X, lambda s: np.nan), "aggregate"),
    (lambda: aggregate.stratified_bootstrap_ci(X, "iqm", reps=0), "reps"),
    (lambda: aggregate.stratified_bootstrap_ci(X, "iqm", confidence=1.0), "confidence"),
    (lambda: aggregate.stratified_bootstrap_ci(X, "iqm", seed=-1), "seed"),
    (lambda: aggregate.performance_profile(X, [0.5, np.nan]), "taus"),
    (lambda: aggregate.performance_profile(X, []), "taus"),
    (lambda: aggregate.probability_of_improvement(X, Y[:, :9]), "x and y"),
    (lambda: aggregate.probability_of_improvement(X, NAN), "y"),
    (lambda: aggregate.probability_of_improvement_ci(NAN, Y), "x"),
    (lambda: metrics.tost_paired(B, B[:4], 0.05), "a and b"),
    (lambda: metrics.tost_paired(B[:1], B[:1], 0.05), "a and b"),
    (lambda: metrics.tost_paired(np.where(B > 0.6, np.nan, B), B, 0.05), "a and b"),
    (lambda: metrics.tost_paired(B + D, B, 0.0), "margin"),
    (lambda: metrics.tost_paired(B + D, B, 0.05, alpha=0.5), "alpha"),
    (lambda: metrics.verdict(B + D, B, -0.05), "margin"),
    (lambda: metrics.verdict(B + D, B[::-1][:3], 0.05), "a and b"),
    (lambda: metrics.expected_utility_loss([[0.5, np.nan]], [[1.0, 0.0]], [[0.5, 0.5]]), "values"),
    (lambda: metrics.expected_utility_loss([[0.5, 0.5]], [[1.0, np.inf]], [[0.5, 0.5]]), "coverage_set"),
    (lambda: metrics.expected_utility_loss([[0.5, 0.5]], [[1.0, 0.0]], [[0.6, 0.6]]), "weights"),
    (lambda: metrics.maximum_utility_loss([[0.5, 0.5]], [[1.0, 0.0]], [[-0.5, 1.5]]), "weights"),
    (lambda: metrics.maximum_utility_loss([[0.5, 0.5, 0.0]], [[1.0, 0.0]], [[0.5, 0.5]]), "values"),
    (lambda: metrics.maximum_utility_loss([[0.5, 0.5]], [[1.0, 0.0]], [[0.2, 0.3, 0.5]]), "weights"),
    (lambda: metrics.maximum_utility_loss([0.5, 0.5], [[1.0, 0.0]], [[0.5, 0.5]]), "values"),
])
def test_bad_inputs_name_the_argument(call, field):
    with pytest.raises(ValueError, match=rf"^{re.escape(field)}\b"):  # the message starts with it
        call()
