"""The reproduction report's tables in Markdown: ours beside the paper's (SPEC 8), and one
sentence per table on whether the paper's claim holds in our runs.

The verdicts come from paired comparisons (SPEC 7; ``experiments.compare``): run i of every
method shares its key, so the proposed method is compared with each other method on the per-run
differences (mean difference, 95 % bootstrap interval, paired t-test and Wilcoxon signed-rank
p-values). Welch's test appears only beside the paper's own numbers, as the paper reports it.
Two tables of our own score what the paper's metric cannot tell apart (``quality_tables``):
the coverage set's zero-shot value and the adaptation from it, raw and normalized between the
null method (0) and the oracle (1).

Input everywhere: ``runs``, a dict ``{(env, method, condition): result}`` of ``jobs`` results.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from immorl_jax import envs, methods, metrics
from immorl_jax.experiments import claims
from immorl_jax.experiments import compare as compare_mod
from immorl_jax.experiments.exp1 import PAPER_TABLE_4, predicting_methods
from immorl_jax.experiments.exp2 import PAPER_TABLES, TABLE_NUMBERS
from immorl_jax.experiments.protocol import TEST_METRICS

ALPHA = claims.ALPHA  # the significance level of every verdict


def env_order(present) -> List[str]:
    """``present`` env names in the registry's table order (``envs.names()``); envs a results
    folder holds but this installation has not registered come last, by name."""
    known = [e for e in envs.names() if e in present]
    return known + sorted(set(present) - set(known))


def oracle_bound(env: str) -> Optional[str]:
    """Why ``env``'s oracle is only an upper bound of a tabular learner's optimum
    (``GridEnv.oracle_exact`` and ``oracle_bound_reason``; "" when it names no reason), None
    when it is exact or ``env`` is not registered here. SPEC 7: for SAR the oracle is a bound."""
    if env not in envs.names() or envs.spec(env).oracle_exact:
        return None
    return envs.spec(env).oracle_bound_reason


def oracle_label(env: str) -> str:
    """The oracle's row name: ``oracle``, or ``oracle (a bound: <why>)`` (``oracle_bound``; SPEC 7)."""
    why = oracle_bound(env)
    return "oracle" if why is None else f"oracle (a bound: {why})" if why else "oracle (a bound)"


def metric_names() -> Dict[str, str]:
    """Every metric's printed name, in table order: the test phase's (``protocol.TEST_METRICS``),
    then the registered methods' own (``Method.metric_labels``)."""
    names = {name: m.label for name, m in TEST_METRICS.items()}
    names.update(compare_mod.SCORE_LABELS)
    for method in methods.all_methods():
        names.update({k: v for k, v in method.metric_labels.items() if k not in names})
    return names

# What the paper claims in each table (sections 6.1 and 6.2), in words and as a test on our runs. The
# methods are named by role (``methods.base.ROLES``): {proposed} is the paper's method,
# {control} its random-explorer version, {baselines} the baselines it is compared with.
CLAIMS = {
    4: "{proposed}'s reward predictor is more accurate than {control}'s (lower prediction error)",
    5: "in a stationary world {proposed} is on par with {baselines} (the paper's means lie within 3 %)",
    6: "in a stationary world {proposed}'s hypervolume is close to {baselines_s} (a little below)",
    7: "in a non-stationary world {proposed} collects more reward than {baselines}",
    8: "in a non-stationary world {proposed}'s coverage set has a larger hypervolume than {baselines_s}",
}
TESTS = {
    4: "{proposed} below {control} run by run, paired t-test p < {alpha}",
    5: "{proposed} not significantly below either baseline run by run (mean paired difference >= 0, or paired t-test p >= {alpha})",
    7: "{proposed} above both baselines run by run, mean paired difference > 0 with paired t-test p < {alpha} against each",
}
TESTS[6], TESTS[8] = TESTS[5], TESTS[7]


