"""Experiment 1 (paper section 5.1.1, Table 4 and Figure 10): IM-MORL against RM-MORL.

For one env, ``experiment1`` runs every registered method that records a reward predictor's
error (``Method.predicts_rewards``: IM-MORL and RM-MORL) for ``seeds`` runs each (2,500
episodes a run by default) through ``jobs.run``, and returns each run's prediction error, the
Welch t-test p-value between IM-MORL and RM-MORL, the per-proposal error curves (Figure 10)
and every per-proposal record. Both methods get the same run keys, so run i of each has the
same layout and the same warm-up proposals: the comparison is paired.

From a shell: ``immorl-jax reproduce --methods im-morl rm-morl --conditions stationary``
(Table 4 comes from those runs; see the README).
"""

from __future__ import annotations

from typing import Dict, Sequence

import numpy as np

from immorl_jax import metrics, methods, validation
from immorl_jax.experiments.config import FIELDS, preset

# SPEC 8: Table 4, prediction error in percent, (mean, std) over 15 runs, from each method's
# own module (``Method.paper``).
PAPER_TABLE_4: Dict[str, Dict[str, tuple]] = {}
for _m in methods.all_methods():
    for _env, _value in _m.paper.get("prediction_error", {}).items():
        PAPER_TABLE_4.setdefault(_env, {})[_m.name] = _value
OVERRIDABLE = tuple(f for f in FIELDS if f != "method")  # the experiment runs both methods


def predicting_methods() -> tuple:
    """The methods Experiment 1 compares: the proposed one and its control (random proposals)."""
    proposed = [m.name for m in methods.with_role("proposed") if m.predicts_rewards]
    control = [m.name for m in methods.with_role("control") if m.predicts_rewards]
    return tuple(proposed[:1] + control[:1])


def experiment1(env_name: str, *, seeds: int = 15, key: int = 0, devices="all", **overrides) -> dict:
    """Runs Experiment 1 on one env (through ``jobs.run``).

    Args:
        env_name: ``"sar"``, ``"dst"`` or ``"rg"`` (or an alias ``immorl_jax.make`` knows).
        seeds: runs per method (paper: 15).
        key: master PRNG seed; run i of both methods uses ``split(key(key), seeds)[i]``.
        devices: ``"all"`` local devices or a count (results do not depend on it).
        **overrides: ``IMMORLConfig`` field names (``n_episodes``, ``episodes_per_proposal``,
            ``warmup_proposals``, ``layout``, learning rates, ...); unknown names are refused.

    Returns:
        A dict with ``env``, ``seeds``, ``key``, ``config`` (the fields used), ``p_value``
        (Welch t-test between the methods' prediction errors), ``paper`` (Table 4's numbers)
        and, per method (keyed by name: IM-MORL's and RM-MORL's): ``prediction_error`` (list of per-run
        floats, percent), ``mean``, ``std`` (sample std, ddof 1), ``error_curve`` (per-proposal
        error averaged over runs, Figure 10), ``records`` (every ``ProposalRecords`` field as a
        numpy array of shape (seeds, proposals, ...)), ``seconds`` (wall time of its compiled
        call, compilation included) and ``result`` (its ``jobs.run`` result, the one schema).
    """
    from immorl_jax.experiments import jobs

    seeds = validation.check_positive_int("seeds", seeds)
    if seeds < 2:
        raise ValueError(f"seeds must be >= 2 for the t-test between methods, got {seeds}")
    if isinstance(key, bool) or not isinstance(key, (int, np.integer)):
        raise ValueError(f"key must be an integer seed, got {key!r}")
    validation.check_known_keys("override", overrides, OVERRIDABLE)
    config = preset("default", **overrides)
    names = predicting_methods()
    job_list = [jobs.Job(env_name, config.replace(method=m), seeds=seeds, key=int(key)) for m in names]
    done = jobs.run(job_list, devices=devices)

    result = {"env": done[0]["env"], "seeds": seeds, "key": int(key), "config": done[0]["config"]}
    for method, r in zip(names, done):
        records = jobs.records_arrays(r)
        result[method] = {
            "prediction_error": r["metrics"]["prediction_error"],
            "mean": r["mean"]["prediction_error"],
            "std": r["std"]["prediction_error"],
            "error_curve": r["error_curve"],
            "records": records["train"],
            "seconds": r["seconds"]["group"],
            "result": r,
        }
    result["p_value"] = metrics.welch_t_test(
        result[names[0]]["prediction_error"], result[names[1]]["prediction_error"]
    )
    result["paper"] = PAPER_TABLE_4.get(result["env"])
    return result


def format_table(results: Sequence[dict]) -> str:
    """Table 4 for ``results`` (one ``experiment1`` dict per env), ours beside the paper's."""
    a, b = predicting_methods()
    la, lb = methods.get(a).label, methods.get(b).label
    head = (f"{'env':<5} {la + ' (ours)':>16} {lb + ' (ours)':>16} {'p (Welch)':>10}   "
            f"{la + ' (paper)':>16} {lb + ' (paper)':>16}")
    lines = ["Table 4: prediction error, % (mean +- std over runs)", head, "-" * len(head)]
    for r in results:
        paper = r.get("paper") or {}
        pa = "{:.1f} +- {:.1f}".format(*paper[a]) if a in paper else "-"
        pb = "{:.1f} +- {:.1f}".format(*paper[b]) if b in paper else "-"
        lines.append(
            f"{r['env']:<5} {r[a]['mean']:>9.1f} +- {r[a]['std']:<4.1f} {r[b]['mean']:>9.1f} +- {r[b]['std']:<4.1f} "
            f"{r['p_value']:>10.2g}   {pa:>16} {pb:>16}"
        )
    return "\n".join(lines)
