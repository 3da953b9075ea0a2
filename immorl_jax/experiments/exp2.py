"""Experiment 2 (paper section 5.1.2; Tables 5-8, Figures 11-14): OLS, TLO and IM-MORL, trained
for 2,500 episodes and tested for 2,500 more at ten uniform preferences, stationary or
non-stationary.

For one (env, condition), ``experiment2`` runs every method asked for, ``seeds`` runs each,
through ``jobs.run`` (each method's runs one compiled program; the two conditions share it),
and reports the test phase's scores (``protocol.score``, SPEC 7): the sum over the ten test
preferences of the median scalarized episode return, the hypervolume of the ten mean vector
returns scaled by the env's objective bounds (moocore), and the expected utility of those
points over a uniform weight grid (as morl-baselines reports it; the paper has none). Run i of
every method shares its key: the same layout, the same moves and the same ten test
preferences.

From a shell: ``immorl-jax reproduce`` (every env, method and condition, with the report), or
``immorl-jax reproduce --envs dst --conditions non-stationary`` for a part (see docs/guide.md).
"""

from __future__ import annotations

import itertools
from typing import Dict, Optional, Sequence

import numpy as np

from immorl_jax import metrics, methods, validation
from immorl_jax.experiments.config import CONDITIONS, field_names, preset
from immorl_jax.experiments import compare
from immorl_jax.experiments.protocol import METRICS as TEST_METRICS

PAPER_METRICS = ("sum_of_medians", "hypervolume")  # Tables 5-8

TABLE_NUMBERS = {("stationary", "sum_of_medians"): 5, ("stationary", "hypervolume"): 6,
                 ("non-stationary", "sum_of_medians"): 7, ("non-stationary", "hypervolume"): 8}
# SPEC 8: Tables 5-8, means over 15 runs (the paper prints no std for them), from each
# method's own module (``Method.paper``): {condition: {metric: {env: {method: mean}}}}.
PAPER_TABLES: Dict[str, Dict[str, Dict[str, Dict[str, float]]]] = {c: {} for c in CONDITIONS}
for _m in methods.all_methods():
    for (_cond, _metric) in TABLE_NUMBERS:
        for _env, _value in _m.paper.get(_metric, {}).get(_cond, {}).items():
            PAPER_TABLES[_cond].setdefault(_metric, {}).setdefault(_env, {})[_m.name] = _value


def default_methods() -> tuple:
    """``experiment2``'s methods when none are named: the ones the paper reports Tables 5-8
    for (OLS, TLO, IM-MORL) and the reference row (null: a fresh table, whose greedy policy is
    the random walk the cell scores start from; SPEC 7). Any registered method may be asked for."""
    ref = methods.reference()
    return methods.paper_methods("sum_of_medians") + ((ref,) if ref else ())