# the claim (experiments.claims) each of Tables 5-8 tests
CLAIM_OF = {(c.condition, c.metric): c.name for c in claims.CLAIMS if c.metric in ("sum_of_medians", "hypervolume")}


def label(name: str) -> str:
    """How tables and figures print a method (its registered label; the name itself for a
    method a results folder holds but this installation has not registered)."""
    return methods.get(name).label if name in methods.names() else name


def method_order(present) -> List[str]:
    """``present`` method names in the registry's table order (unregistered ones last)."""
    known = [m for m in methods.names() if m in present]
    return known + sorted(set(present) - set(known))


def _words() -> Dict[str, str]:
    proposed, control, baselines = claims.roles("proposed")[:1], claims.roles("control")[:1], claims.roles("baseline")
    names = [label(b) for b in baselines]
    both = " and ".join(names)
    return {"proposed": label(proposed[0]) if proposed else "the proposed method",
            "control": label(control[0]) if control else "its control",
            "baselines": both, "baselines_s": " and ".join(f"{n}'s" for n in names), "alpha": ALPHA}


def fmt(mean: float, std: Optional[float]) -> str:
    big = abs(mean) if np.isfinite(mean) else 0.0
    d = 0 if big >= 100 else 1 if big >= 10 else 2 if big >= 0.1 else 3
    return f"{mean:.{d}f}" + ("" if std is None else f" ± {std:.{d}f}")


def _p(a: dict, b: dict, metric: str) -> float:
    """Welch's p (only beside the paper's numbers, and for ablations)."""
    return metrics.welch_t_test(a["metrics"][metric], b["metrics"][metric])


def paired(a: dict, b: dict, metric: str) -> Optional[dict]:
    """``metrics.paired_test`` of ``a`` against ``b`` on ``metric`` (per-run lists; SPEC 7's paired
    statistics) over the runs both have a value for; None when they are not results of the same
    runs, or share fewer than 2 such runs."""
    if not compare_mod.same_runs(a, b):
        return None
    return compare_mod.paired_on_common_runs(a["metrics"].get(metric), b["metrics"].get(metric))


def fmt_paired(t: Optional[dict]) -> str:
    """``+1.2 [0.3, 2.1], p 0.01 / 0.02``: mean paired difference, its 95 % interval, the
    paired t-test's and the Wilcoxon test's p."""
    if t is None:
        return "–"
    lo, hi = t["ci95"]
    d = fmt(t["mean_difference"], None)
    runs = f" ({t['n']} runs)" if t.get("left_out") else ""
    return f"{d} [{fmt(lo, None)}, {fmt(hi, None)}], p {t['p_t']:.2g} / {t['p_wilcoxon']:.2g}{runs}"


def _envs(runs) -> List[str]:
    return env_order({e for e, _, _ in runs})


def _verdict(table: int, holds: Dict[str, bool]) -> str:
    claim, test = CLAIMS[table].format(**_words()), TESTS[table].format(**_words())
    if not holds:
        return f"*Claim ({claim}): not testable, the runs it needs are missing.*"
    yes = [e.upper() for e, h in holds.items() if h]
    no = [e.upper() for e, h in holds.items() if not h]
    status = "holds" if not no else "does not hold" if not yes else "holds in part"
    where = "; ".join(([f"it holds on {', '.join(yes)}"] if yes else []) + ([f"it fails on {', '.join(no)}"] if no else []))
    return f"**The paper's claim {status}** in our runs: {claim}. Test: {test}; {where}."


