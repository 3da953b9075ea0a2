"""The statistics the verdicts come from (SPEC 7): paired tests, normalized scores, and the
comparison of one (env, condition)'s methods. Expected values by hand calculation (stated at
each test); none comes from the code under test."""

import math

import numpy as np
import pytest

from immorl_jax import metrics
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


def test_normalized_score_by_hand():
    # Two runs, two preferences. Run 0: (5-1)/(9-1) = 0.5 and (2-2)/(4-2) = 0 -> 0.25. Run 1:
    # the method at the oracle (1.0) at the first, and a preference where the oracle equals null
    # (nothing to learn there: left out) -> 1.0.
    method = [[5.0, 2.0], [3.0, 7.0]]
    null = [[1.0, 2.0], [1.0, 7.0]]
    oracle = [[9.0, 4.0], [3.0, 7.0]]
    np.testing.assert_allclose(metrics.normalized_score(method, null, oracle), [0.25, 1.0])
    # null itself scores 0, the oracle 1; a run with nothing scorable is NaN
    np.testing.assert_allclose(metrics.normalized_score(null, null, oracle), [0.0, 0.0])
    assert np.isnan(metrics.normalized_score([[1.0]], [[1.0]], [[1.0]])[0])
    with pytest.raises(ValueError, match="one shape"):
        metrics.normalized_score([[1.0, 2.0]], [[1.0]], [[1.0]])


def _result(method, zero, median, oracle_zero, oracle_adapt, extra=None):
    """A hand-made result of the jobs schema (only the fields compare reads)."""
    zero, median = np.asarray(zero, float), np.asarray(median, float)
    return {
        "env": "dst", "condition": "stationary", "seeds": zero.shape[0], "key": 0, "method": method,
        "test_preferences": [[0.5, 0.5], [0.2, 0.8]],
        "objective_bounds": [[-100.0, 0.0], [-1.0, 124.0]],  # DST's: return ranges 112.5 and 119
        "per_preference_zero_shot": zero.tolist(), "per_preference_median": median.tolist(),
        "metrics": {"zero_shot": zero.sum(1).tolist(), "sum_of_medians": median.sum(1).tolist(), **(extra or {})},
        "oracle": {"zero_shot": oracle_zero, "adaptation": oracle_adapt,
                   "zero_shot_sum": np.sum(oracle_zero, 1).tolist(), "adaptation_sum": np.sum(oracle_adapt, 1).tolist()},
    }


def test_compare_scores_and_pairs_by_hand():
    best = [[10.0, 10.0]] * 3
    null = _result("null", [[0.0, 0.0]] * 3, [[2.0, 2.0]] * 3, best, best)
    im = _result("im-morl", [[5.0, 10.0], [10.0, 10.0], [0.0, 5.0]], [[6.0, 6.0], [10.0, 10.0], [2.0, 2.0]], best, best)
    ols = _result("ols", [[0.0, 0.0], [5.0, 5.0], [0.0, 0.0]], [[2.0, 2.0], [2.0, 2.0], [2.0, 2.0]], best, best)
    out = compare.compare({"ols": ols, "null": null, "im-morl": im})
    # zero-shot score per run: mean over preferences of (z - 0) / (10 - 0): 0.75, 1.0, 0.25
    assert out["scores"]["im-morl"]["zero_shot_score"] == pytest.approx([0.75, 1.0, 0.25])
    # adaptation: (m - 2) / (10 - 2): 0.5, 1.0, 0.0
    assert out["scores"]["im-morl"]["adaptation_score"] == pytest.approx([0.5, 1.0, 0.0])
    assert out["scores"]["null"]["zero_shot_score"] == [0.0, 0.0, 0.0]
    # pairs: the proposed method first, then baselines, the reference row last
    pairs = out["paired_tests"]["zero_shot_score"]
    assert list(pairs) == ["im-morl vs ols", "im-morl vs null", "ols vs null"]
    # im - ols on the zero-shot score: 0.75 - 0, 1.0 - 0.5, 0.25 - 0 -> mean 0.5
    assert pairs["im-morl vs ols"]["mean_difference"] == pytest.approx(0.5)
    assert out["oracle"]["zero_shot"] == [20.0, 20.0, 20.0]


def test_compare_refuses_results_of_other_runs():
    best = [[10.0, 10.0]] * 2
    a = _result("null", [[0.0, 0.0]] * 2, [[0.0, 0.0]] * 2, best, best)
    b = _result("ols", [[1.0, 0.0]] * 2, [[0.0, 0.0]] * 2, best, best)
    b["key"] = 1
    with pytest.raises(ValueError, match="different runs"):
        compare.compare({"null": a, "ols": b})
