"""The statistics the verdicts come from (SPEC 7): paired tests, the cell scores between a random
walk (0) and the oracle (1), their aggregates and utility losses, and the comparison of one
(env, condition)'s methods. Expected values by hand calculation (stated at each test), or from
``immorl_jax.aggregate``, which tests/test_aggregate.py checks against rliable; none comes from
the code under test."""

import math

import numpy as np
import pytest

from immorl_jax import aggregate, metrics
from immorl_jax.experiments import compare


def test_paired_test_by_hand():
    a = np.array([3.0, 5.0, 4.0, 8.0, 6.0])
    b = np.array([1.0, 2.0, 2.0, 4.0, 5.0])
    t = metrics.paired_test(a, b)
    d = a - b  # 2, 3, 2, 4, 1: mean 2.4, sample std sqrt(1.3)
    assert t["n"] == 5
    assert t["mean_difference"] == pytest.approx(2.4)
    # paired t = 2.4 / (sqrt(1.3) / sqrt(5)) = 4.7068 on 4 degrees of freedom; two-sided p from the
    # t distribution's tail, written out: p = I_{4/(4+t^2)}(2, 1/2) = 1 - t (6 + t^2) / (4 + t^2)^1.5
    tv = 2.4 / (math.sqrt(1.3) / math.sqrt(5))
    assert t["p_t"] == pytest.approx(1 - tv * (6 + tv**2) / (4 + tv**2) ** 1.5, rel=1e-9)
    # Wilcoxon, exact: all five differences positive (ranks of 2, 3, 2, 4, 1 with ties), W- = 0;
    # with the tie the exact null is not the textbook one, so check the untied case below.
    assert 0 < t["p_wilcoxon"] < 0.1
    lo, hi = t["ci95"]
    assert d.min() <= lo <= 2.4 <= hi <= d.max()


