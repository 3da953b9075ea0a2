"""Methods of one (env, condition) scored against a random walk and the oracle, and compared
with each other (SPEC 7: "Cell score", "Aggregates", "Verdicts"; docs/scores.md).

Every method of run *i* shares its key: the same layout, moves and test preferences. So

- a method's **cell score** at one (run, test preference) is
  ``(v - v_random) / (v_oracle - v_random)``: 0 is the uniform random policy's exact value on
  that layout, 1 the optimum (``immorl_jax.oracle``; for SAR a bound). Two measures are scored
  (``MEASURES``): ``zero_shot``, the greedy value of the policy the method starts the
  preference from (what its coverage set holds), and ``adapted``, the greedy value of its table
  after the preference's 250 episodes, each against the oracle and the random policy on the
  layout in force then (``cell_scores``). The reference is fixed by the layout, not by another
  method, so no score divides by a gap a method can close (the old (m - null) / (oracle - null)
  reached -76 where null adapted to the optimum);
- ``scores`` gives each run's run score, the ratio of its sums over its preferences
  (``run_scores``), the per-run values the paired verdicts (``experiments.claims``) and tests
  use;
- ``aggregates`` summarizes all (run, preference) cells of a method as Agarwal et al. 2021 do
  (``immorl_jax.aggregate``, rliable's numbers): the IQM with a stratified bootstrap 95 %
  interval, the mean, the optimality gap; ``improvement`` gives P(X > Y) between two methods;
  ``score_summary`` all of them for one (env, condition), what the report prints and draws;
- ``utility_losses``: expected and maximum utility loss (Zintgraf et al. 2015) of a method's
  zero-shot value vectors against the exact coverage set of the run's layout (stationary
  condition only: in the other the layout moves, and no one set is exact for every preference);
- two methods are compared **paired**, run by run (``metrics.paired_test``).

``compare(results)`` takes the results (``jobs.summarize``'s schema) of one (env, condition),
one per method, and returns what ``experiment2`` adds to them.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping

import numpy as np

from immorl_jax import aggregate, envs, methods, metrics, validation
from immorl_jax.experiments import protocol
from immorl_jax.oracle import weight_grid

# The two measures a cell is scored on (SPEC 7) and their printed names.
MEASURES = ("zero_shot", "adapted")
MEASURE_LABELS = {"zero_shot": "zero-shot", "adapted": "adapted"}
# The per-run scores (a contract: these names are the results' and the report's keys) and the
# measure each is the mean of.
SCORES = {"zero_shot_score": "zero_shot", "adaptation_score": "adapted"}
SCORE_LABELS = {"zero_shot_score": "zero-shot score", "adaptation_score": "adapted score"}
# A cell whose oracle is not above the random policy by more than this share of the
# preference's return range (w . hi - w . lo) is degenerate: NaN, left out and counted. It
# should never happen (the random walk is far from optimal in every env of the paper); the
# guard only keeps a division by ~0 out of the means.
DEGENERATE_GAP = 1e-9
# Cells outside [-OUTSIDE, OUTSIDE] are counted: far below a random walk, or (noise of the
# stochastic envs' 10-rollout values) far above the optimum. A well-conditioned score has few.
OUTSIDE = 1.5

RUN_FIELDS = ("env", "condition", "seeds", "key", "test_preferences")


def same_runs(a: dict, b: dict) -> bool:
    """Two results of the same runs (so comparable paired, SPEC 7): env, condition, seeds, key and
    test preferences."""
    return all(a.get(k) == b.get(k) for k in RUN_FIELDS)


def mean_std(values) -> tuple:
    """``(mean, std)`` (std with ddof 1; SPEC 7's mean +- std over runs) of a per-run list over the
    runs that have a value (a score is None for a run without one); None where there are too
    few."""
    v = [x for x in values if x is not None]
    return (float(np.mean(v)) if v else None), (float(np.std(v, ddof=1)) if len(v) > 1 else None)


# Who comes first in "a vs b" (the mean difference is a - b): the proposed method, then its
# control, the baselines, today's peers, any other method and the reference rows last.
_ROLE_FIRST = (methods.PROPOSED, methods.CONTROL, methods.BASELINE, methods.PEER, methods.OTHER, methods.REFERENCE)


def _pair_order(name: str):
    m = methods.get(name) if name in methods.names() else None
    return (_ROLE_FIRST.index(m.role) if m else len(_ROLE_FIRST), m.order if m else 100, name)


def pair_order(names) -> list[str]:
    """``names`` in the order of "a vs b" pairs: the proposed method first, the reference last."""
    return sorted(names, key=_pair_order)


# ------------------------------------------------------------------------------ cell scores
def measure_values(result: dict, measure: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(value, oracle, random)``, each (runs, T) float64, of one of ``MEASURES`` (SPEC 7):
    ``zero_shot`` from ``per_preference_zero_shot``, ``oracle["zero_shot"]`` and
    ``random["zero_shot"]``; ``adapted`` from ``adapted["value"]``, ``oracle["adapted"]`` and
    ``random["adapted"]``. None when the result lacks one of them (an env without a model, a
    file written before the adapted values were recorded)."""
    validation.check_choice("measure", measure, MEASURES)
    best, rand = result.get("oracle") or {}, result.get("random") or {}
    v = result.get("per_preference_zero_shot") if measure == "zero_shot" else (result.get("adapted") or {}).get("value")
    if v is None or best.get(measure) is None or rand.get(measure) is None:
        return None
    out = tuple(np.asarray(x, np.float64) for x in (v, best[measure], rand[measure]))
    if out[0].ndim != 2 or not out[0].shape == out[1].shape == out[2].shape:
        raise ValueError(f"{result.get('method')} ({result.get('env')} {result.get('condition')}): the {measure} "
                         f"values, oracle and random values must be (runs, T) arrays of one shape, got "
                         f"{[x.shape for x in out]}")
    return out


def looping_cells(result: dict, measure: str) -> np.ndarray | None:
    """(runs, T) bool: the cells of one of ``MEASURES`` whose greedy rollouts all reached the
    episode cap without ending, a policy that loops: their mean return on the env's time
    objective (``GridEnv.time_objective``, -1 a step) is -max_steps. None for an env without a
    time objective (RG: a loop costs nothing there, so it cannot be told from the returns), one
    this installation has not registered, or a result without the value vectors."""
    validation.check_choice("measure", measure, MEASURES)
    if result.get("env") not in envs.names():
        return None
    spec = envs.spec(result["env"])
    if spec.time_objective is None:
        return None
    if measure == "zero_shot":
        vec = ((result.get("records") or {}).get("test") or {}).get("zero_shot_vector")
    else:
        vec = (result.get("adapted") or {}).get("vector")
    if vec is None:
        return None
    time = np.asarray(vec, np.float64)[..., spec.time_objective]
    return time <= -spec.max_steps + 1e-6  # float32 sums of -1s: exact to far below this


def return_ranges(result: dict) -> np.ndarray:
    """Each test preference's return range ``w . hi - w . lo`` (``objective_bounds``): (T,) for the
    fixed set of preferences, (runs, T) for per-run draws."""
    w = np.asarray(result["test_preferences"], np.float64)
    lo, hi = (np.asarray(b, np.float64) for b in result["objective_bounds"])
    return w @ hi - w @ lo


def relative_gaps(result: dict, measure: str) -> np.ndarray | None:
    """``(oracle - random) / return range`` per (run, preference) cell, (runs, T): how far the
    score's denominator is from degenerate (``DEGENERATE_GAP``); None without the values."""
    vals = measure_values(result, measure)
    if vals is None:
        return None
    _, best, rand = vals
    return (best - rand) / np.broadcast_to(return_ranges(result), best.shape)


def cell_scores(result: dict, measure: str) -> np.ndarray | None:
    """SPEC 7's cell scores of ``result`` for one of ``MEASURES``: per (run, preference)
    ``(v - v_random) / (v_oracle - v_random)``, (runs, T) float64; 0 is the random walk, 1 the
    optimum. No floor and no clipping. A cell whose gap is not above ``DEGENERATE_GAP`` times its
    return range is NaN (``degenerate`` counts them). None when the result lacks the values
    (``measure_values``)."""
    vals = measure_values(result, measure)
    if vals is None:
        return None
    v, best, rand = vals
    ok = _scorable(result, best, rand)
    return np.where(ok, (v - rand) / np.where(ok, best - rand, 1.0), np.nan)


def _scorable(result: dict, best: np.ndarray, rand: np.ndarray) -> np.ndarray:
    """(runs, T) bool: the cells whose oracle - random gap is above ``DEGENERATE_GAP`` times
    their preference's return range (the others are degenerate: NaN, left out)."""
    gap = best - rand
    return gap > DEGENERATE_GAP * np.broadcast_to(return_ranges(result), gap.shape)


def run_scores(values, oracle, random, ok) -> list[float | None]:
    """SPEC 7's run score of each run (row): ``(sum_t v - sum_t random) / (sum_t oracle -
    sum_t random)`` over the run's preferences ``t`` where ``ok`` (the cells that are not
    degenerate); None for a run with none. (runs, T) arrays in, one number per run out.

    The ratio of the sums, not the mean of the cells' ratios: a cell's denominator, oracle -
    random, is a few reward units at some preferences (DST's time-heavy ones), where a greedy
    policy that loops to the step cap scores -11 to -27 and would outweigh every other cell of
    the run; summed first, each preference weighs in proportion to the reward at stake, and the
    denominator is the run's whole gap, which no single preference can make small."""
    v, best, rand, ok = (np.asarray(x) for x in (values, oracle, random, ok))
    gained = np.where(ok, v - rand, 0.0).sum(axis=1)
    gap = np.where(ok, best - rand, 0.0).sum(axis=1)
    return [float(g / d) if k else None for g, d, k in zip(gained, gap, ok.any(axis=1))]


def scores(result: dict) -> dict[str, list[float | None]]:
    """``{"zero_shot_score", "adaptation_score"}``: per run, SPEC 7's run score of ``result``
    (``run_scores``: the ratio of the sums over its preferences, degenerate cells left out, as
    ``cell_scores`` leaves them out); None for a run with no scorable cell, and for every run of
    a result without the measure's values. What the paired verdicts test."""
    out = {}
    for name, measure in SCORES.items():
        vals = measure_values(result, measure)
        if vals is None:
            out[name] = [None] * int(result["seeds"])
            continue
        out[name] = run_scores(*vals, _scorable(result, *vals[1:]))
    return out


# ------------------------------------------------------------------------------ aggregates
def _whole_columns(*cells: np.ndarray) -> np.ndarray:
    """The preference columns with no degenerate cell in any of ``cells``."""
    return ~np.any([np.isnan(c).any(axis=0) for c in cells], axis=0)


def aggregates(cells, *, reps: int = aggregate.BOOTSTRAP_REPS, seed: int = 0) -> dict | None:
    """Agarwal et al. 2021's aggregates of one method's (runs, T) cell scores (SPEC 7;
    ``immorl_jax.aggregate``, equal to rliable's): ``{"iqm", "iqm_ci" ([low, high], the stratified
    bootstrap 95 % percentile interval of ``reps`` resamples from ``seed``), "mean",
    "optimality_gap", "cells" (how many were aggregated), "below_zero", "outside" (cells below 0
    and outside [-OUTSIDE, OUTSIDE]), "degenerate" (NaN cells), "left_out"}``.

    The stratified bootstrap resamples runs within each preference's column, so it needs whole
    columns: a preference with a degenerate cell is left out of the aggregates as a whole
    (``left_out`` counts its cells; the same columns in every method, since the oracle and the
    random values are the layout's). The counts are over every scorable cell. None when no
    column is whole.
    """
    x = np.asarray(cells, np.float64)
    if x.ndim != 2:
        raise ValueError(f"cells must be a (runs, T) array, got shape {x.shape}")
    finite = x[~np.isnan(x)]
    keep = _whole_columns(x)
    if not keep.any():
        return None
    kept = x[:, keep]
    iqm = aggregate.stratified_bootstrap_ci(kept, "iqm", reps=reps, seed=seed)
    return {"iqm": iqm.estimate, "iqm_ci": [iqm.low, iqm.high], "mean": aggregate.mean(kept),
            "optimality_gap": aggregate.optimality_gap(kept), "cells": int(kept.size),
            "below_zero": int((finite < 0).sum()), "outside": int((np.abs(finite) > OUTSIDE).sum()),
            "degenerate": int(x.size - finite.size), "left_out": int(x.size - kept.size)}


def improvement(x, y, *, reps: int = aggregate.BOOTSTRAP_REPS, seed: int = 0) -> aggregate.Interval | None:
    """P(X > Y) between two methods' (runs, T) cell scores with its 95 % interval
    (``aggregate.probability_of_improvement_ci``, rliable's), over the preference columns
    whole in both; None when there is none."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    keep = _whole_columns(x, y)
    if not keep.any():
        return None
    return aggregate.probability_of_improvement_ci(x[:, keep], y[:, keep], reps=reps, seed=seed)


def utility_losses(result: dict) -> dict[str, list[float]] | None:
    """Per run, the expected and maximum utility loss (Zintgraf et al. 2015; SPEC 7;
    ``metrics.expected_utility_loss`` / ``maximum_utility_loss``) of the method's zero-shot value
    vectors (``records.test.zero_shot_vector``, (T, M) a run: the policies it started the test
    preferences from) against the exact convex coverage set of the run's layout
    (``result["coverage_set"]``), over ``oracle.weight_grid(M)``: ``{"expected": [...],
    "maximum": [...]}``.

    None in the non-stationary condition (the layout moves during the test phase: no one
    coverage set is exact for every preference) and for a result without the coverage set or
    the vectors.
    """
    if result.get("condition") != "stationary":
        return None
    sets = result.get("coverage_set")
    vectors = ((result.get("records") or {}).get("test") or {}).get("zero_shot_vector")
    if sets is None or vectors is None:
        return None
    vectors = np.asarray(vectors, np.float64)  # (runs, T, M)
    weights = weight_grid(vectors.shape[-1])
    return {"expected": [metrics.expected_utility_loss(v, s, weights) for v, s in zip(vectors, sets)],
            "maximum": [metrics.maximum_utility_loss(v, s, weights) for v, s in zip(vectors, sets)]}


def selection_gaps(result: dict) -> np.ndarray | None:
    """(runs, T) on the cell-score scale: what a coverage-set method chose its start policy by
    minus what that policy then did, ``(w . value[slot] - v_zero_shot) / (oracle - random)``
    (SPEC 7; ``records.held.value`` are the slots' measured vector values, ``records.test.source``
    the slot picked at each preference). About 0, up to rollout noise, when the slot is executed
    as it was measured (OLS's scalar tables act the same under any w); TLO's slots were
    measured under TLO's order at their own training preference and are executed at the test
    preference. None for a method without slots, per-run test preferences, or missing data."""
    held = (result.get("records") or {}).get("held") or {}
    source = ((result.get("records") or {}).get("test") or {}).get("source")
    vals = measure_values(result, "zero_shot")
    w = np.asarray(result["test_preferences"], np.float64)
    if "value" not in held or source is None or vals is None or w.ndim != 2:
        return None
    value = np.asarray(held["value"], np.float64)  # (runs, slots, M)
    slot = np.asarray(source, np.int64)  # (runs, T), -1 where no slot was filled
    if value.ndim != 3 or np.any(slot < 0):
        return None
    picked = np.take_along_axis(value, slot[:, :, None], axis=1)  # (runs, T, M)
    v, best, rand = vals
    return (np.einsum("stm,tm->st", picked, w) - v) / (best - rand)


def score_summary(results: Mapping[str, dict], *, reps: int = aggregate.BOOTSTRAP_REPS, seed: int = 0) -> dict:
    """Everything the report prints and draws of one (env, condition)'s cell scores (SPEC 7),
    from its results ``{method: result}``:

    ``{"cells": {method: {measure: (runs, T) array or None}}, "aggregates": {method: {measure:
    aggregates(...) or None}}, "improvement": {"a vs b": {measure: Interval or None}} (every pair
    in ``pair_order``, on the runs they share), "utility_loss": {method: utility_losses(...) or
    None}, "min_gap": {measure: the smallest relative_gaps over all cells, or None},
    "selection_gap": {method: selection_gaps(...) or None}}``.
    """
    cells = {m: {k: cell_scores(r, k) for k in MEASURES} for m, r in results.items()}
    out = {"cells": cells,
           "aggregates": {m: {k: None if c is None else aggregates(c, reps=reps, seed=seed) for k, c in cs.items()}
                          for m, cs in cells.items()},
           "improvement": {}, "utility_loss": {m: utility_losses(r) for m, r in results.items()}, "min_gap": {},
           "selection_gap": {m: selection_gaps(r) for m, r in results.items()}}
    for a, b in itertools.combinations(pair_order(results), 2):
        if not same_runs(results[a], results[b]):
            continue
        out["improvement"][f"{a} vs {b}"] = {
            k: None if cells[a][k] is None or cells[b][k] is None
            else improvement(cells[a][k], cells[b][k], reps=reps, seed=seed) for k in MEASURES}
    for k in MEASURES:
        gaps = [g for g in (relative_gaps(r, k) for r in results.values()) if g is not None]
        out["min_gap"][k] = float(min(np.min(g) for g in gaps)) if gaps else None
    return out


# ------------------------------------------------------------------------------ paired tests
def common_runs(va, vb) -> tuple[np.ndarray, np.ndarray, int] | None:
    """``(a, b, left_out)``: the per-run values of two methods over the runs where both have one
    (a score is None for a run without one), and how many runs were not; None with fewer than
    2 such runs."""
    if va is None or vb is None or len(va) != len(vb):
        return None
    keep = [i for i, (x, y) in enumerate(zip(va, vb)) if x is not None and y is not None]
    if len(keep) < 2:
        return None
    return (np.asarray([va[i] for i in keep], np.float64), np.asarray([vb[i] for i in keep], np.float64),
            len(va) - len(keep))


def paired_on_common_runs(va, vb) -> dict | None:
    """``metrics.paired_test`` (SPEC 7's paired statistics) over ``common_runs``, with ``left_out``,
    how many runs were not; None with fewer than 2 such runs."""
    common = common_runs(va, vb)
    if common is None:
        return None
    a, b, left_out = common
    return {**metrics.paired_test(a, b), "left_out": left_out}


def metric_names(results: Mapping[str, dict]) -> list[str]:
    """The per-seed metrics the results share (test metrics, scores, the methods' own)."""
    names = list(protocol.METRICS) + list(SCORES)
    own = [k for r in results.values() for k in r["metrics"] if k not in names]
    return names + list(dict.fromkeys(own))


def compare(results: Mapping[str, dict]) -> dict:
    """Scores and paired tests of one (env, condition)'s results, ``{method: result}`` (SPEC 7).

    Returns ``{"scores": {method: {score: per-run list}}, "oracle": {...}, "paired_tests":
    {metric: {"a vs b": metrics.paired_test(...)}}}``: the per-run scores (``scores``) of every
    method whose result has the oracle's values (none for an env without a model; a score is
    None per run where its values are missing); the oracle's per-run sums (None without one); a
    paired test for every pair of methods, in table order, on every metric both have for at
    least 2 runs.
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
    for m, r in results.items():
        if r.get("oracle") is not None:
            out_scores[m] = scores(r)
            per_seed[m].update(out_scores[m])
    oracle = None if first.get("oracle") is None else {
        "zero_shot": first["oracle"]["zero_shot_sum"], "adaptation": first["oracle"]["adaptation_sum"]}
    tests: dict[str, dict[str, dict]] = {}
    for name in metric_names(results):
        for a, b in itertools.combinations(pair_order(results), 2):
            t = paired_on_common_runs(per_seed[a].get(name), per_seed[b].get(name))
            if t is not None:
                tests.setdefault(name, {})[f"{a} vs {b}"] = t
    return {"scores": out_scores, "oracle": oracle, "paired_tests": tests}