def table4(runs) -> Tuple[str, Dict[str, bool]]:
    """Table 4 from the stationary runs of every predicting method (Experiment 1): each one's
    prediction error, and the first (the proposed method) against each other, paired."""
    holds = {}
    present = {m for _, m, c in runs if c == "stationary"}
    names = [m for m in predicting_methods() if m in present]
    if len(names) < 2:
        return "", holds
    first, others = names[0], names[1:]
    lf = label(first)
    welch = ["p (Welch, ours)"] if len(others) == 1 else [f"p (Welch, {lf} vs {label(m)})" for m in others]
    head = ([f"{label(m)} (ours)" for m in names] + [f"{lf} − {label(m)}, paired [95 % CI], p t / Wilcoxon" for m in others]
            + [f"{label(m)} (paper)" for m in names] + welch)
    lines = ["| env | " + " | ".join(head) + " |", "|" + "---|" * (len(head) + 1)]
    for env in _envs(runs):
        rs = {m: runs.get((env, m, "stationary")) for m in names}
        if any(r is None for r in rs.values()):
            continue
        paper = PAPER_TABLE_4.get(env, {})
        cell = lambda r: fmt(r["mean"]["prediction_error"], r["std"]["prediction_error"])  # noqa: E731
        pap = lambda m: fmt(*paper[m]) if m in paper else "–"  # noqa: E731
        row = ([cell(rs[m]) for m in names] + [fmt_paired(paired(rs[first], rs[m], "prediction_error")) for m in others]
               + [pap(m) for m in names] + [f"{_p(rs[first], rs[m], 'prediction_error'):.2g}" for m in others])
        lines.append(f"| {env.upper()} | " + " | ".join(row) + " |")
        j = claims.judge(claims.BY_NAME["table-4"], runs, env)  # the verdict: experiments.claims
        if j is not None:
            holds[env] = j.holds
    return "\n".join(lines), holds


def table_exp2(runs, condition: str, metric: str) -> Tuple[str, Dict[str, bool]]:
    """Table 5, 6, 7 or 8: every method's ``metric`` in ``condition``."""
    present = method_order({k[1] for k in runs if k[2] == condition})
    paper_methods = [m for m in methods.names() if metric in methods.get(m).paper]
    proposed = claims.roles("proposed")[:1]
    baselines = claims.roles("baseline")
    # the oracle as the reference of the sum of medians (the optimum's sum over the test
    # preferences; its hypervolume would need the optimal policies' vector values)
    with_oracle = metric == "sum_of_medians" and any(r.get("oracle") for k, r in runs.items() if k[2] == condition)
    head = ["env"] + [f"{label(m)} (ours)" for m in present] + (["oracle"] if with_oracle else []) + \
        [f"{label(m)} (paper)" for m in paper_methods] + \
        [f"{label(p)} − {label(b)}, paired [95 % CI], p t / Wilcoxon" for p in proposed for b in baselines]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    holds = {}
    for env in _envs(runs):
        rs = {m: runs.get((env, m, condition)) for m in present}
        if not any(rs.values()):
            continue
        ours = [fmt(r["mean"][metric], r["std"][metric]) if r else "–" for r in rs.values()]
        if with_oracle:
            ref = next((r["oracle"] for r in rs.values() if r and r.get("oracle")), None)
            ours.append(fmt(float(np.mean(ref["adaptation_sum"])), None) + (" (a bound)" if oracle_bound(env) is not None else "")
                        if ref else "–")
        paper = (PAPER_TABLES[condition].get(metric) or {}).get(env, {})
        theirs = [fmt(paper[m], None) if m in paper else "–" for m in paper_methods]
        im = rs.get(proposed[0]) if proposed else None
        ts = {b: paired(im, rs[b], metric) if im and rs.get(b) else None for b in baselines}
        lines.append("| " + " | ".join([env.upper(), *ours, *theirs] + [fmt_paired(ts[b]) for b in baselines]) + " |")
        # the verdict: experiments.claims, the one place a claim is decided
        j = claims.judge(claims.BY_NAME[CLAIM_OF[(condition, metric)]], runs, env)
        if j is not None:
            holds[env] = j.holds
    return "\n".join(lines), holds


