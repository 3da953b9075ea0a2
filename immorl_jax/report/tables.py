"""The reproduction report's tables in Markdown: ours beside the paper's (SPEC 8), and one
sentence per table on whether the paper's claim holds in our runs.

The verdicts come from paired comparisons (SPEC 7; ``experiments.claims``): run i of every
method shares its key, so the proposed method is compared with each other method on the per-run
differences, and each comparison gets one of four words, "better", "worse", "equivalent"
(within the claim's margin) or "inconclusive"; the tables print the mean difference, its 95 %
bootstrap interval and the paired t-test's and Wilcoxon's p beside the word. Welch's test
appears only beside the paper's own numbers, as the paper reports it. The tables of our own
cell scores (SPEC 7) are in ``report.score_tables``.

Input everywhere: ``runs``, a dict ``{(env, method, condition): result}`` of ``jobs`` results.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from immorl_jax import envs, methods, metrics
from immorl_jax.experiments import claims
from immorl_jax.experiments import compare as compare_mod
from immorl_jax.experiments.exp1 import PAPER_TABLE_4, predicting_methods
from immorl_jax.experiments.exp2 import PAPER_TABLES, TABLE_NUMBERS
from immorl_jax.experiments.protocol import TEST_METRICS

ALPHA = claims.ALPHA  # the significance level of every verdict


def env_order(present) -> list[str]:
    """``present`` env names in the registry's table order (``envs.names()``); envs a results
    folder holds but this installation has not registered come last, by name."""
    known = [e for e in envs.names() if e in present]
    return known + sorted(set(present) - set(known))


def oracle_bound(env: str) -> str | None:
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


def metric_names() -> dict[str, str]:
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
# How a direction is tested (SPEC 7's verdict words; ``claims.EXPECTED``), for the table
# verdicts and the robustness study's claims.
DIRECTION_TESTS = {
    "below": "\"better\" against each, i.e. lower (the paired 95 % t interval of the mean difference below 0)",
    "above": "\"better\" against each (the paired 95 % t interval of the mean difference above 0)",
    "on par": "\"equivalent\" to each (paired TOST at alpha {alpha}: the 90 % t interval of the mean difference "
              "inside ±margin, and the 95 % one not excluding 0)",
}


# the claim (experiments.claims) each of Tables 4-8 tests
CLAIM_OF = {(c.condition, c.metric): c.name for c in claims.CLAIMS if c.metric in ("sum_of_medians", "hypervolume")}
TABLE_CLAIM = {4: "table-4", **{n: CLAIM_OF[k] for k, n in TABLE_NUMBERS.items()}}


def label(name: str) -> str:
    """How tables and figures print a method (its registered label; the name itself for a
    method a results folder holds but this installation has not registered)."""
    return methods.get(name).label if name in methods.names() else name


def method_order(present) -> list[str]:
    """``present`` method names in the registry's table order (unregistered ones last)."""
    known = [m for m in methods.names() if m in present]
    return known + sorted(set(present) - set(known))


def _words() -> dict[str, str]:
    proposed, control, baselines = claims.roles("proposed")[:1], claims.roles("control")[:1], claims.roles("baseline")
    names = [label(b) for b in baselines]
    both = " and ".join(names)
    return {"proposed": label(proposed[0]) if proposed else "the proposed method",
            "control": label(control[0]) if control else "its control",
            "baselines": both, "baselines_s": " and ".join(f"{n}'s" for n in names), "alpha": ALPHA}


def fmt(mean: float, std: float | None) -> str:
    big = abs(mean) if np.isfinite(mean) else 0.0
    d = 0 if big >= 100 else 1 if big >= 10 else 2 if big >= 0.1 else 3
    return f"{mean:.{d}f}" + ("" if std is None else f" ± {std:.{d}f}")


def _p(a: dict, b: dict, metric: str) -> float:
    """Welch's p (only beside the paper's numbers, and for ablations)."""
    return metrics.welch_t_test(a["metrics"][metric], b["metrics"][metric])


def paired(a: dict, b: dict, metric: str) -> dict | None:
    """``metrics.paired_test`` of ``a`` against ``b`` on ``metric`` (per-run lists; SPEC 7's paired
    statistics) over the runs both have a value for; None when they are not results of the same
    runs, or share fewer than 2 such runs."""
    if not compare_mod.same_runs(a, b):
        return None
    return compare_mod.paired_on_common_runs(a["metrics"].get(metric), b["metrics"].get(metric))