def experiment2(
    env_name: str,
    condition: str,
    *,
    seeds: int = 15,
    key: int = 0,
    methods: Optional[Sequence[str]] = None,
    devices="all",
    **overrides,
) -> dict:
    """Runs Experiment 2 on one env in one condition (through ``jobs.run``; paper section 5.1.2,
    SPEC 7).

    Args:
        env_name: a registered env (``immorl_jax.envs.names()``, or an alias ``immorl_jax.make`` knows).
        condition: ``"stationary"`` or ``"non-stationary"`` (25% of the objects move every 100
            episodes, in training and test alike).
        seeds: runs per method (paper: 15).
        key: master PRNG seed; run i of every method uses ``split(key(key), seeds)[i]``.
        methods: registered method names (``immorl_jax.methods.names()``; default:
            ``default_methods()``, the paper's three and null).
        devices: ``"all"`` local devices or a count (results do not depend on it).
        **overrides: ``IMMORLConfig`` field names (``n_episodes``, ``test_preferences``,
            ``episodes_per_weight``, ``coverage_set_size``, ``ols_epsilon``, ``layout``, ...).

    Returns:
        A dict with ``env``, ``condition``, ``seeds``, ``key``, ``config``,
        ``test_preferences`` ((T, M) list for the fixed set, (seeds, T, M) for per-run
        draws; shared by every method), ``oracle`` (per run ``zero_shot`` and ``adaptation``:
        the sums over the test preferences of the optimum, ``experiments.compare``),
        ``paired_tests`` (``{metric: {"a vs b": {"mean_difference", "ci95", "p_t",
        "p_wilcoxon", "n"}}}`` for every pair of methods, ``metrics.paired_test``: the verdicts'
        statistics), ``p_values``
        (``{metric: {"a vs b": Welch p}}`` for every pair of methods), ``paper`` (Tables 5-8's
        means for this env and condition) and, per method: ``sum_of_medians``,
        ``hypervolume``, ``expected_utility``, ``zero_shot`` (the sum over the test
        preferences of the start policies' greedy values), ``early_adaptation`` (of the mean
        of their first 25 episodes) and, for an env with an oracle, ``zero_shot_score`` and
        ``adaptation_score`` (the run score of the start policies' and the adapted tables'
        greedy values, the ratio of their sums over the preferences: 0 the random walk's, 1
        the oracle's; ``experiments.compare.scores``) (lists of
        per-run floats);
        ``bank_replacements`` for IM-MORL and RM-MORL (per run); ``mean`` and ``std``
        (``{metric: float}``, std with ddof 1), ``per_preference_median`` ((seeds, T) list;
        Figures 11 and 13), ``records`` (``{"train", "test", "held"}``: the result's records
        as numpy arrays), ``seconds`` (wall time of its compiled call, compilation included)
        and ``result`` (its ``jobs.run`` result, the one schema); for OLS also
        ``solver_calls`` (per run, how many of its ``n_episodes / episodes_per_weight`` calls
        it made before its queue emptied).
    """
    from immorl_jax import methods as registry
    from immorl_jax.experiments import jobs

    methods = default_methods() if methods is None else methods
    validation.check_choice("condition", condition, CONDITIONS)
    seeds = validation.check_positive_int("seeds", seeds)
    if seeds < 2:
        raise ValueError(f"seeds must be >= 2 for the t-tests between methods, got {seeds}")
    validation.check_int_seed("key", key)
    if isinstance(methods, str) or not methods:
        raise ValueError(f"methods must be a non-empty list of method names, got {methods!r}")
    for m in methods:
        validation.check_choice("method", m, registry.names())
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods must not repeat a name, got {list(methods)}")
    validation.check_known_keys("override", overrides, tuple(f for f in field_names() if f not in ("method", "condition")))
    # each method's config built with it, so that only the checks of the methods asked for apply
    job_list = [jobs.Job(env_name, preset("default", method=m, condition=condition, **overrides), seeds=seeds, key=int(key))
                for m in methods]
    done = jobs.run(job_list, devices=devices)

    result = {"env": done[0]["env"], "condition": condition, "seeds": seeds, "key": int(key),
              "config": done[0]["config"]}
    compared = compare.compare(dict(zip(methods, done)))
    for method, r in zip(methods, done):
        per_seed = {m: r["metrics"][m] for m in TEST_METRICS}
        per_seed.update(compared["scores"].get(method, {}))
        entry = dict(per_seed)
        entry["mean"] = {m: compare.mean_std(v)[0] for m, v in per_seed.items()}
        entry["std"] = {m: compare.mean_std(v)[1] for m, v in per_seed.items()}
        entry["per_preference_median"] = r["per_preference_median"]
        for extra in ("solver_calls", "bank_replacements"):
            if extra in r:
                entry[extra] = r[extra]
        entry["records"] = jobs.records_arrays(r)
        entry["seconds"] = r["seconds"]["group"]
        entry["result"] = r
        result[method] = entry
    result["test_preferences"] = done[0]["test_preferences"]
    result["oracle"] = compared["oracle"]
    result["paired_tests"] = compared["paired_tests"]
    # Welch's test only beside the paper's own numbers, as the paper reports them
    result["p_values"] = {
        metric: {f"{a} vs {b}": metrics.welch_t_test(result[a][metric], result[b][metric])
                 for a, b in itertools.combinations(methods, 2)}
        for metric in PAPER_METRICS
    }
    paper = PAPER_TABLES[condition]
    result["paper"] = {metric: paper[metric].get(result["env"]) for metric in paper}
    return result


def _decimals(*xs: float) -> int:
    big = max(abs(x) for x in xs if np.isfinite(x)) if any(np.isfinite(x) for x in xs) else 0.0
    return 0 if big >= 100 else 1 if big >= 10 else 2 if big >= 0.1 else 3


def format_tables(results: Sequence[dict]) -> str:
    """Tables 5-8 for ``results`` (``experiment2`` dicts), ours (mean +- std) beside the paper's."""
    blocks = []
    for condition, metric in TABLE_NUMBERS:
        rows = [r for r in results if r["condition"] == condition]
        if not rows:
            continue
        methods_here = [m for m in methods.names() if m in rows[0]]
        reported = methods.paper_methods(metric)
        # The paper's claims compare its proposed method with each baseline.
        proposed = [m.name for m in methods.with_role("proposed")][:1]
        pairs = [(p, b.name) for p in proposed for b in methods.with_role("baseline")]
        label = lambda m: methods.get(m).label  # noqa: E731
        title = f"Table {TABLE_NUMBERS[condition, metric]}: {metric.replace('_', ' ')}, {condition} (ours: mean +- std over runs)"
        head = f"{'env':<5}" + "".join(f" {label(m) + ' (ours)':>20}" for m in methods_here) + \
            "".join(f" {label(m) + ' (paper)':>16}" for m in reported) + \
            "".join(f" {'p ' + label(p) + ' vs ' + label(b):>18}" for p, b in pairs)
        lines = [title, head, "-" * len(head)]
        for r in rows:
            ours = ""
            for m in methods_here:
                mean, std = r[m]["mean"][metric], r[m]["std"][metric]
                d = _decimals(mean)
                ours += f" {f'{mean:.{d}f} +- {std:.{d}f}':>20}"
            paper = r["paper"].get(metric) or {}
            theirs = "".join(f" {paper.get(m, float('nan')):>16.4g}" for m in reported)
            ps = r["p_values"][metric]
            pv = "".join(f" {ps.get(f'{b} vs {p}', ps.get(f'{p} vs {b}', float('nan'))):>18.2g}" for p, b in pairs)
            lines.append(f"{r['env']:<5}{ours}{theirs}{pv}")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)
