"""Methods of one (env, condition) compared with each other, the null method and the oracle
(SPEC 7): the normalized scores and the paired statistics the report's verdicts come from.

Every method of run *i* shares its key: the same layout, moves and test preferences. So

- a method's **normalized scores** are measured against the null method (no training) and the
  oracle (``immorl_jax.oracle``) on the same runs and preferences, preference by preference:
  ``zero_shot_score`` from the start policies' greedy values (the coverage set itself) and
  ``adaptation_score`` from the paper's medians of continued learning (the oracle: the mean over
  the preference's episodes of the optimum in force). 0 is no better than no training, 1 optimal;
- two methods are compared **paired**, run by run (``metrics.paired_test``).

``compare(results)`` takes the results (``jobs.summarize``'s schema) of one (env, condition),
one per method, and returns what ``experiment2`` and the report add to them.
"""

from __future__ import annotations

import itertools
from typing import Dict, List, Mapping, Optional

import numpy as np

from immorl_jax import methods, metrics
from immorl_jax.experiments import protocol

# The per-run scores of a result against null and the oracle: (its per-preference values, the
# oracle's values they are scored against).
SCORES = {
    "zero_shot_score": ("per_preference_zero_shot", "zero_shot"),
    "adaptation_score": ("per_preference_median", "adaptation"),
}
SCORE_LABELS = {"zero_shot_score": "zero-shot score", "adaptation_score": "adaptation score"}
# A preference is scored only where the oracle is above null by at least this share of the
# preference's return range (w . hi - w . lo): where null is already within 1 % of the optimum
# no training has room to help, and the ratio over the vanishing gap would swamp the mean
# (a gap near zero makes the ratio unbounded).
MIN_GAP_FRACTION = 0.01


RUN_FIELDS = ("env", "condition", "seeds", "key", "test_preferences")


def same_runs(a: dict, b: dict) -> bool:
    """Two results of the same runs (so comparable paired, SPEC 7): env, condition, seeds, key and
    test preferences."""
    return all(a.get(k) == b.get(k) for k in RUN_FIELDS)


def mean_std(values) -> tuple:
    """``(mean, std)`` (std with ddof 1; SPEC 7's mean +- std over runs) of a per-run list over the
    runs that have a value (a score is None for a run with no scorable preference); None where
    there are too few."""
    v = [x for x in values if x is not None]
    return (float(np.mean(v)) if v else None), (float(np.std(v, ddof=1)) if len(v) > 1 else None)


# Who comes first in "a vs b" (the mean difference is a - b): the proposed method, then its
# control, the baselines, any other method and the reference rows last.
_ROLE_FIRST = (methods.PROPOSED, methods.CONTROL, methods.BASELINE, methods.OTHER, methods.REFERENCE)


def _pair_order(name: str):
    m = methods.get(name) if name in methods.names() else None
    return (_ROLE_FIRST.index(m.role) if m else len(_ROLE_FIRST), m.order if m else 100, name)


def scores(result: dict, null: dict) -> Dict[str, List[Optional[float]]]:
    """``{"zero_shot_score", "adaptation_score"}``: per run, ``result``'s normalized scores
    against ``null`` (the null method's result on the same runs) and the oracle, over the
    preferences where the oracle is above null by ``MIN_GAP_FRACTION`` of the return range
    (None for a run with none)."""
    if not same_runs(result, null):
        raise ValueError(
            f"the reference's result is of other runs than {result['method']}'s ({result['env']} "
            f"{result['condition']}): the scores need the same env, condition, seeds, key and test preferences")
    w = np.asarray(result["test_preferences"], np.float64)
    lo, hi = (np.asarray(b, np.float64) for b in result["objective_bounds"])
    span = w @ hi - w @ lo  # (T,) or (runs, T)
    out = {}
    for name, (field, best) in SCORES.items():
        gap = MIN_GAP_FRACTION * np.broadcast_to(span, np.shape(result[field]))
        s = metrics.normalized_score(result[field], null[field], result["oracle"][best], gap)
        out[name] = [None if np.isnan(v) else float(v) for v in s]
    return out


def paired_on_common_runs(va, vb) -> Optional[dict]:
    """``metrics.paired_test`` (SPEC 7's paired statistics) over the runs where both have a value (a
    score is None for a run with no scorable preference), with ``left_out``, how many runs were
    not; None with fewer than 2 such runs."""
    if va is None or vb is None or len(va) != len(vb):
        return None
    keep = [i for i, (x, y) in enumerate(zip(va, vb)) if x is not None and y is not None]
    if len(keep) < 2:
        return None
    return {**metrics.paired_test([va[i] for i in keep], [vb[i] for i in keep]), "left_out": len(va) - len(keep)}


def metric_names(results: Mapping[str, dict]) -> List[str]:
    """The per-seed metrics the results share (test metrics, scores, the methods' own)."""
    names = list(protocol.METRICS) + list(SCORES)
    own = [k for r in results.values() for k in r["metrics"] if k not in names]
    return names + list(dict.fromkeys(own))


def compare(results: Mapping[str, dict]) -> dict:
    """Scores and paired tests of one (env, condition)'s results, ``{method: result}`` (SPEC 7).

    Returns ``{"scores": {method: {score: per-run list}}, "oracle": {...}, "paired_tests":
    {metric: {"a vs b": metrics.paired_test(...)}}}``: scores for every method when null is
    among the results and the env has an oracle (else none; ``"oracle"`` None without one); the
    oracle's per-run sums; a paired test for every pair of methods, in table order, on every
    metric both have for every run.
    """
    if not results:
        raise ValueError("results must not be empty")
    first = next(iter(results.values()))
    for r in results.values():
        if not same_runs(r, first):
            raise ValueError(f"results of different runs cannot be compared paired: {r['method']} "
                             f"({r['env']} {r['condition']}, key {r['key']}) and {first['method']}")
    per_seed = {m: dict(r["metrics"]) for m, r in results.items()}
    out_scores = {}
    null = methods.reference()  # the reference row (role REFERENCE in the registry)
    if null in results and first["oracle"] is not None:
        for m, r in results.items():
            out_scores[m] = scores(r, results[null])
            per_seed[m].update(out_scores[m])
    oracle = None if first["oracle"] is None else {
        "zero_shot": first["oracle"]["zero_shot_sum"], "adaptation": first["oracle"]["adaptation_sum"]}
    order = sorted(results, key=_pair_order)
    tests: Dict[str, Dict[str, dict]] = {}
    for name in metric_names(results):
        for a, b in itertools.combinations(order, 2):
            t = paired_on_common_runs(per_seed[a].get(name), per_seed[b].get(name))
            if t is not None:
                tests.setdefault(name, {})[f"{a} vs {b}"] = t
    return {"scores": out_scores, "oracle": oracle, "paired_tests": tests}
