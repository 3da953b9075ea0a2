"""The paper's claims (section 6) as tests on paired results: the one place a verdict is
decided, for the report's Tables 4-8 and for the robustness study (``experiments.robustness``).

A claim compares the proposed method (role ``proposed``: IM-MORL) run by run with the methods
of one role (its ``control``, RM-MORL, or the ``baseline`` s, OLS and TLO) on one per-run
metric in one condition, in one of three directions:

- ``"below"``: below every one of them, mean paired difference < 0 with paired t-test
  p < ``ALPHA`` (Table 4: a lower prediction error);
- ``"above"``: above every one of them, mean paired difference > 0 with p < ``ALPHA``
  (Tables 7-8: ahead when the world moves);
- ``"on par"``: significantly below none of them, mean paired difference >= 0 or p >=
  ``ALPHA`` (Tables 5-6: "on par" in a stationary world).

Each claim is judged on the paper's own metric and on the zero-shot coverage-set score
(``experiments.compare``: 0 is the null method, 1 the oracle), which the paper's 250 episodes of
continued learning cannot wash out.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Mapping, Optional, Tuple

from immorl_jax import methods
from immorl_jax.experiments import compare

ALPHA = 0.05  # the significance level of every verdict
DIRECTIONS = ("below", "above", "on par")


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


CLAIMS: Tuple[Claim, ...] = (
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
    Claim("table-7", 7, "non-stationary", "sum_of_medians", methods.BASELINE, "above",
          "non-stationary: {proposed} collects more reward than {others}"),
    Claim("table-8", 8, "non-stationary", "hypervolume", methods.BASELINE, "above",
          "non-stationary: {proposed}'s hypervolume is larger than {others}'s"),
    Claim("tables-7-8 zero-shot", 7, "non-stationary", "zero_shot_score", methods.BASELINE, "above",
          "non-stationary: {proposed}'s coverage set is worth more zero-shot than {others}'s"),
)
BY_NAME = {c.name: c for c in CLAIMS}


@dataclasses.dataclass(frozen=True)
class Judgement:
    """A claim on one env (SPEC 7: verdicts from paired tests): ``holds``, and the paired tests
    it rests on (``metrics.paired_test``
    dicts, proposed minus each other method); ``decisive`` names the test nearest to deciding
    the other way (the smallest difference for "above" and "on par", the largest for "below")."""

    holds: bool
    tests: Dict[str, dict]
    decisive: str

    @property
    def effect(self) -> dict:
        return self.tests[self.decisive]


def holds(direction: str, test: dict, alpha: float = ALPHA) -> bool:
    """Whether one paired test (proposed minus other, SPEC 7) supports ``direction``."""
    d, p = test["mean_difference"], test["p_t"]
    if direction == "below":
        return d < 0 and p < alpha
    if direction == "above":
        return d > 0 and p < alpha
    if direction == "on par":
        return d >= 0 or p >= alpha
    raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}")


def roles(role: str):
    """The registered methods of ``role``, in table order."""
    return [m.name for m in methods.with_role(role)]


def per_run(result: dict, metric: str, null: Optional[dict]) -> Optional[list]:
    """``metric``'s per-run list of ``result``: a per-seed metric, or a normalized score (SPEC
    7) against ``null`` (None where it cannot be computed: no null run, no oracle)."""
    if metric in compare.SCORES:
        if null is None or result.get("oracle") is None:
            return None
        return compare.scores(result, null)[metric]
    return result["metrics"].get(metric)


def judge(claim: Claim, runs: Mapping[Tuple[str, str, str], dict], env: str) -> Optional[Judgement]:
    """``claim`` (paper section 6) on ``env`` from ``runs`` (``{(env, method, condition):
    result}``), paired run by run (SPEC 7); None when a run it needs is missing, or results of
    other runs (not paired) meet."""
    proposed = roles(methods.PROPOSED)[:1]
    others = roles(claim.against)
    if not proposed or not others:
        return None
    mine = runs.get((env, proposed[0], claim.condition))
    null = runs.get((env, methods.reference(), claim.condition))
    if mine is None or any((env, o, claim.condition) not in runs for o in others):
        return None
    va = per_run(mine, claim.metric, null)
    tests = {}
    for o in others:
        other = runs[(env, o, claim.condition)]
        if not compare.same_runs(mine, other):
            return None
        t = compare.paired_on_common_runs(va, per_run(other, claim.metric, null))
        if t is None:
            return None
        tests[o] = t
    pick = max if claim.direction == "below" else min
    decisive = pick(tests, key=lambda o: tests[o]["mean_difference"])
    return Judgement(holds=all(holds(claim.direction, t) for t in tests.values()), tests=tests, decisive=decisive)
