"""The reproduction report's tables in Markdown: ours beside the paper's (SPEC 8), with Welch
p-values and one sentence per table on whether the paper's claim holds in our runs.

Input everywhere: ``runs``, a dict ``{(env, method, condition): result}`` of ``jobs`` results.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from immorl_jax import methods, metrics
from immorl_jax.experiments.exp1 import PAPER_TABLE_4, predicting_methods
from immorl_jax.experiments.exp2 import PAPER_TABLES, TABLE_NUMBERS
from immorl_jax.experiments.protocol import TEST_METRICS

ALPHA = 0.05  # the significance level of every verdict
ENV_ORDER = ("sar", "dst", "rg")


def metric_names() -> Dict[str, str]:
    """Every metric's printed name, in table order: the test phase's (``protocol.TEST_METRICS``),
    then the registered methods' own (``Method.metric_labels``)."""
    names = {name: m.label for name, m in TEST_METRICS.items()}
    for method in methods.all_methods():
        names.update({k: v for k, v in method.metric_labels.items() if k not in names})
    return names

# What the paper claims in each table (section 5.3), in words and as a test on our runs. The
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
    4: "{proposed}'s mean below {control}'s with p < {alpha} (Welch)",
    5: "{proposed} not significantly below either baseline (ahead, or p >= {alpha}, Welch)",
    7: "{proposed}'s mean above both baselines' with p < {alpha} against each (Welch)",
}
TESTS[6], TESTS[8] = TESTS[5], TESTS[7]


def label(name: str) -> str:
    """How tables and figures print a method (its registered label; the name itself for a
    method a results folder holds but this installation has not registered)."""
    return methods.get(name).label if name in methods.names() else name


def method_order(present) -> List[str]:
    """``present`` method names in the registry's table order (unregistered ones last)."""
    known = [m for m in methods.names() if m in present]
    return known + sorted(set(present) - set(known))


def _role(role: str) -> List[str]:
    return [m.name for m in methods.with_role(role)]


def _words() -> Dict[str, str]:
    proposed, control, baselines = _role("proposed")[:1], _role("control")[:1], _role("baseline")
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
    return metrics.welch_t_test(a["metrics"][metric], b["metrics"][metric])


def _envs(runs) -> List[str]:
    present = {e for e, _, _ in runs}
    return [e for e in ENV_ORDER if e in present] + sorted(present - set(ENV_ORDER))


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
    """Table 4 from the stationary runs of the proposed method and its control (Experiment 1)."""
    holds = {}
    pair = predicting_methods()
    if len(pair) < 2:
        return "", holds
    a, b = pair
    la, lb = label(a), label(b)
    lines = [f"| env | {la} (ours) | {lb} (ours) | p (Welch) | {la} (paper) | {lb} (paper) |",
             "|---|---|---|---|---|---|"]
    for env in _envs(runs):
        im, rm = runs.get((env, a, "stationary")), runs.get((env, b, "stationary"))
        if im is None or rm is None:
            continue
        p = _p(im, rm, "prediction_error")
        paper = PAPER_TABLE_4.get(env, {})
        cell = lambda r: fmt(r["mean"]["prediction_error"], r["std"]["prediction_error"])  # noqa: E731
        pap = lambda m: fmt(*paper[m]) if m in paper else "–"  # noqa: E731
        lines.append(f"| {env.upper()} | {cell(im)} | {cell(rm)} | {p:.2g} | {pap(a)} | {pap(b)} |")
        holds[env] = im["mean"]["prediction_error"] < rm["mean"]["prediction_error"] and p < ALPHA
    return "\n".join(lines), holds


def table_exp2(runs, condition: str, metric: str) -> Tuple[str, Dict[str, bool]]:
    """Table 5, 6, 7 or 8: every method's ``metric`` in ``condition``."""
    present = method_order({k[1] for k in runs if k[2] == condition})
    paper_methods = [m for m in methods.names() if metric in methods.get(m).paper]
    proposed = _role("proposed")[:1]
    baselines = _role("baseline")
    head = ["env"] + [f"{label(m)} (ours)" for m in present] + [f"{label(m)} (paper)" for m in paper_methods] + \
        [f"p {label(p)} vs {label(b)}" for p in proposed for b in baselines]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    holds = {}
    for env in _envs(runs):
        rs = {m: runs.get((env, m, condition)) for m in present}
        if not any(rs.values()):
            continue
        ours = [fmt(r["mean"][metric], r["std"][metric]) if r else "–" for r in rs.values()]
        paper = (PAPER_TABLES[condition].get(metric) or {}).get(env, {})
        theirs = [fmt(paper[m], None) if m in paper else "–" for m in paper_methods]
        im = rs.get(proposed[0]) if proposed else None
        ps = {b: _p(im, rs[b], metric) if im and rs.get(b) else float("nan") for b in baselines}
        lines.append("| " + " | ".join([env.upper(), *ours, *theirs] + [f"{ps[b]:.2g}" for b in baselines]) + " |")
        if im and baselines and all(rs.get(b) for b in baselines):
            ahead = {b: im["mean"][metric] > rs[b]["mean"][metric] for b in baselines}
            if condition == "stationary":  # on par: not significantly behind either baseline
                holds[env] = all(ahead[b] or ps[b] >= ALPHA for b in ps)
            else:  # ahead of both, significantly
                holds[env] = all(ahead[b] and ps[b] < ALPHA for b in ps)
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