def test_wilcoxon_exact_and_degenerate_cases():
    # Differences 1..5, all positive, no ties: exact two-sided p = 2 / 2^5 (only the all-plus
    # sign pattern is as extreme, and its mirror).
    t = metrics.paired_test(np.arange(1.0, 6.0) + 10.0, np.full(5, 10.0))
    assert t["p_wilcoxon"] == pytest.approx(2 / 32)
    # Identical samples: no difference at all, both p-values 1, the interval [0, 0].
    same = metrics.paired_test([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert (same["p_t"], same["p_wilcoxon"], same["ci95"], same["mean_difference"]) == (1.0, 1.0, [0.0, 0.0], 0.0)
    # A constant non-zero difference: certainly different (t is infinite), the interval a point.
    const = metrics.paired_test([2.0, 3.0, 4.0, 5.0], [1.0, 2.0, 3.0, 4.0])
    assert const["p_t"] == 0.0 and const["ci95"] == [1.0, 1.0]
    # The bootstrap is seeded: the same inputs give the same interval.
    assert metrics.paired_test([1.0, 4.0, 2.0], [0.0, 1.0, 1.5]) == metrics.paired_test([1.0, 4.0, 2.0], [0.0, 1.0, 1.5])


@pytest.mark.parametrize("a, b, match", [
    ([1.0], [2.0], "length >= 2"),
    ([1.0, 2.0], [1.0, 2.0, 3.0], "same length"),
    ([1.0, float("nan")], [1.0, 2.0], "finite"),
])
def test_paired_test_refuses_bad_samples(a, b, match):
    with pytest.raises(ValueError, match=match):
        metrics.paired_test(a, b)


# DST's bounds (SPEC 2): at w = (0.5, 0.5) the return range is 0.5 * (-1 + 124) - 0.5 * (-100 + 0)
# = 111.5, at w = (0.2, 0.8) it is 0.2 * (-1 + 100) + 0.8 * 124 = 119.
PREFS = [[0.5, 0.5], [0.2, 0.8]]
BOUNDS = [[-100.0, 0.0], [-1.0, 124.0]]


def result(method, zero, best, rand, adapted=None, condition="stationary", extra=None):
    """A hand-made result of the jobs schema (only the fields compare reads): zero-shot values
    ``zero`` against ``best`` (the oracle) and ``rand`` (the random walk), all (runs, T); with
    ``adapted = (value, oracle, random)`` the adapted measure too (else none: an older file)."""
    zero = np.asarray(zero, float)
    r = {
        "env": "dst", "condition": condition, "seeds": zero.shape[0], "key": 0, "method": method,
        "test_preferences": PREFS, "objective_bounds": BOUNDS,
        "per_preference_zero_shot": zero.tolist(), "per_preference_median": zero.tolist(),
        "metrics": {"zero_shot": zero.sum(1).tolist(), **(extra or {})},
        "oracle": {"zero_shot": best, "adaptation": best, "zero_shot_sum": np.sum(best, 1).tolist(),
                   "adaptation_sum": np.sum(best, 1).tolist()},
        "random": {"zero_shot": rand, "zero_shot_sum": np.sum(rand, 1).tolist()},
    }
    if adapted is not None:
        value, a_best, a_rand = adapted
        r["adapted"] = {"value": value}
        r["oracle"]["adapted"], r["random"]["adapted"] = a_best, a_rand
    return r


def test_the_cell_score_by_hand():
    # Run 0: (5 - 1) / (9 - 1) = 0.5 and (2 - 2) / (4 - 2) = 0.
    # Run 1: (3 - 1) / (3 - 1) = 1 (the optimum) and (-4 - 1) / (6 - 1) = -1 (below the random
    # walk by a whole gap: no floor, no clipping).
    # The run scores are the ratios of the sums (SPEC 7; they were the cells' means, 0.25 and 0,
    # until the verdicts moved to the run score): run 0 ((5 + 2) - (1 + 2)) / ((9 + 4) - (1 + 2))
    # = 4 / 10, run 1 ((3 - 4) - (1 + 1)) / ((3 + 6) - (1 + 1)) = -3 / 7.
    r = result("ols", [[5.0, 2.0], [3.0, -4.0]], [[9.0, 4.0], [3.0, 6.0]], [[1.0, 2.0], [1.0, 1.0]],
               adapted=([[9.0, 3.0], [2.0, 1.0]], [[9.0, 4.0], [3.0, 6.0]], [[1.0, 2.0], [1.0, 1.0]]))
    np.testing.assert_allclose(compare.cell_scores(r, "zero_shot"), [[0.5, 0.0], [1.0, -1.0]])
    # adapted, same references: (9-1)/8 = 1, (3-2)/2 = 0.5; (2-1)/2 = 0.5, (1-1)/5 = 0; run
    # scores (12 - 3) / 10 and (3 - 2) / 7
    np.testing.assert_allclose(compare.cell_scores(r, "adapted"), [[1.0, 0.5], [0.5, 0.0]])
    s = compare.scores(r)
    assert s["zero_shot_score"] == pytest.approx([0.4, -3 / 7])
    assert s["adaptation_score"] == pytest.approx([0.9, 1 / 7])
    # the relative gaps (oracle - random) / return range: 8 / 111.5, 2 / 119; 2 / 111.5, 5 / 119
    np.testing.assert_allclose(compare.relative_gaps(r, "zero_shot"), [[8 / 111.5, 2 / 119], [2 / 111.5, 5 / 119]])


def test_the_random_walk_scores_0_and_the_oracle_1():
    best, rand = [[9.0, 4.0], [3.0, 6.0]], [[1.0, 2.0], [-2.0, 1.0]]
    random_like = result("null", rand, best, rand, adapted=(rand, best, rand))  # a null that walks at random
    optimal = result("oracle-like", best, best, rand, adapted=(best, best, rand))
    for measure in compare.MEASURES:
        np.testing.assert_array_equal(compare.cell_scores(random_like, measure), np.zeros((2, 2)))
        np.testing.assert_array_equal(compare.cell_scores(optimal, measure), np.ones((2, 2)))
    assert compare.scores(random_like) == {"zero_shot_score": [0.0, 0.0], "adaptation_score": [0.0, 0.0]}
    assert compare.scores(optimal) == {"zero_shot_score": [1.0, 1.0], "adaptation_score": [1.0, 1.0]}


def test_a_result_without_the_adapted_values_has_none_adapted_scores():
    r = result("ols", [[5.0, 2.0], [3.0, 6.0]], [[9.0, 4.0], [3.0, 6.0]], [[1.0, 2.0], [1.0, 1.0]])
    assert compare.cell_scores(r, "adapted") is None and compare.measure_values(r, "adapted") is None
    s = compare.scores(r)
    assert s["adaptation_score"] == [None, None]
    assert s["zero_shot_score"] == pytest.approx([0.4, 1.0])  # (7 - 3) / (13 - 3), (9 - 2) / (9 - 2)
    # no random reference at all (a file from before it): no zero-shot scores either
    del r["random"]
    assert compare.scores(r) == {"zero_shot_score": [None, None], "adaptation_score": [None, None]}


def test_a_degenerate_denominator_is_nan_counted_and_left_out():
    # Three runs, three preferences (the third w = (0.5, 0.5) again: range 111.5). Run 1's second
    # cell has oracle == random: NaN. Run 2's third has a gap of about 1e-8 x 111.5 (above the
    # guard's 1e-9): scored, however large, since no floor applies: (2 - 1) / gap, the gap as
    # float64 holds 1 + 1.115e-6 minus 1.
    prefs = PREFS + [[0.5, 0.5]]
    tiny = (1.0 + 1e-8 * 111.5) - 1.0
    best = [[9.0, 4.0, 5.0], [9.0, 3.0, 5.0], [9.0, 4.0, 1.0 + tiny]]
    rand = [[1.0, 2.0, 1.0], [1.0, 3.0, 1.0], [1.0, 2.0, 1.0]]
    zero = [[5.0, 3.0, 3.0], [9.0, 3.0, 5.0], [1.0, 4.0, 2.0]]
    r = {**result("ols", zero, best, rand), "test_preferences": prefs}
    cells = compare.cell_scores(r, "zero_shot")
    by_hand = np.array([[0.5, 0.5, 0.5], [1.0, np.nan, 1.0], [0.0, 1.0, 1.0 / tiny]])
    np.testing.assert_allclose(cells, by_hand, equal_nan=True)
    # the run scores, ratios of sums: run 0 (11 - 4) / (18 - 4); run 1 leaves the degenerate cell
    # out of both sums, (14 - 2) / (14 - 2); run 2's tiny gap cannot blow its score up, as it
    # did a mean of cells ((1 + 1 / tiny) / 3, about 3e5): (7 - 4) / (14 + tiny - 4)
    assert compare.scores(r)["zero_shot_score"] == pytest.approx([0.5, 1.0, 3.0 / (10.0 + tiny)])
    agg = compare.aggregates(cells, reps=200)
    # the aggregates need whole preference columns: the second column (3 cells) is left out
    kept = by_hand[:, [0, 2]]
    assert (agg["degenerate"], agg["left_out"], agg["cells"]) == (1, 3, 6)
    assert agg["iqm"] == aggregate.iqm(kept) and agg["mean"] == aggregate.mean(kept)
    assert agg["outside"] == 1 and agg["below_zero"] == 0  # the huge cell; none below 0
    # a whole column of degenerate cells everywhere: nothing to aggregate
    assert compare.aggregates(np.full((2, 1), np.nan)) is None


def test_the_aggregates_are_the_aggregate_modules():
    # by hand: two cells below 0 (-2.0, -0.2), two outside [-1.5, 1.5] (-2.0, 1.7)
    cells = np.array([[-2.0, 0.1, 0.5], [0.3, 1.7, 0.9], [-0.2, 0.4, 1.0], [0.6, 0.8, 0.2]])
    agg = compare.aggregates(cells, reps=300, seed=4)
    ci = aggregate.stratified_bootstrap_ci(cells, "iqm", reps=300, seed=4)
    assert (agg["iqm"], agg["iqm_ci"]) == (ci.estimate, [ci.low, ci.high])
    assert agg["mean"] == aggregate.mean(cells) and agg["optimality_gap"] == aggregate.optimality_gap(cells)
    assert agg["below_zero"] == 2 and agg["outside"] == 2
    assert (agg["cells"], agg["degenerate"], agg["left_out"]) == (12, 0, 0)
    # the IQM by hand: sorted, -2, -0.2, 0.1 | 0.2, 0.3, 0.4, 0.5, 0.6, 0.8 | 0.9, 1.0, 1.7; the
    # mean of the middle 6 is 2.8 / 6
    assert agg["iqm"] == pytest.approx(2.8 / 6)
    other = np.array([[0.0, 0.1, 0.4], [0.2, 0.3, 0.5], [0.1, 0.2, 0.6], [0.3, 0.0, 0.1]])
    poi = compare.improvement(cells, other, reps=300, seed=4)
    assert tuple(poi) == tuple(aggregate.probability_of_improvement_ci(cells, other, reps=300, seed=4))


def test_the_utility_losses_by_hand():
    # Coverage set {(0, 10), (10, 0)}; the method holds only (0, 10) at both preferences. Over
    # the 11 weights (a, 1 - a), a = 0, 0.1, ..., 1, the loss is max(10a, 10(1 - a)) - 10(1 - a) =
    # max(0, 20a - 10): 0 up to a = 0.5, then 2, 4, 6, 8, 10. Mean 30 / 11, maximum 10. A second
    # run holding both points loses nothing.
    r = result("ols", [[0.0, 0.0]] * 2, [[1.0, 1.0]] * 2, [[0.0, 0.0]] * 2)
    r["coverage_set"] = [[[0.0, 10.0], [10.0, 0.0]]] * 2
    r["records"] = {"test": {"zero_shot_vector": [[[0.0, 10.0], [0.0, 10.0]], [[0.0, 10.0], [10.0, 0.0]]]}}
    loss = compare.utility_losses(r)
    assert loss["expected"] == pytest.approx([30 / 11, 0.0]) and loss["maximum"] == pytest.approx([10.0, 0.0])
    # non-stationary: the layout moves, no one coverage set is exact; and no set recorded
    assert compare.utility_losses({**r, "condition": "non-stationary"}) is None
    assert compare.utility_losses({**r, "coverage_set": None}) is None


def test_compare_scores_and_pairs_by_hand():
    best, rand = [[10.0, 10.0]] * 3, [[0.0, 0.0]] * 3
    null = result("null", [[0.0, 0.0]] * 3, best, rand)
    im = result("im-morl", [[5.0, 10.0], [10.0, 10.0], [0.0, 5.0]], best, rand)
    ols = result("ols", [[0.0, 0.0], [5.0, 5.0], [0.0, 0.0]], best, rand)
    out = compare.compare({"ols": ols, "null": null, "im-morl": im})
    # zero-shot score per run: (sum of z - 0) / (20 - 0): 0.75, 1.0, 0.25
    assert out["scores"]["im-morl"]["zero_shot_score"] == pytest.approx([0.75, 1.0, 0.25])
    assert out["scores"]["im-morl"]["adaptation_score"] == [None] * 3  # no adapted values here
    assert out["scores"]["null"]["zero_shot_score"] == [0.0, 0.0, 0.0]
    # pairs: the proposed method first, then baselines, the reference row last
    pairs = out["paired_tests"]["zero_shot_score"]
    assert list(pairs) == ["im-morl vs ols", "im-morl vs null", "ols vs null"]
    # im - ols on the zero-shot score: 0.75 - 0, 1.0 - 0.5, 0.25 - 0 -> mean 0.5
    assert pairs["im-morl vs ols"]["mean_difference"] == pytest.approx(0.5)
    assert "adaptation_score" not in out["paired_tests"]
    assert out["oracle"]["zero_shot"] == [20.0, 20.0, 20.0]


def test_compare_refuses_results_of_other_runs():
    best = [[10.0, 10.0]] * 2
    a = result("null", [[0.0, 0.0]] * 2, best, best)
    b = result("ols", [[1.0, 0.0]] * 2, best, best)
    b["key"] = 1
    with pytest.raises(ValueError, match="different runs"):
        compare.compare({"null": a, "ols": b})


def test_the_selection_gap_by_hand():
    # Two slots valued (-1, 10) and (-5, 50). Run 0 picks slot 1 at w = (0.5, 0.5): selected on
    # 0.5 * -5 + 0.5 * 50 = 22.5, did 5, gap (22.5 - 5) / (9 - 1) = 2.1875; at w = (0.2, 0.8) slot 0:
    # 0.2 * -1 + 0.8 * 10 = 7.8, did 2, (7.8 - 2) / (4 - 2) = 2.9. Run 1 did exactly what its
    # slots were valued at: gap 0.
    r = result("ols", [[5.0, 2.0], [22.5, 7.8]], [[9.0, 4.0], [30.0, 40.0]], [[1.0, 2.0], [0.0, 0.0]])
    r["records"] = {"held": {"value": [[[-1.0, 10.0], [-5.0, 50.0]]] * 2},
                    "test": {"source": [[1, 0], [1, 0]]}}
    np.testing.assert_allclose(compare.selection_gaps(r), [[2.1875, 2.9], [0.0, 0.0]])
    r["records"]["test"]["source"] = [[-1, 0], [1, 0]]  # a fresh table somewhere: no slot to compare
    assert compare.selection_gaps(r) is None
    assert compare.selection_gaps(result("null", [[1.0, 1.0]], [[2.0, 2.0]], [[0.0, 0.0]])) is None


def test_the_run_score_is_the_ratio_of_the_sums_by_hand():
    # Two runs, three preferences. Run 0 loops at its second preference, a time-heavy one whose
    # oracle - random gap is 2 reward units: its cell scores (-50 - 0) / 2 = -25, and the mean of
    # its cells (1 - 25 + 1) / 3 = -7.67 would be decided by that one cell; the ratio of the sums
    # weighs it by what it loses: (10 - 50 + 10 - 0) / (10 + 2 + 10 - 0) = -30 / 22.
    v = [[10.0, -50.0, 10.0], [5.0, 1.0, 5.0]]
    best = [[10.0, 2.0, 10.0], [10.0, 2.0, 10.0]]
    rand = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    ok = np.ones((2, 3), bool)
    assert compare.run_scores(v, best, rand, ok) == pytest.approx([-30 / 22, 11 / 22])
    # a cell left out (degenerate) is out of both sums; a run with none left has no score
    ok = np.array([[True, False, True], [False, False, False]])
    assert compare.run_scores(v, best, rand, ok) == [pytest.approx(1.0), None]