def fmt_paired(t: dict | None) -> str:
    """``+1.2 [0.3, 2.1], p 0.01 / 0.02``: mean paired difference, its 95 % bootstrap interval,
    the paired t-test's and the Wilcoxon test's p; then, for a comparison with a ``verdict``
    (``claims.compare_pair``), ``: better``."""
    if t is None:
        return "–"
    lo, hi = t["ci95"]
    d = fmt(t["mean_difference"], None)
    runs = f" ({t['n']} runs)" if t.get("left_out") else ""
    word = f": **{t['verdict']}**" if t.get("verdict") else ""
    return f"{d} [{fmt(lo, None)}, {fmt(hi, None)}], p {t['p_t']:.2g} / {t['p_wilcoxon']:.2g}{runs}{word}"


def envs_of(runs) -> list[str]:
    """The envs of ``runs`` (``{(env, method, condition): result}``) in table order."""
    return env_order({e for e, _, _ in runs})


def test_words(claim: claims.Claim) -> str:
    """How ``claim`` is decided, in words: the word it needs from every comparison and its margin."""
    others = " and ".join(label(m) for m in claims.roles(claim.against)) or claim.against
    proposed = (claims.roles(methods.PROPOSED) or ["the proposed method"])[0]
    return (f"{label(proposed)} against {others}, paired run by run: the claim needs "
            + DIRECTION_TESTS[claim.direction].format(alpha=ALPHA)
            + f"; margin {claims.margin_words(claim.metric)}")


def fmt_judgement(j: claims.Judgement) -> str:
    """``**equivalent** vs TLO (margin 0.05), holds``: the decisive comparison's word."""
    return f"**{j.verdict}** vs {label(j.decisive)} (margin {fmt(j.margin, None)}), {'holds' if j.holds else 'fails'}"


def _verdict(table: int, judged: dict[str, claims.Judgement]) -> str:
    claim = CLAIMS[table].format(**_words())
    if not judged:
        return f"*Claim ({claim}): not testable, the runs or values it needs are missing.*"
    yes = [e.upper() for e, j in judged.items() if j.holds]
    no = [e.upper() for e, j in judged.items() if not j.holds]
    status = "holds" if not no else "does not hold" if not yes else "holds in part"
    where = "; ".join(([f"it holds on {', '.join(yes)}"] if yes else []) + ([f"it fails on {', '.join(no)}"] if no else []))
    words = "; ".join(f"{e.upper()}: {fmt_judgement(j)}" for e, j in judged.items())
    return (f"**The paper's claim {status}** in our runs: {claim}. Test: {test_words(claims.BY_NAME[TABLE_CLAIM[table]])}. "
            f"Verdicts: {words}; {where}.")


def table4(runs) -> tuple[str, dict[str, claims.Judgement]]:
    """Table 4 from the stationary runs of every predicting method (Experiment 1): each one's
    prediction error, and the first (the proposed method) against each other, paired; with the
    claim's judgement per env (``claims.judge``)."""
    judged: dict[str, claims.Judgement] = {}
    present = {m for _, m, c in runs if c == "stationary"}
    names = [m for m in predicting_methods() if m in present]
    if len(names) < 2:
        return "", judged
    first, others = names[0], names[1:]
    lf = label(first)
    welch = ["p (Welch, ours)"] if len(others) == 1 else [f"p (Welch, {lf} vs {label(m)})" for m in others]
    head = ([f"{label(m)} (ours)" for m in names] + [f"{lf} − {label(m)}, paired [95 % CI], p t / Wilcoxon" for m in others]
            + [f"{label(m)} (paper)" for m in names] + welch)
    lines = ["| env | " + " | ".join(head) + " |", "|" + "---|" * (len(head) + 1)]
    for env in envs_of(runs):
        rs = {m: runs.get((env, m, "stationary")) for m in names}
        if any(r is None for r in rs.values()):
            continue
        paper = PAPER_TABLE_4.get(env, {})
        j = claims.judge(claims.BY_NAME["table-4"], runs, env)  # the verdict: experiments.claims
        tests = {m: (j.tests.get(m) if j else None) or paired(rs[first], rs[m], "prediction_error") for m in others}
        row = ([fmt(rs[m]["mean"]["prediction_error"], rs[m]["std"]["prediction_error"]) for m in names]
               + [fmt_paired(tests[m]) for m in others]
               + [fmt(*paper[m]) if m in paper else "–" for m in names]
               + [f"{_p(rs[first], rs[m], 'prediction_error'):.2g}" for m in others])
        lines.append(f"| {env.upper()} | " + " | ".join(row) + " |")
        if j is not None:
            judged[env] = j
    return "\n".join(lines), judged


def table_exp2(runs, condition: str, metric: str) -> tuple[str, dict[str, claims.Judgement]]:
    """Table 5, 6, 7 or 8: every method's ``metric`` in ``condition``, and the claim's judgement
    per env (``claims.judge``)."""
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
    judged: dict[str, claims.Judgement] = {}
    for env in envs_of(runs):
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
        # the verdict: experiments.claims, the one place a claim is decided
        j = claims.judge(claims.BY_NAME[CLAIM_OF[(condition, metric)]], runs, env)
        ts = {b: (j.tests.get(b) if j else None) or (paired(im, rs[b], metric) if im and rs.get(b) else None)
              for b in baselines}
        lines.append("| " + " | ".join([env.upper(), *ours, *theirs] + [fmt_paired(ts[b]) for b in baselines]) + " |")
        if j is not None:
            judged[env] = j
    return "\n".join(lines), judged


