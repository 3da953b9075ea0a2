"""The report's comparison at equal experience (SPEC 7's step budget;
``experiments.reproduce.equal_experience_jobs``): every method at one budget in environment
steps per env, on the zero-shot and adapted cell scores, each paired against the proposed
method's run at the same steps.

Input: the results of the paper study whose label is ``EQUAL_STEPS_LABEL`` or ``DECAYED_LABEL``.
"""

from __future__ import annotations

import numpy as np

from immorl_jax import methods
from immorl_jax.experiments import claims
from immorl_jax.experiments import compare as compare_mod
from immorl_jax.experiments.reproduce import DECAYED_LABEL, EQUAL_STEPS_LABEL
from immorl_jax.report.score_tables import fmt_score
from immorl_jax.report.tables import env_order, label, method_order

LABELS = (EQUAL_STEPS_LABEL, DECAYED_LABEL)

TEXT = (
    "Budgets in episodes give methods unequal experience: an episode of a policy that heads for the "
    "nearest goal is a few steps, one that explores is up to the step cap. Here every learning method "
    "trains for the same number of environment steps per run (`step_budget`, split evenly over its "
    "proposals, solver calls or preferences; each segment's last episode cut short), IM-MORL's mean "
    "at the paper's 2,500 episodes on that env, in the stationary condition, on the same run keys as "
    "the grid above (so paired): OLS spends its whole budget (`ols_remainder=\"refine\"`), and "
    "today's peers run twice, at the constant epsilon 0.1 and with epsilon decayed linearly from 1 "
    "to 0.1 over the budget (`initial_epsilon`, `epsilon_decay_steps`: morl-baselines' schedule). "
    "The test phase is the grid's. The verdicts test the paired run scores (IM-MORL minus the row's "
    "method, SPEC 7's four words, margin 0.05)."
)


def _interval(agg) -> str:
    return "–" if agg is None else f"{fmt_score(agg['iqm'])} [{fmt_score(agg['iqm_ci'][0])}, {fmt_score(agg['iqm_ci'][1])}]"


def _verdict(proposed: dict | None, other: dict, score: str) -> str:
    if proposed is None or proposed is other or not compare_mod.same_runs(proposed, other):
        return "–"
    t = claims.compare_pair(compare_mod.scores(proposed)[score], compare_mod.scores(other)[score], claims.SCORE_MARGIN)
    return "–" if t is None else f"{t['verdict']} ({t['mean_difference']:+.2f})"


def _mean(values) -> str:
    return "–" if not values else f"{float(np.mean(values)):,.0f}"


def equal_steps_table(results: list[dict]) -> str | None:
    """One row per (env, method, exploration) of the equal-experience runs: the step budget, the
    learning steps and episodes per run (means), the zero-shot and adapted cell-score IQMs with
    their stratified bootstrap 95 % intervals, and the paired run-score verdicts of the proposed
    method against it. None without such runs."""
    rows = [r for r in results if r.get("label") in LABELS]
    if not rows:
        return None
    proposed_name = (claims.roles(methods.PROPOSED) or [None])[0]
    head = ["env", "method", "exploration", "step budget", "learning steps per run", "episodes per run"]
    for k in compare_mod.MEASURES:
        what = compare_mod.MEASURE_LABELS[k]
        head += [f"{what} IQM [95 % CI]", f"{what}: {label(proposed_name)} vs it (paired, mean difference)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for env in env_order({r["env"] for r in rows}):
        here = [r for r in rows if r["env"] == env]
        proposed = next((r for r in here if r["method"] == proposed_name and r["label"] == EQUAL_STEPS_LABEL), None)
        for m in method_order({r["method"] for r in here}):
            for lab in LABELS:
                r = next((x for x in here if x["method"] == m and x["label"] == lab), None)
                if r is None:
                    continue
                cfg, steps, episodes = r["config"], r.get("env_steps") or {}, r.get("episodes") or {}
                explore = (f"epsilon {cfg.get('initial_epsilon'):g} -> {cfg['epsilon']:g}"
                           if cfg.get("epsilon_decay_steps") else f"epsilon {cfg['epsilon']:g}")
                row = [env.upper(), label(m), explore, f"{cfg.get('step_budget') or 0:,}",
                       _mean(steps.get("learning")), _mean(episodes.get("learning"))]
                for k, score in zip(compare_mod.MEASURES, compare_mod.SCORES):
                    cells = compare_mod.cell_scores(r, k)
                    row += [_interval(None if cells is None else compare_mod.aggregates(cells)),
                            _verdict(proposed, r, score)]
                lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
