"""The paper's claims (section 6) as verdicts on paired results: the one place a verdict is
decided, for the report's Tables 4-8 and for the robustness study (``experiments.robustness``).

A claim compares the proposed method (role ``proposed``: IM-MORL) run by run with each method
of one role (its ``control``, RM-MORL, or the ``baseline`` s, OLS and TLO) on one per-run
metric in one condition. Each comparison gets one of SPEC 7's four words
(``metrics.verdict(proposed, other, margin)``, ``metrics.VERDICTS``):

- "better" / "worse": the paired 95 % t interval of the mean difference (proposed minus other)
  lies above / below 0; for a metric where lower is better (``LOWER_IS_BETTER``: the
  prediction error) the words are turned round, so "better" always means the proposed method
  did better (a lower error);
- "equivalent": else, the paired TOST within +-margin (its 90 % interval inside the margin);
- "inconclusive": neither.

A claim's direction needs one word from every comparison (``expected``): ``"above"`` holds iff
each is "better", ``"below"`` iff each is "worse" ("better" for a metric where lower is
better: Table 4's lower error), ``"on par"`` iff each is "equivalent"
(SPEC 7: a claim of "on par" needs "equivalent", not only "not significantly below").

Each claim is judged on the paper's own metric and on the cell scores (``experiments.compare``:
0 a random walk, 1 the oracle): zero-shot (the coverage set itself, which the paper's 250
episodes of continued learning can wash out) and adapted (the greedy value after them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from immorl_jax import methods, metrics
from immorl_jax.experiments import compare

ALPHA = 0.05  # the significance level of every verdict
DIRECTIONS = ("below", "above", "on par")
# The word each direction needs from every comparison (SPEC 7), for a metric where higher is
# better; where lower is better the words are of the method's quality (``expected``).
EXPECTED = {"above": "better", "below": "worse", "on par": "equivalent"}
# Metrics where a lower value is the better one: their verdicts compare other minus proposed,
# so "better" reads as better.
LOWER_IS_BETTER = frozenset({"prediction_error"})


def expected(direction: str, metric: str | None = None) -> str:
    """The word a claim of ``direction`` on ``metric`` needs from each comparison (SPEC 7):
    ``EXPECTED``, but "below" on a lower-is-better metric (a lower error) needs "better"."""
    if direction not in EXPECTED:
        raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    if metric in LOWER_IS_BETTER and direction in ("below", "above"):
        return {"below": "better", "above": "worse"}[direction]
    return EXPECTED[direction]

# The equivalence margins (SPEC 7), one per kind of metric. "equivalent" asks that the paired
# mean difference lie within +-margin; the margin says what difference is too small to matter.
# - The cell scores run from a random walk (0) to the optimum (1): 0.05 is a twentieth of that
#   way, SPEC 7's margin.
SCORE_MARGIN = 0.05
# - The hypervolume is on [0, 1] too (each objective scaled by the env's bounds): the same
#   twentieth of its range.
HYPERVOLUME_MARGIN = 0.05
# - The sum of medians has no fixed scale (reward units, summed over the test preferences): a
#   twentieth of the range a method can cover, the runs' mean of the oracle's adaptation sum
#   minus the random policy's zero-shot sum, as for the scores.
SUM_OF_MEDIANS_SHARE = 0.05
# - The prediction error is a percentage: 5 points is small beside the gap the paper reports
#   (Table 4: IM-MORL 7.6 % against RM-MORL's 38.7 % on DST, SPEC 8) and about its spread over
#   runs (std 2.9 and 5.1 points there).
PREDICTION_ERROR_MARGIN = 5.0


@dataclasses.dataclass(frozen=True)
class Claim:
    """One claim of the paper (section 6, Tables 4-8): the proposed method against the methods
    of role ``against`` on ``metric`` in ``condition``."""

    name: str  # a short key, e.g. "table-4"
    table: int  # the paper's table it comes from
    condition: str
    metric: str  # a per-run metric of the results, or a score of ``compare.SCORES``
    against: str  # a role: methods.CONTROL or methods.BASELINE
    direction: str  # one of DIRECTIONS
    words: str  # the claim in words, {proposed} / {others} for the method labels


CLAIMS: tuple[Claim, ...] = (
    Claim("table-4", 4, "stationary", "prediction_error", methods.CONTROL, "below",
          "{proposed}'s reward predictor is more accurate than {others}'s"),
    Claim("table-4 zero-shot", 4, "stationary", "zero_shot_score", methods.CONTROL, "above",
          "{proposed}'s region bank is worth more zero-shot than {others}'s"),
    Claim("table-5", 5, "stationary", "sum_of_medians", methods.BASELINE, "on par",
          "stationary: {proposed} collects as much reward as {others}"),
    Claim("table-6", 6, "stationary", "hypervolume", methods.BASELINE, "on par",
          "stationary: {proposed}'s hypervolume is on par with {others}'s"),
    Claim("tables-5-6 zero-shot", 5, "stationary", "zero_shot_score", methods.BASELINE, "on par",
          "stationary: {proposed}'s coverage set is worth as much zero-shot as {others}'s"),
    Claim("tables-5-6 adapted", 5, "stationary", "adaptation_score", methods.BASELINE, "on par",
          "stationary: after adapting, {proposed}'s greedy policies are worth as much as {others}'s"),
    Claim("table-7", 7, "non-stationary", "sum_of_medians", methods.BASELINE, "above",
          "non-stationary: {proposed} collects more reward than {others}"),
    Claim("table-8", 8, "non-stationary", "hypervolume", methods.BASELINE, "above",
          "non-stationary: {proposed}'s hypervolume is larger than {others}'s"),
    Claim("tables-7-8 zero-shot", 7, "non-stationary", "zero_shot_score", methods.BASELINE, "above",
          "non-stationary: {proposed}'s coverage set is worth more zero-shot than {others}'s"),
    Claim("tables-7-8 adapted", 7, "non-stationary", "adaptation_score", methods.BASELINE, "above",
          "non-stationary: after adapting, {proposed}'s greedy policies are worth more than {others}'s"),
)
BY_NAME = {c.name: c for c in CLAIMS}


@dataclasses.dataclass(frozen=True)
class Judgement:
    """A claim on one env (SPEC 7's verdicts, paired run by run).

    ``tests``: per other method, the ``metrics.paired_test`` dict of proposed minus it, with its
    ``verdict`` (one of ``metrics.VERDICTS``), ``margin`` and ``left_out``; ``holds``: every
    verdict is the direction's word (``EXPECTED``); ``decisive`` names the comparison nearest to
    deciding the other way (among those that fail, if any: the smallest difference for "above",
    the largest for "below", the largest in size for "on par"); ``verdict`` is its word.
    """

    verdict: str
    holds: bool
    tests: dict[str, dict]
    decisive: str
    margin: float

    @property
    def effect(self) -> dict:
        return self.tests[self.decisive]


def holds(direction: str, verdict: str, metric: str | None = None) -> bool:
    """Whether one comparison's verdict word (``metrics.VERDICTS``) is what ``direction`` needs
    on ``metric`` (``expected``): "above" iff "better", "below" iff "worse" (iff "better" on a
    lower-is-better metric), "on par" iff "equivalent" (SPEC 7)."""
    want = expected(direction, metric)
    if verdict not in metrics.VERDICTS:
        raise ValueError(f"verdict must be one of {metrics.VERDICTS}, got {verdict!r}")
    return verdict == want


def margin_words(metric: str) -> str:
    """The equivalence margin of ``metric`` in words (the report prints it beside a verdict)."""
    if metric in compare.SCORES:
        return f"±{SCORE_MARGIN:g} on the score scale"
    if metric == "hypervolume":
        return f"±{HYPERVOLUME_MARGIN:g} of the [0, 1] hypervolume"
    if metric == "sum_of_medians":
        return (f"±{SUM_OF_MEDIANS_SHARE:.0%} of the runs' mean oracle-minus-random range of the sum "
                "(per env; of the objective bounds' range where a result has no random reference)")
    if metric == "prediction_error":
        return f"±{PREDICTION_ERROR_MARGIN:g} percentage points"
    return "no margin defined"


def margin(metric: str, result: dict) -> float | None:
    """The equivalence margin of ``metric`` (see the constants above) for the runs of ``result``.

    For ``sum_of_medians`` it is ``SUM_OF_MEDIANS_SHARE`` times the runs' mean of
    ``oracle["adaptation_sum"] - random["zero_shot_sum"]``; for a result without them (an env
    without a model) the sum's range by the objective bounds, ``sum_T (w . hi - w . lo)``.
    None for a metric without a margin or where the range cannot be computed."""
    if metric in compare.SCORES:
        return SCORE_MARGIN
    if metric == "hypervolume":
        return HYPERVOLUME_MARGIN
    if metric == "prediction_error":
        return PREDICTION_ERROR_MARGIN
    if metric != "sum_of_medians":
        return None
    best, rand = result.get("oracle") or {}, result.get("random") or {}
    if best.get("adaptation_sum") is not None and rand.get("zero_shot_sum") is not None:
        span = float(np.mean(np.asarray(best["adaptation_sum"], np.float64) - np.asarray(rand["zero_shot_sum"], np.float64)))
    elif result.get("objective_bounds") is not None and result.get("test_preferences") is not None:
        span = float(np.mean(np.sum(np.atleast_2d(compare.return_ranges(result)), axis=-1)))
    else:
        return None
    return SUM_OF_MEDIANS_SHARE * span if span > 0 else None


def roles(role: str):
    """The registered methods of ``role``, in table order."""
    return [m.name for m in methods.with_role(role)]


def per_run(result: dict, metric: str) -> list | None:
    """``metric``'s per-run list of ``result``: a per-seed metric, or a score of
    ``compare.SCORES`` (SPEC 7's run score, the ratio of the sums over the run's preferences;
    None per run where the result lacks the values). None where the result has no such metric."""
    if metric in compare.SCORES:
        return compare.scores(result)[metric]
    return result["metrics"].get(metric)


def compare_pair(va, vb, margin_: float, lower_is_better: bool = False) -> dict | None:
    """Proposed (``va``) against another method (``vb``), per-run lists paired over the runs both
    have: ``metrics.paired_test``'s dict (of proposed minus other) with ``left_out``, ``verdict``
    (``metrics.verdict(a, b, margin_, ALPHA)``, or ``verdict(b, a, ...)`` with
    ``lower_is_better``, so that "better" is the proposed method doing better) and ``margin``;
    None with fewer than 2 such runs."""
    common = compare.common_runs(va, vb)
    if common is None:
        return None
    a, b, left_out = common
    word = metrics.verdict(b, a, margin_, ALPHA) if lower_is_better else metrics.verdict(a, b, margin_, ALPHA)
    return {**metrics.paired_test(a, b), "left_out": left_out, "verdict": word, "margin": float(margin_)}


def _decisive(direction: str, tests: dict[str, dict], metric: str | None = None) -> str:
    failing = [o for o, t in tests.items() if not holds(direction, t["verdict"], metric)]
    pool = failing or list(tests)
    d = {o: tests[o]["mean_difference"] for o in pool}
    if direction == "below":
        return max(pool, key=d.get)
    if direction == "above":
        return min(pool, key=d.get)
    return max(pool, key=lambda o: abs(d[o]))


def judge(claim: Claim, runs: Mapping[tuple[str, str, str], dict], env: str) -> Judgement | None:
    """``claim`` (paper section 6) on ``env`` from ``runs`` (``{(env, method, condition):
    result}``), paired run by run (SPEC 7); None when a run it needs is missing, results of other
    runs (not paired) meet, the metric is missing or the margin cannot be computed."""
    proposed = roles(methods.PROPOSED)[:1]
    others = roles(claim.against)
    if not proposed or not others:
        return None
    mine = runs.get((env, proposed[0], claim.condition))
    if mine is None or any((env, o, claim.condition) not in runs for o in others):
        return None
    m = margin(claim.metric, mine)
    if m is None:
        return None
    va = per_run(mine, claim.metric)
    tests = {}
    for o in others:
        other = runs[(env, o, claim.condition)]
        if not compare.same_runs(mine, other):
            return None
        t = compare_pair(va, per_run(other, claim.metric), m, claim.metric in LOWER_IS_BETTER)
        if t is None:
            return None
        tests[o] = t
    decisive = _decisive(claim.direction, tests, claim.metric)
    return Judgement(verdict=tests[decisive]["verdict"],
                     holds=all(holds(claim.direction, t["verdict"], claim.metric) for t in tests.values()),
                     tests=tests, decisive=decisive, margin=m)


def verdict_agreement(results: Mapping[str, dict], summary: dict) -> list[dict]:
    """Every decisive paired verdict ("better" / "worse", ``compare_pair`` on the run scores
    with ``SCORE_MARGIN``) between two methods of one (env, condition), beside what the cells'
    aggregates say of the same pair (SPEC 7: a verdict must agree with the intervals printed
    beside it). ``results``: ``{method: result}``; ``summary``: their ``compare.score_summary``.

    One dict per decisive (pair, measure): ``pair`` ("a vs b", the verdict of a against b),
    ``measure``, ``verdict``, ``mean_difference``, ``iqm_difference`` (a's cell IQM minus b's),
    ``p`` (P(a > b) with ``p_low`` and ``p_high``, its 95 % interval), ``contradicts_both``
    (the IQM difference and P - 1/2 both have the sign opposite to the verdict's) and
    ``against_interval`` ("better" with P's whole interval below 1/2, or "worse" above it).
    """
    per = {m: compare.scores(r) for m, r in results.items()}
    out = []
    for pair, by_measure in summary["improvement"].items():
        a, b = pair.split(" vs ")
        for measure, score in zip(compare.MEASURES, compare.SCORES):
            poi = by_measure.get(measure)
            agg_a, agg_b = (summary["aggregates"][m][measure] for m in (a, b))
            t = compare_pair(per[a][score], per[b][score], SCORE_MARGIN)
            if t is None or poi is None or agg_a is None or agg_b is None or t["verdict"] not in ("better", "worse"):
                continue
            sign = 1.0 if t["verdict"] == "better" else -1.0
            d_iqm = float(agg_a["iqm"] - agg_b["iqm"])
            p, low, high = (float(x) for x in poi)
            out.append({"pair": pair, "measure": measure, "verdict": t["verdict"],
                        "mean_difference": float(t["mean_difference"]), "iqm_difference": d_iqm,
                        "p": p, "p_low": low, "p_high": high,
                        "contradicts_both": sign * d_iqm < 0 and sign * (p - 0.5) < 0,
                        "against_interval": (high < 0.5) if sign > 0 else (low > 0.5)})
    return out
