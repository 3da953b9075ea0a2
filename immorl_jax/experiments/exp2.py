"""Experiment 2 (paper section 5.1.2; Tables 5-8, Figures 11-14): OLS, TLO and IM-MORL, trained
for 2,500 episodes and tested for 2,500 more at ten uniform preferences, stationary or
non-stationary.

For one (env, condition), ``experiment2`` runs every method for ``seeds`` runs, each method's
runs one compiled program (``methods.run_seeds``; the two conditions share it), and scores the
test phase (SPEC 7): the sum over the ten test preferences of the median scalarized episode
return, the hypervolume of the ten mean vector returns scaled by the env's objective bounds
(moocore), and the expected utility of those points over a uniform weight grid (as
morl-baselines reports it; the paper has none). Run i of every method shares its key: the same
layout, the same moves and the same ten test preferences.

From a shell, every env and condition with Tables 5-8 printed beside the paper's (results
written after each (env, condition), so an interrupted run keeps the finished ones)::

    python -m immorl_jax.experiments.exp2 --seeds 15 --out results/experiment2.json
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import itertools
import sys
import time
from typing import Dict, Sequence

import immorl_jax  # noqa: F401  (sets up the host devices before jax starts)
import jax
import numpy as np

from immorl_jax import envs, metrics, validation
from immorl_jax.experiments.store import write_json
from immorl_jax.experiments.config import CONDITIONS, FIELDS, METHODS as ALL_METHODS, preset
from immorl_jax.experiments.methods import run_seeds

METHODS = ("ols", "tlo", "im-morl")  # the paper's three; "rm-morl" may be asked for too
METRICS = ("sum_of_medians", "hypervolume", "expected_utility")
EU_DIVISIONS = 10  # expected utility over simplex_grid(M, 10): 11 weights for M=2, 66 for M=3

# SPEC 8: Tables 5-8, means over 15 runs (the paper prints no std for them).
PAPER_TABLES: Dict[str, Dict[str, Dict[str, Dict[str, float]]]] = {
    "stationary": {
        "sum_of_medians": {  # Table 5
            "sar": {"ols": 125.3, "tlo": 124.7, "im-morl": 123.9},
            "dst": {"ols": 539.4, "tlo": 536.7, "im-morl": 535.2},
            "rg": {"ols": 18.1, "tlo": 17.5, "im-morl": 16.9},
        },
        "hypervolume": {  # Table 6
            "sar": {"ols": 0.73, "tlo": 0.67, "im-morl": 0.65},
            "dst": {"ols": 0.82, "tlo": 0.85, "im-morl": 0.75},
            "rg": {"ols": 0.55, "tlo": 0.58, "im-morl": 0.48},
        },
    },
    "non-stationary": {
        "sum_of_medians": {  # Table 7
            "sar": {"ols": 60.1, "tlo": 56.7, "im-morl": 95.4},
            "dst": {"ols": 314.2, "tlo": 295.6, "im-morl": 444.8},
            "rg": {"ols": 12.2, "tlo": 11.8, "im-morl": 15.3},
        },
        "hypervolume": {  # Table 8
            "sar": {"ols": 0.52, "tlo": 0.57, "im-morl": 0.81},
            "dst": {"ols": 0.53, "tlo": 0.48, "im-morl": 0.87},
            "rg": {"ols": 0.31, "tlo": 0.38, "im-morl": 0.65},
        },
    },
}
TABLE_NUMBERS = {("stationary", "sum_of_medians"): 5, ("stationary", "hypervolume"): 6,
                 ("non-stationary", "sum_of_medians"): 7, ("non-stationary", "hypervolume"): 8}
OVERRIDABLE = tuple(f for f in FIELDS if f not in ("method", "condition"))


def score(test, objective_bounds, n_objectives: int) -> Dict[str, np.ndarray]:
    """The three metrics per run from ``TestRecords`` (numpy, leading seed axis).

    Returns ``{"sum_of_medians", "hypervolume", "expected_utility"}`` as (seeds,) arrays and
    ``"per_preference_median"`` as (seeds, T).
    """
    returns = np.asarray(test.scalar_return, np.float64)
    points = np.asarray(test.vector_return, np.float64)
    grid = metrics.simplex_grid(n_objectives, EU_DIVISIONS)
    return {
        "sum_of_medians": metrics.sum_of_medians(returns),
        "hypervolume": np.array([metrics.hypervolume(p, objective_bounds) for p in points]),
        "expected_utility": np.array([metrics.expected_utility(p, grid) for p in points]),
        "per_preference_median": np.median(returns, axis=-1),
    }


def experiment2(
    env_name: str,
    condition: str,
    *,
    seeds: int = 15,
    key: int = 0,
    methods: Sequence[str] = METHODS,
    devices="all",
    **overrides,
) -> dict:
    """Runs Experiment 2 on one env in one condition.

    Args:
        env_name: ``"sar"``, ``"dst"`` or ``"rg"`` (or an alias ``immorl_jax.make`` knows).
        condition: ``"stationary"`` or ``"non-stationary"`` (25% of the objects move every 100
            episodes, in training and test alike).
        seeds: runs per method (paper: 15).
        key: master PRNG seed; run i of every method uses ``split(key(key), seeds)[i]``.
        methods: any of ``"ols"``, ``"tlo"``, ``"im-morl"``, ``"rm-morl"`` (default: the paper's three).
        devices: ``"all"`` local devices or a count (results do not depend on it).
        **overrides: ``IMMORLConfig`` field names (``n_episodes``, ``test_preferences``,
            ``episodes_per_weight``, ``coverage_set_size``, ``ols_epsilon``, ``layout``, ...).

    Returns:
        A dict with ``env``, ``condition``, ``seeds``, ``key``, ``config``,
        ``test_preferences`` ((seeds, T, M) list, shared by every method), ``p_values``
        (``{metric: {"a vs b": Welch p}}`` for every pair of methods), ``paper`` (Tables 5-8's
        means for this env and condition) and, per method: ``sum_of_medians``,
        ``hypervolume``, ``expected_utility`` (lists of per-run floats), ``mean`` and ``std``
        (``{metric: float}``, std with ddof 1), ``per_preference_median`` ((seeds, T) list;
        Figures 11 and 13), ``records`` (the raw ``MethodRun`` as numpy arrays) and
        ``seconds`` (wall time, compilation included); for OLS also ``solver_calls`` (per run,
        how many of its ``n_episodes / episodes_per_weight`` calls it made before its queue
        emptied).
    """
    validation.check_choice("condition", condition, CONDITIONS)
    seeds = validation.check_positive_int("seeds", seeds)
    if seeds < 2:
        raise ValueError(f"seeds must be >= 2 for the t-tests between methods, got {seeds}")
    if isinstance(key, bool) or not isinstance(key, (int, np.integer)):
        raise ValueError(f"key must be an integer seed, got {key!r}")
    if isinstance(methods, str) or not methods:
        raise ValueError(f"methods must be a non-empty list of method names, got {methods!r}")
    for m in methods:
        validation.check_choice("method", m, ALL_METHODS)
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods must not repeat a name, got {list(methods)}")
    validation.check_known_keys("override", overrides, OVERRIDABLE)
    config = preset("default", condition=condition, **overrides)
    env, params = envs.make(env_name, layout=config.layout)
    keys = jax.random.split(jax.random.key(int(key)), seeds)

    result = {"env": env.name, "condition": condition, "seeds": seeds, "key": int(key),
              "config": dataclasses.asdict(config)}
    prefs = None
    for method in methods:
        start = time.perf_counter()
        out = jax.tree_util.tree_map(np.asarray, run_seeds(keys, env, params, config.replace(method=method), devices))
        seconds = time.perf_counter() - start
        scores = score(out.test, env.objective_bounds, env.n_objectives)
        entry = {m: scores[m].tolist() for m in METRICS}
        entry["mean"] = {m: float(np.mean(scores[m])) for m in METRICS}
        entry["std"] = {m: float(np.std(scores[m], ddof=1)) for m in METRICS}
        entry["per_preference_median"] = scores["per_preference_median"].tolist()
        if method == "ols":  # OLS stops when its queue empties: how much of the budget it used
            entry["solver_calls"] = out.train.active.sum(axis=-1).tolist()
        entry["records"] = out
        entry["seconds"] = seconds
        result[method] = entry
        prefs = out.test.preference if prefs is None else prefs
    result["test_preferences"] = prefs.tolist()
    result["p_values"] = {
        metric: {f"{a} vs {b}": metrics.welch_t_test(result[a][metric], result[b][metric])
                 for a, b in itertools.combinations(methods, 2)}
        for metric in METRICS
    }
    paper = PAPER_TABLES[condition]
    result["paper"] = {metric: paper[metric].get(env.name) for metric in paper}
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
        methods = [m for m in METHODS + ("rm-morl",) if m in rows[0]]
        title = f"Table {TABLE_NUMBERS[condition, metric]}: {metric.replace('_', ' ')}, {condition} (ours: mean +- std over runs)"
        head = f"{'env':<5}" + "".join(f" {m.upper() + ' (ours)':>20}" for m in methods) + \
            "".join(f" {m.upper() + ' (paper)':>16}" for m in METHODS) + f" {'p IM vs OLS':>12} {'p IM vs TLO':>12}"
        lines = [title, head, "-" * len(head)]
        for r in rows:
            ours = ""
            for m in methods:
                mean, std = r[m]["mean"][metric], r[m]["std"][metric]
                d = _decimals(mean)
                ours += f" {f'{mean:.{d}f} +- {std:.{d}f}':>20}"
            paper = r["paper"].get(metric) or {}
            theirs = "".join(f" {paper.get(m, float('nan')):>16.4g}" for m in METHODS)
            ps = r["p_values"][metric]
            pv = "".join(f" {ps.get(k, float('nan')):>12.2g}" for k in ("ols vs im-morl", "tlo vs im-morl"))
            lines.append(f"{r['env']:<5}{ours}{theirs}{pv}")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def _summary(result: dict) -> dict:
    """``result`` without the bulky records, JSON-ready."""
    out = {k: v for k, v in result.items() if k not in ALL_METHODS}
    for m in ALL_METHODS:
        if m in result:
            out[m] = {k: v for k, v in result[m].items() if k != "records"}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m immorl_jax.experiments.exp2",
        description="Experiment 2 (paper Tables 5-8): OLS, TLO and IM-MORL on ten test preferences.",
    )
    p.add_argument("--envs", nargs="+", default=["sar", "dst", "rg"], choices=envs.ENV_NAMES)
    p.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS)
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=ALL_METHODS)
    p.add_argument("--seeds", type=int, default=15, help="runs per method (default: 15)")
    p.add_argument("--key", type=int, default=0, help="master PRNG seed (default: 0)")
    p.add_argument("--episodes", type=int, default=None, help="training episodes per run (default: 2500)")
    p.add_argument("--out", default=None, help="JSON file for the results, rewritten after each (env, condition)")
    p.add_argument("--set", nargs="+", default=[], metavar="FIELD=VALUE",
                   help="IMMORLConfig overrides, e.g. --set test_preferences=5 ols_epsilon=0.1")
    args = p.parse_args(argv)
    overrides = {} if args.episodes is None else {"n_episodes": args.episodes}
    for item in args.set:
        field, sep, text = item.partition("=")
        if not sep:
            p.error(f"--set: expected FIELD=VALUE, got {item!r}")
        try:
            overrides[field] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            overrides[field] = text  # a name such as layout=random
    done = []
    try:
        for name in args.envs:
            for condition in args.conditions:
                r = experiment2(name, condition, seeds=args.seeds, key=args.key, methods=args.methods, **overrides)
                done.append(r)
                print(f"{name} {condition}: " + ", ".join(
                    f"{m} {r[m]['mean']['sum_of_medians']:.1f} / {r[m]['mean']['hypervolume']:.2f} "
                    f"({r[m]['seconds']:.1f} s)" for m in args.methods), flush=True)
                if args.out:
                    write_json(args.out, [_summary(x) for x in done])
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_tables(done))
    return 0


if __name__ == "__main__":
    sys.exit(main())
