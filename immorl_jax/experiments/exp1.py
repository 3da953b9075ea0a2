"""Experiment 1 (paper section 5.1.1, Table 4 and Figure 10): IM-MORL against RM-MORL.

For one env, ``experiment1`` runs every registered method that records a reward predictor's
error (``Method.predicts_rewards``: IM-MORL and RM-MORL) for ``seeds`` runs each (2,500
episodes a run by default) through ``jobs.run``, and returns each run's prediction error, the
Welch t-test p-value between IM-MORL and RM-MORL, the per-proposal error curves (Figure 10)
and every per-proposal record. Both methods get the same run keys, so run i of each has the
same layout and the same warm-up proposals: the comparison is paired.

From a shell: ``immorl-jax reproduce --methods im-morl rm-morl --conditions stationary``
(Table 4 comes from those runs; see docs/guide.md).
"""

from __future__ import annotations

from typing import Dict, Sequence


from immorl_jax import metrics, methods, validation
from immorl_jax.experiments.config import field_names, preset

# SPEC 8: Table 4, prediction error in percent, (mean, std) over 15 runs, from each method's
# own module (``Method.paper``).
PAPER_TABLE_4: Dict[str, Dict[str, tuple]] = {}
for _m in methods.all_methods():
    for _env, _value in _m.paper.get("prediction_error", {}).items():
        PAPER_TABLE_4.setdefault(_env, {})[_m.name] = _value


def predicting_methods() -> tuple:
    """The methods Experiment 1 compares (Table 4): every registered method that records a
    reward predictor's error, in table order (the proposed one, its control, then any other)."""
    return methods.predicting()


def experiment1(env_name: str, *, seeds: int = 15, key: int = 0, devices="all", **overrides) -> dict:
    """Runs Experiment 1 on one env (through ``jobs.run``; paper section 5.1.1, SPEC 7).

    Args:
        env_name: a registered env (``immorl_jax.envs.names()``, or an alias ``immorl_jax.make`` knows).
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
    validation.check_int_seed("key", key)
    # every config field but the method: the experiment runs each predicting method
    validation.check_known_keys("override", overrides, tuple(f for f in field_names() if f != "method"))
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
    # Welch's t-test of the first method (the proposed one) against each other (Table 4);
    # ``p_value`` is the one against the second (its control), as the paper reports it
    first = result[names[0]]["prediction_error"]
    result["p_values"] = {f"{names[0]} vs {m}": metrics.welch_t_test(first, result[m]["prediction_error"])
                          for m in names[1:]}
    result["p_value"] = result["p_values"][f"{names[0]} vs {names[1]}"] if len(names) > 1 else None
    result["paper"] = PAPER_TABLE_4.get(result["env"])
    return result


def format_table(results: Sequence[dict]) -> str:
    """Table 4 for ``results`` (one ``experiment1`` dict per env), ours beside the paper's."""
    names = [m for m in predicting_methods() if all(m in r for r in results)]
    labels = [methods.get(m).label for m in names]
    head = (f"{'env':<5} " + " ".join(f"{la + ' (ours)':>16}" for la in labels) + " "
            + " ".join(f"{'p (Welch)':>10}" for _ in names[1:]) + "   "
            + " ".join(f"{la + ' (paper)':>16}" for la in labels))
    lines = ["Table 4: prediction error, % (mean +- std over runs)", head, "-" * len(head)]
    for r in results:
        paper = r.get("paper") or {}
        ours = " ".join(f"{r[m]['mean']:>9.1f} +- {r[m]['std']:<4.1f}" for m in names)
        ps = " ".join(f"{r['p_values'][f'{names[0]} vs {m}']:>10.2g}" for m in names[1:])
        theirs = " ".join(f"{'{:.1f} +- {:.1f}'.format(*paper[m]) if m in paper else '-':>16}" for m in names)
        lines.append(f"{r['env']:<5} {ours} {ps}   {theirs}")
    return "\n".join(lines)
