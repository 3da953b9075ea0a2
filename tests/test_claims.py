"""The claims' verdicts (experiments.claims; SPEC 7): each comparison's word, the direction each
claim needs, and the margins. The per-run values are hand-made so that each word is decided by
arithmetic done here: the paired differences, their mean and standard deviation, and the t
quantiles t(0.95, 4) = 2.132 and t(0.975, 4) = 2.776 (tables of the t distribution)."""

import numpy as np
import pytest

from immorl_jax import metrics
from immorl_jax.experiments import claims

BASE = np.array([0.50, 0.40, 0.60, 0.55, 0.45])  # every method's hypervolume but for the differences

# paired differences (IM-MORL minus a baseline), 5 runs, and the word each gives at margin 0.05:
DIFFERENCES = {
    # mean 0, sd sqrt((1 + 1 + 4 + 4) / 4) x 1e-3 = 1.58e-3, se 7.07e-4: the 95 % interval
    # +-1.96e-3 holds 0 (not better / worse), the 90 % one +-1.51e-3 lies inside +-0.05
    "equivalent": np.array([1.0, -1.0, 2.0, -2.0, 0.0]) * 1e-3,
    # mean 0, sd sqrt((0.04 + 0.04 + 0.01 + 0.01) / 4) = 0.158, se 0.0707: the 95 % interval
    # +-0.196 holds 0, the 90 % one +-0.151 reaches past +-0.05
    "inconclusive": np.array([0.2, -0.2, 0.1, -0.1, 0.0]),
    # mean 0.1, sd 0.0071, se 0.0032: the 95 % interval [0.091, 0.109] above 0
    "better": np.array([0.10, 0.11, 0.09, 0.10, 0.10]),
    "worse": -np.array([0.10, 0.11, 0.09, 0.10, 0.10]),
}


def _result(method, condition, values, **extra):
    return {"env": "dst", "method": method, "condition": condition, "seeds": len(values), "key": 0,
            "test_preferences": [[0.5, 0.5]], "metrics": {"hypervolume": list(map(float, values))}, **extra}


def _runs(condition, ols, tlo):
    """IM-MORL's hypervolume = BASE + DIFFERENCES[ols] against OLS (BASE), and the same against
    TLO with DIFFERENCES[tlo] (TLO = IM-MORL - that difference)."""
    im = BASE + DIFFERENCES[ols]
    return {("dst", "im-morl", condition): _result("im-morl", condition, im),
            ("dst", "ols", condition): _result("ols", condition, BASE),
            ("dst", "tlo", condition): _result("tlo", condition, im - DIFFERENCES[tlo])}


@pytest.mark.parametrize("word", list(DIFFERENCES))
def test_each_word_from_hand_made_differences(word):
    d = DIFFERENCES[word]
    assert metrics.verdict(BASE + d, BASE, 0.05) == word
    # the hand calculation of the intervals above, checked against the t quantiles
    se = d.std(ddof=1) / np.sqrt(5)
    lo95, hi95 = d.mean() - 2.776 * se, d.mean() + 2.776 * se
    lo90, hi90 = d.mean() - 2.132 * se, d.mean() + 2.132 * se
    expected = ("better" if lo95 > 0 else "worse" if hi95 < 0
                else "equivalent" if -0.05 < lo90 and hi90 < 0.05 else "inconclusive")
    assert expected == word


@pytest.mark.parametrize("direction, word", [(d, w) for d in claims.DIRECTIONS for w in metrics.VERDICTS])
def test_each_direction_needs_its_one_word(direction, word):
    # "above" holds iff "better", "below" iff "worse", "on par" iff "equivalent" (SPEC 7)
    want = {"above": "better", "below": "worse", "on par": "equivalent"}[direction]
    assert claims.holds(direction, word) == (word == want)


def test_holds_refuses_an_unknown_direction_or_word():
    with pytest.raises(ValueError, match="direction"):
        claims.holds("sideways", "better")
    with pytest.raises(ValueError, match="verdict"):
        claims.holds("above", "on par")