def paper_tables(runs) -> List[Tuple[int, str, str, str]]:
    """``[(number, title, markdown table, verdict sentence)]`` for Tables 4-8 (those with runs)."""
    out = []
    t, holds = table4(runs)
    if holds:
        out.append((4, "Table 4: prediction error, % (mean ± std over runs; Experiment 1)", t, _verdict(4, holds)))
    for (condition, metric), number in TABLE_NUMBERS.items():
        if not any(k[2] == condition for k in runs):
            continue
        t, holds = table_exp2(runs, condition, metric)
        title = f"Table {number}: {metric_names()[metric]}, {condition} (mean ± std over runs; Experiment 2)"
        out.append((number, title, t, _verdict(number, holds)))
    return out


def ablation_table(results: Sequence[dict], baseline: int = 0) -> str:
    """One row per variant: each metric's mean ± std and its Welch p against variant ``baseline``."""
    labels = metric_names()
    names = [m for m in labels if all(m in r["metrics"] for r in results)]
    head = ["variant"] + [labels[m] for m in names] + [f"p: {labels[m]}" for m in names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        cells = [fmt(r["mean"][m], r["std"][m]) for m in names]
        ps = [("–" if r is results[baseline] else f"{_p(r, results[baseline], m):.2g}") for m in names]
        lines.append("| " + " | ".join([r["label"], *cells, *ps]) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------ coverage-set quality
QUALITY = {
    "coverage": ("Coverage-set quality: the zero-shot value of the start policies (greedy, no learning)",
                 "zero_shot", "zero_shot_score", "zero_shot"),
    "adaptation": ("Adaptation: the paper's 250 episodes of continued learning from them (sum of medians)",
                   "sum_of_medians", "adaptation_score", "adaptation"),
}


def scored(runs, env: str, condition: str) -> Dict[str, dict]:
    """The results of one (env, condition), each with its normalized scores added to its
    ``metrics`` and ``mean`` (``experiments.compare``; none without a null run)."""
    rs = {m: r for (e, m, c), r in runs.items() if e == env and c == condition}
    null_name = methods.reference()
    if null_name not in rs or rs[null_name].get("oracle") is None:
        return rs
    null = rs[null_name]
    out = dict(rs)
    for m, r in rs.items():
        if not compare_mod.same_runs(r, null):
            continue
        sc = compare_mod.scores(r, null)  # the scores only: no paired test is needed here
        stats = {k: compare_mod.mean_std(v) for k, v in sc.items()}
        out[m] = {**r, "metrics": {**r["metrics"], **sc},
                  "mean": {**r["mean"], **{k: float("nan") if s[0] is None else s[0] for k, s in stats.items()}},
                  "std": {**r["std"], **{k: s[1] for k, s in stats.items()}}}
    return out


def quality_table(runs, kind: str) -> str:
    """Every env, condition and method, for one of SPEC 7's two measures (zero-shot, adaptation):
    the raw sum over the test preferences (mean ± std), the normalized score (0 null, 1 oracle),
    and the proposed method's paired difference to each other method on the score; the oracle's
    sum as the reference row (``oracle_label``: "a bound" for an env whose oracle is not exact,
    SAR's, which sees the step count)."""
    _, raw, score, best = QUALITY[kind]
    proposed = (claims.roles("proposed") or [None])[0]
    lines = ["| env | condition | method | sum (mean ± std) | normalized score (mean ± std) | "
             f"{label(proposed) if proposed else 'proposed'} − method on the score, paired [95 % CI], p t / Wilcoxon |",
             "|---|---|---|---|---|---|"]
    for env in _envs(runs):
        for condition in ("stationary", "non-stationary"):
            rs = scored(runs, env, condition)
            if not rs:
                continue
            for m in method_order(rs):
                r = rs[m]
                if score not in r["mean"]:
                    sc = "–"
                elif not np.isfinite(r["mean"][score]):
                    sc = "– (null within 1 % of the optimum at every preference)"
                else:
                    sc = fmt(r["mean"][score], r["std"].get(score))
                vs = fmt_paired(paired(rs[proposed], r, score)) if proposed in rs and m != proposed else ""
                lines.append(f"| {env.upper()} | {condition} | {label(m)} | {fmt(r['mean'][raw], r['std'][raw])} | {sc} | {vs} |")
            any_r = next(iter(rs.values()))
            if any_r.get("oracle") is None:
                continue
            o = np.asarray(any_r["oracle"][f"{best}_sum"], np.float64)
            lines.append(f"| {env.upper()} | {condition} | {oracle_label(env)} | {fmt(float(o.mean()), float(o.std(ddof=1)) if o.size > 1 else None)} | 1 | |")
    return "\n".join(lines)


def quality_tables(runs) -> List[Tuple[str, str]]:
    """``[(title, markdown table)]``: coverage-set quality and adaptation (SPEC 7)."""
    if not any(r.get("oracle") for r in runs.values()):
        return []
    return [(QUALITY[k][0], quality_table(runs, k)) for k in QUALITY]


def experience_table(runs) -> str:
    """Every env, condition and method: the environment episodes its training used, mean over
    runs (``result["episodes"]``: S-QL episodes it kept, greedy rollouts that measured a
    policy's value), against the ``n_episodes`` budget. A comparison is fair only at equal
    experience. Empty when no result records them (a results file written without them)."""
    rows = []
    for env in _envs(runs):
        for condition in ("stationary", "non-stationary"):
            present = method_order({m for (e, m, c) in runs if e == env and c == condition})
            for m in present:
                r = runs[(env, m, condition)]
                used = r.get("episodes")
                if not used:
                    continue
                mean = {k: float(np.mean(v)) for k, v in used.items()}
                rows.append(f"| {env.upper()} | {condition} | {label(m)} | {mean['learning']:,.0f} | "
                            f"{mean['evaluation']:,.0f} | {r['config']['n_episodes']:,} |")
    if not rows:
        return ""
    return "\n".join(["| env | condition | method | S-QL episodes kept (mean) | greedy evaluation rollouts (mean) | budget (n_episodes) |",
                      "|---|---|---|---|---|---|", *rows])


DIRECTION_TESTS = {
    "below": "below each, mean paired difference < 0 with paired t-test p < {alpha}",
    "above": "above each, mean paired difference > 0 with paired t-test p < {alpha}",
    "on par": "significantly below neither, mean paired difference >= 0 or paired t-test p >= {alpha}",
}


def claim_title(claim: dict) -> str:
    """A claim (``robustness.summary``'s) in words, with the test that decides it."""
    others = " and ".join(label(m) for m in claims.roles(claim["against"])) or claim["against"]
    proposed = (claims.roles(methods.PROPOSED) or ["the proposed method"])[0]
    words = claim["words"].format(proposed=label(proposed), others=others)
    metric = metric_names().get(claim["metric"], claim["metric"])
    return (f"{claim['name']} ({metric}): {words}. Test: {label(proposed)} against {others}, "
            + DIRECTION_TESTS[claim["direction"]].format(alpha=ALPHA))


def robustness_table(claim: dict) -> str:
    """One claim across the study: a row per setting, a column per env; each cell holds /
    fails with the decisive paired difference (the proposed method minus the named method),
    its 95 % interval and p (t / Wilcoxon)."""
    envs = list(dict.fromkeys(c["env"] for c in claim["cells"]))
    settings = list(dict.fromkeys(c["setting"] for c in claim["cells"]))
    cell = {(c["setting"], c["env"]): c for c in claim["cells"]}
    lines = ["| setting | " + " | ".join(e.upper() for e in envs) + " |", "|---|" + "---|" * len(envs)]
    for s in settings:
        row = []
        for e in envs:
            c = cell.get((s, e))
            if c is None or c["holds"] is None:
                row.append("–")
                continue
            lo, hi = c["ci95"]
            row.append(f"{'**holds**' if c['holds'] else 'fails'}: {fmt(c['mean_difference'], None)} "
                       f"[{fmt(lo, None)}, {fmt(hi, None)}] vs {label(c['against'])}, p {c['p_t']:.2g} / {c['p_wilcoxon']:.2g}")
        lines.append(f"| `{s}` | " + " | ".join(row) + " |")
    return "\n".join(lines)