def paper_tables(runs) -> list[tuple[int, str, str, str]]:
    """``[(number, title, markdown table, verdict sentence)]`` for Tables 4-8 (those with runs)."""
    out = []
    t, judged = table4(runs)
    if judged:
        out.append((4, "Table 4: prediction error, % (mean ± std over runs; Experiment 1)", t, _verdict(4, judged)))
    for (condition, metric), number in TABLE_NUMBERS.items():
        if not any(k[2] == condition for k in runs):
            continue
        t, judged = table_exp2(runs, condition, metric)
        title = f"Table {number}: {metric_names()[metric]}, {condition} (mean ± std over runs; Experiment 2)"
        out.append((number, title, t, _verdict(number, judged)))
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


def experience_table(runs) -> str:
    """Every env, condition and method: the environment episodes its training used, mean over
    runs (``result["episodes"]``: S-QL episodes it kept, greedy rollouts that measured a
    policy's value), and their environment steps (``result["env_steps"]``; "–" in a file
    written without them), against the ``n_episodes`` budget. A comparison is fair only at equal
    experience. Empty when no result records them (a results file written without them)."""
    rows = []
    for env in envs_of(runs):
        for condition in ("stationary", "non-stationary"):
            present = method_order({m for (e, m, c) in runs if e == env and c == condition})
            for m in present:
                r = runs[(env, m, condition)]
                used = r.get("episodes")
                if not used:
                    continue
                mean = {k: float(np.mean(v)) for k, v in used.items()}
                steps = {k: f"{float(np.mean(v)):,.0f}" for k, v in (r.get("env_steps") or {}).items()}
                rows.append(f"| {env.upper()} | {condition} | {label(m)} | {mean['learning']:,.0f} | "
                            f"{mean['evaluation']:,.0f} | {steps.get('learning', '–')} | {steps.get('evaluation', '–')} | "
                            f"{r['config']['n_episodes']:,} |")
    if not rows:
        return ""
    return "\n".join(["| env | condition | method | S-QL episodes kept (mean) | greedy evaluation rollouts (mean) "
                      "| their env steps (mean) | the rollouts' env steps (mean) | budget (n_episodes) |",
                      "|---|---|---|---|---|---|---|---|", *rows])


def claim_title(claim: dict) -> str:
    """A claim (``robustness.summary``'s) in words, with the test that decides it."""
    others = " and ".join(label(m) for m in claims.roles(claim["against"])) or claim["against"]
    proposed = (claims.roles(methods.PROPOSED) or ["the proposed method"])[0]
    words = claim["words"].format(proposed=label(proposed), others=others)
    metric = metric_names().get(claim["metric"], claim["metric"])
    return (f"{claim['name']} ({metric}): {words}. Test: {label(proposed)} against {others}, paired run by run: "
            f"the claim needs " + DIRECTION_TESTS[claim["direction"]].format(alpha=ALPHA)
            + f"; margin {claims.margin_words(claim['metric'])}")


def robustness_table(claim: dict) -> str:
    """One claim across the study: a row per setting, a column per env; each cell gives the
    decisive comparison's verdict word (SPEC 7), whether the claim holds, the decisive paired
    difference (the proposed method minus the named method), its 95 % interval and p (t /
    Wilcoxon), and for the sum of medians the margin (it depends on the env's range)."""
    envs = list(dict.fromkeys(c["env"] for c in claim["cells"]))
    settings = list(dict.fromkeys(c["setting"] for c in claim["cells"]))
    cell = {(c["setting"], c["env"]): c for c in claim["cells"]}
    lines = ["| setting | " + " | ".join(e.upper() for e in envs) + " |", "|---|" + "---|" * len(envs)]
    for s in settings:
        row = []
        for e in envs:
            c = cell.get((s, e))
            if c is None or c.get("verdict") is None:
                row.append("–")
                continue
            lo, hi = c["ci95"]
            m = f", margin {fmt(c['margin'], None)}" if claim["metric"] == "sum_of_medians" else ""
            row.append(f"{c['verdict']}, {'**holds**' if c['holds'] else 'fails'}: {fmt(c['mean_difference'], None)} "
                       f"[{fmt(lo, None)}, {fmt(hi, None)}] vs {label(c['against'])}, p {c['p_t']:.2g} / {c['p_wilcoxon']:.2g}{m}")
        lines.append(f"| `{s}` | " + " | ".join(row) + " |")
    return "\n".join(lines)