@pytest.mark.parametrize("ols, tlo, verdict, holds, decisive", [
    ("equivalent", "equivalent", "equivalent", True, None),  # on par with both
    ("equivalent", "inconclusive", "inconclusive", False, "tlo"),  # too noisy against TLO
    ("better", "equivalent", "better", False, "ols"),  # ahead of OLS: not "on par"
    ("worse", "worse", "worse", False, None),
])
def test_on_par_needs_equivalent_against_every_baseline(ols, tlo, verdict, holds, decisive):
    j = claims.judge(claims.BY_NAME["table-6"], _runs("stationary", ols, tlo), "dst")
    assert (j.verdict, j.holds, j.margin) == (verdict, holds, claims.HYPERVOLUME_MARGIN)
    assert {o: t["verdict"] for o, t in j.tests.items()} == {"ols": ols, "tlo": tlo}
    if decisive:  # the comparison that fails decides
        assert j.decisive == decisive
    assert j.tests["ols"]["mean_difference"] == pytest.approx(DIFFERENCES[ols].mean(), abs=1e-12)


@pytest.mark.parametrize("ols, tlo, verdict, holds", [
    ("better", "better", "better", True),
    ("better", "equivalent", "equivalent", False),  # equivalent to TLO is not ahead of it
    ("better", "inconclusive", "inconclusive", False),
    ("worse", "better", "worse", False),
])
def test_above_needs_better_against_every_baseline(ols, tlo, verdict, holds):
    j = claims.judge(claims.BY_NAME["table-8"], _runs("non-stationary", ols, tlo), "dst")
    assert (j.verdict, j.holds) == (verdict, holds)


def test_below_on_a_lower_is_better_metric_needs_better():
    # Table 4: the prediction error, margin 5 points. IM-MORL 10 points below RM-MORL on every
    # run (+-0.1): a lower error is "better", the claim's word; 10 points above is "worse"; the
    # same errors: "equivalent", not below.
    rm = np.array([30.0, 25.0, 40.0, 35.0, 28.0])
    jitter = np.array([0.1, -0.1, 0.0, 0.05, -0.05])

    def runs(gap):
        return {("dst", "im-morl", "stationary"): {**_result("im-morl", "stationary", []), "metrics": {
                    "prediction_error": list(rm + gap + jitter)}, "seeds": 5},
                ("dst", "rm-morl", "stationary"): {**_result("rm-morl", "stationary", []), "metrics": {
                    "prediction_error": list(rm)}, "seeds": 5}}

    below = claims.judge(claims.BY_NAME["table-4"], runs(-10.0), "dst")
    assert (below.verdict, below.holds, below.margin) == ("better", True, 5.0)
    assert below.effect["mean_difference"] == pytest.approx(-10.0, abs=0.2)  # still proposed minus other
    above = claims.judge(claims.BY_NAME["table-4"], runs(+10.0), "dst")
    assert (above.verdict, above.holds) == ("worse", False)
    same = claims.judge(claims.BY_NAME["table-4"], runs(0.0), "dst")
    assert (same.verdict, same.holds) == ("equivalent", False)


def test_the_margins():
    assert claims.margin("zero_shot_score", {}) == claims.margin("adaptation_score", {}) == 0.05
    assert claims.margin("hypervolume", {}) == 0.05 and claims.margin("prediction_error", {}) == 5.0
    # the sum of medians: 5 % of the runs' mean of oracle adaptation sum minus random zero-shot
    # sum, (100 - 0 + 120 - 20) / 2 = 100 -> 5
    r = {"oracle": {"adaptation_sum": [100.0, 120.0]}, "random": {"zero_shot_sum": [0.0, 20.0]}}
    assert claims.margin("sum_of_medians", r) == pytest.approx(5.0)
    # no random reference: the objective bounds' range of the sum, by hand for DST's bounds at
    # w = (0.5, 0.5): 0.5 (-1 + 124) - 0.5 (-100 + 0) = 111.5 -> 5.575
    old = {"oracle": {"adaptation_sum": [100.0]}, "random": None, "test_preferences": [[0.5, 0.5]],
           "objective_bounds": [[-100.0, 0.0], [-1.0, 124.0]]}
    assert claims.margin("sum_of_medians", old) == pytest.approx(0.05 * 111.5)
    assert claims.margin("expected_utility", r) is None
    for metric in ("sum_of_medians", "hypervolume", "prediction_error", "zero_shot_score"):
        assert "±" in claims.margin_words(metric)


def test_a_claim_on_scores_the_results_cannot_give_is_not_judged():
    # hypervolume-only results: no oracle, no random, no adapted values
    runs = _runs("stationary", "equivalent", "equivalent")
    assert claims.judge(claims.BY_NAME["tables-5-6 adapted"], runs, "dst") is None
    assert claims.judge(claims.BY_NAME["tables-5-6 zero-shot"], runs, "dst") is None
    assert claims.per_run(runs[("dst", "im-morl", "stationary")], "adaptation_score") == [None] * 5
