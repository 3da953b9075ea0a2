"""Experiment 1 (paper section 5.1.1, Table 4 and Figure 10): IM-MORL against RM-MORL.

For one env, ``experiment1`` trains IM-MORL and RM-MORL for ``seeds`` runs each (2,500 episodes
a run by default) and returns each run's prediction error, the Welch t-test p-value between the
methods, the per-proposal error curves (Figure 10) and every per-proposal record. Each method's
runs are one compiled program (``training.run_seeds``). Both methods get the same run keys, so
run i of each has the same layout and the same warm-up proposals: the comparison is paired.

From a shell, every env with the table printed beside the paper's (results written after each
env, so an interrupted run keeps the finished ones)::

    python -m immorl_jax.experiments.exp1 --seeds 15 --out results/experiment1.json
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import Dict, Sequence

import immorl_jax  # noqa: F401  (sets up the host devices before jax starts)
import jax
import numpy as np

from immorl_jax import envs, metrics, validation
from immorl_jax.experiments.store import write_json
from immorl_jax.experiments.config import FIELDS, preset
from immorl_jax.experiments.training import TRAINING_METHODS as METHODS, run_seeds

# SPEC 8: Table 4, prediction error in percent, (mean, std) over 15 runs.
PAPER_TABLE_4: Dict[str, Dict[str, tuple]] = {
    "sar": {"im-morl": (16.4, 3.7), "rm-morl": (48.1, 4.2)},
    "dst": {"im-morl": (7.6, 2.9), "rm-morl": (38.7, 5.1)},
    "rg": {"im-morl": (9.2, 5.3), "rm-morl": (35.2, 6.3)},
}
OVERRIDABLE = tuple(f for f in FIELDS if f != "method")  # the experiment runs both methods


def experiment1(env_name: str, *, seeds: int = 15, key: int = 0, devices="all", **overrides) -> dict:
    """Runs Experiment 1 on one env.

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
        and, per method (``"im-morl"``, ``"rm-morl"``): ``prediction_error`` (list of per-run
        floats, percent), ``mean``, ``std`` (sample std, ddof 1), ``error_curve`` (per-proposal
        error averaged over runs, Figure 10), ``records`` (every ``ProposalRecords`` field as a
        numpy array of shape (seeds, proposals, ...)) and ``seconds`` (wall time, compilation
        included).
    """
    seeds = validation.check_positive_int("seeds", seeds)
    if seeds < 2:
        raise ValueError(f"seeds must be >= 2 for the t-test between methods, got {seeds}")
    if isinstance(key, bool) or not isinstance(key, (int, np.integer)):
        raise ValueError(f"key must be an integer seed, got {key!r}")
    validation.check_known_keys("override", overrides, OVERRIDABLE)
    config = preset("default", **overrides)
    env, params = envs.make(env_name, layout=config.layout)
    keys = jax.random.split(jax.random.key(int(key)), seeds)

    result = {"env": env.name, "seeds": seeds, "key": int(key), "config": dataclasses.asdict(config)}
    for method in METHODS:
        start = time.perf_counter()
        _, rec = run_seeds(keys, env, params, config.replace(method=method), devices)
        rec = jax.tree_util.tree_map(np.asarray, rec)
        seconds = time.perf_counter() - start
        per_run = metrics.prediction_error(rec.error, rec.warmup)
        result[method] = {
            "prediction_error": per_run.tolist(),
            "mean": float(per_run.mean()),
            "std": float(per_run.std(ddof=1)),
            "error_curve": rec.error.mean(axis=0).tolist(),
            "records": {f.name: getattr(rec, f.name) for f in dataclasses.fields(rec)},
            "seconds": seconds,
        }
    result["p_value"] = metrics.welch_t_test(
        result["im-morl"]["prediction_error"], result["rm-morl"]["prediction_error"]
    )
    result["paper"] = PAPER_TABLE_4.get(env.name)
    return result


def format_table(results: Sequence[dict]) -> str:
    """Table 4 for ``results`` (one ``experiment1`` dict per env), ours beside the paper's."""
    head = f"{'env':<5} {'IM-MORL (ours)':>16} {'RM-MORL (ours)':>16} {'p (Welch)':>10}   {'IM (paper)':>12} {'RM (paper)':>12}"
    lines = ["Table 4: prediction error, % (mean +- std over runs)", head, "-" * len(head)]
    for r in results:
        im, rm = r["im-morl"], r["rm-morl"]
        paper = r.get("paper") or {}
        p_im = "{:.1f} +- {:.1f}".format(*paper["im-morl"]) if paper else "-"
        p_rm = "{:.1f} +- {:.1f}".format(*paper["rm-morl"]) if paper else "-"
        lines.append(
            f"{r['env']:<5} {im['mean']:>9.1f} +- {im['std']:<4.1f} {rm['mean']:>9.1f} +- {rm['std']:<4.1f} "
            f"{r['p_value']:>10.2g}   {p_im:>12} {p_rm:>12}"
        )
    return "\n".join(lines)


def _summary(result: dict) -> dict:
    """``result`` without the bulky records, JSON-ready."""
    out = {k: v for k, v in result.items() if k not in METHODS}
    for m in METHODS:
        out[m] = {k: v for k, v in result[m].items() if k != "records"}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m immorl_jax.experiments.exp1",
        description="Experiment 1 (paper Table 4): IM-MORL vs RM-MORL prediction error.",
    )
    p.add_argument("--envs", nargs="+", default=["sar", "dst", "rg"], choices=envs.ENV_NAMES)
    p.add_argument("--seeds", type=int, default=15, help="runs per method (default: 15)")
    p.add_argument("--key", type=int, default=0, help="master PRNG seed (default: 0)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per run (default: 2500)")
    p.add_argument("--out", default=None, help="JSON file for the results, rewritten after each env")
    args = p.parse_args(argv)
    overrides = {} if args.episodes is None else {"n_episodes": args.episodes}
    done = []
    try:
        for name in args.envs:
            r = experiment1(name, seeds=args.seeds, key=args.key, **overrides)
            done.append(r)
            print(f"{name}: IM-MORL {r['im-morl']['mean']:.1f} % ({r['im-morl']['seconds']:.1f} s), "
                  f"RM-MORL {r['rm-morl']['mean']:.1f} % ({r['rm-morl']['seconds']:.1f} s)", flush=True)
            if args.out:
                write_json(args.out, [_summary(x) for x in done])
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_table(done))
    return 0


if __name__ == "__main__":
    sys.exit(main())
