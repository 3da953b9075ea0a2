"""The robustness study from cold: what a user of ``immorl-jax robustness`` waits for, compile
time apart from run time.

Runs ``experiments.robustness.study_jobs`` (22 settings x 3 envs x 5 methods x 2 conditions x
15 seeds; ``--quick``: the quick budgets) through ``jobs.run`` in a fresh process with no
compile cache, as the command runs it. Reported: the settings, the configurations (jobs), the
distinct runs (hashes), the compiled programs, ``total_s`` (wall), ``compile_s`` (inside JAX's
trace / lower / compile events) and ``run_s`` (the rest: the programs' run time, the oracle's
DP and the summaries). Also, by hand, the programs the study would compile if its traced
choices (``immorl_jax.choices``) were static fields: ``programs_if_static``, what the design
saves (counted from the same jobs, not run).

Usage::

    python benchmarks/robustness_speed.py [--quick] [--out DIR] [--json]

``--out DIR`` saves the results (as ``immorl-jax robustness --out DIR`` does, minus the report).
Run it on a quiet machine (``other_processes_cores`` near 0).
"""

from __future__ import annotations

import immorl_jax

import argparse
import json
import sys
import time

from immorl_jax.experiments import jobs, robustness

from _common import CompileTimer, OtherLoad, machine_info


def programs_if_static(job_list) -> int:
    """The programs the jobs would need if every traced choice were a static field."""
    from immorl_jax.experiments.config import TRACED_CHOICES

    keys = set()
    for j in job_list:
        cfg = j.config
        chosen = tuple(getattr(cfg, f) for f in TRACED_CHOICES + tuple(cfg.method_object.traced_choices))
        keys.add((j.program_key(), chosen, cfg.method))
    return len(keys)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="the quick budgets")
    p.add_argument("--out", default=None, help="save the results here")
    p.add_argument("--json", action="store_true", help="one JSON line")
    args = p.parse_args(argv)
    immorl_jax.use_host_devices()
    job_list = robustness.study_jobs(quick=args.quick)
    runs = list({j.hash: j for j in job_list}.values())
    load = OtherLoad()
    with CompileTimer() as ct:
        start = time.perf_counter()
        jobs.run(job_list, args.out)
        total = time.perf_counter() - start
    row = {"bench": "robustness_study", "quick": args.quick, "settings": len(robustness.settings(args.quick)),
           "configs": len(job_list), "runs": len(runs), "programs": len(jobs.groups(runs)),
           "programs_if_static": programs_if_static(runs), "seeds": job_list[0].seeds,
           "total_s": total, "compile_s": ct.seconds, "run_s": total - ct.seconds,
           "other_processes_cores": load.cores(), **machine_info()}
    if args.json:
        print(json.dumps(row))
    else:
        for k, v in row.items():
            print(f"{k:>24}: {v:.1f}" if isinstance(v, float) else f"{k:>24}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
