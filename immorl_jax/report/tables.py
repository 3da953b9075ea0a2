"""The reproduction report's tables in Markdown: ours beside the paper's (SPEC 8), with Welch
p-values and one sentence per table on whether the paper's claim holds in our runs.

Input everywhere: ``runs``, a dict ``{(env, method, condition): result}`` of ``jobs`` results.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from immorl_jax import metrics
from immorl_jax.experiments.exp1 import PAPER_TABLE_4
from immorl_jax.experiments.exp2 import PAPER_TABLES, TABLE_NUMBERS

ALPHA = 0.05  # the significance level of every verdict
ENV_ORDER = ("sar", "dst", "rg")
METHOD_ORDER = ("ols", "tlo", "im-morl", "rm-morl")
NAMES = {"ols": "OLS", "tlo": "TLO", "im-morl": "IM-MORL", "rm-morl": "RM-MORL"}
METRIC_NAMES = {"sum_of_medians": "sum of median rewards", "hypervolume": "hypervolume",
                "expected_utility": "expected utility", "prediction_error": "prediction error (%)"}
# What the paper claims in each table (section 5.3), in words and as a test on our runs.
CLAIMS = {
    4: "IM-MORL's reward predictor is more accurate than RM-MORL's (lower prediction error)",
    5: "in a stationary world IM-MORL is on par with OLS and TLO (the paper's means lie within 3 %)",
    6: "in a stationary world IM-MORL's hypervolume is close to OLS's and TLO's (a little below)",
    7: "in a non-stationary world IM-MORL collects more reward than OLS and TLO",
    8: "in a non-stationary world IM-MORL's coverage set has a larger hypervolume than OLS's and TLO's",
}

TESTS = {
    4: f"IM-MORL's mean below RM-MORL's with p < {ALPHA} (Welch)",
    5: f"IM-MORL not significantly below either baseline (ahead, or p >= {ALPHA}, Welch)",
    7: f"IM-MORL's mean above both baselines' with p < {ALPHA} against each (Welch)",
}
TESTS[6], TESTS[8] = TESTS[5], TESTS[7]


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
    if not holds:
        return f"*Claim ({CLAIMS[table]}): not testable, the runs it needs are missing.*"
    yes = [e.upper() for e, h in holds.items() if h]
    no = [e.upper() for e, h in holds.items() if not h]
    status = "holds" if not no else "does not hold" if not yes else "holds in part"
    where = "; ".join(([f"it holds on {', '.join(yes)}"] if yes else []) + ([f"it fails on {', '.join(no)}"] if no else []))
    return (f"**The paper's claim {status}** in our runs: {CLAIMS[table]}. Test: {TESTS[table]}; "
            f"{where}.")


def table4(runs) -> Tuple[str, Dict[str, bool]]:
    """Table 4 from the stationary IM-MORL and RM-MORL runs (Experiment 1)."""
    lines = ["| env | IM-MORL (ours) | RM-MORL (ours) | p (Welch) | IM-MORL (paper) | RM-MORL (paper) |",
             "|---|---|---|---|---|---|"]
    holds = {}
    for env in _envs(runs):
        im, rm = runs.get((env, "im-morl", "stationary")), runs.get((env, "rm-morl", "stationary"))
        if im is None or rm is None:
            continue
        p = _p(im, rm, "prediction_error")
        paper = PAPER_TABLE_4.get(env, {})
        cell = lambda r: fmt(r["mean"]["prediction_error"], r["std"]["prediction_error"])  # noqa: E731
        pap = lambda m: fmt(*paper[m]) if m in paper else "–"  # noqa: E731
        lines.append(f"| {env.upper()} | {cell(im)} | {cell(rm)} | {p:.2g} | {pap('im-morl')} | {pap('rm-morl')} |")
        holds[env] = im["mean"]["prediction_error"] < rm["mean"]["prediction_error"] and p < ALPHA
    return "\n".join(lines), holds


def table_exp2(runs, condition: str, metric: str) -> Tuple[str, Dict[str, bool]]:
    """Table 5, 6, 7 or 8: every method's ``metric`` in ``condition``."""
    methods = [m for m in METHOD_ORDER if any(k[1] == m and k[2] == condition for k in runs)]
    paper_methods = ("ols", "tlo", "im-morl")
    head = ["env"] + [f"{NAMES[m]} (ours)" for m in methods] + [f"{NAMES[m]} (paper)" for m in paper_methods] + \
        ["p IM vs OLS", "p IM vs TLO"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    holds = {}
    for env in _envs(runs):
        rs = {m: runs.get((env, m, condition)) for m in methods}
        if not any(rs.values()):
            continue
        ours = [fmt(r["mean"][metric], r["std"][metric]) if r else "–" for r in rs.values()]
        paper = (PAPER_TABLES[condition][metric]).get(env, {})
        theirs = [fmt(paper[m], None) if m in paper else "–" for m in paper_methods]
        im = rs.get("im-morl")
        ps = {b: _p(im, rs[b], metric) if im and rs.get(b) else float("nan") for b in ("ols", "tlo")}
        lines.append("| " + " | ".join([env.upper(), *ours, *theirs] + [f"{ps[b]:.2g}" for b in ("ols", "tlo")]) + " |")
        if im and rs.get("ols") and rs.get("tlo"):
            ahead = {b: im["mean"][metric] > rs[b]["mean"][metric] for b in ("ols", "tlo")}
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
        title = f"Table {number}: {METRIC_NAMES[metric]}, {condition} (mean ± std over runs; Experiment 2)"
        out.append((number, title, t, _verdict(number, holds)))
    return out


def ablation_table(results: Sequence[dict], baseline: int = 0) -> str:
    """One row per variant: each metric's mean ± std and its Welch p against variant ``baseline``."""
    names = [m for m in METRIC_NAMES if all(m in r["metrics"] for r in results)]
    head = ["variant"] + [METRIC_NAMES[m] for m in names] + [f"p: {METRIC_NAMES[m]}" for m in names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        cells = [fmt(r["mean"][m], r["std"][m]) for m in names]
        ps = [("–" if r is results[baseline] else f"{_p(r, results[baseline], m):.2g}") for m in names]
        lines.append("| " + " | ".join([r["label"], *cells, *ps]) + " |")
    return "\n".join(lines)
