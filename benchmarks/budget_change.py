"""What a notebook waits for when it changes a budget: one process, one configuration run again
with another budget, the wall time and the time inside JAX's trace / lower / compile events.

DST IM-MORL at the quick preset (15 seeds, the on-disk cache off, so every program is traced
and compiled in this process), called in turn with:

1. the preset (``n_episodes=250``): the first call, compiling its program;
2. the same again: a call of the compiled program;
3. ``n_episodes=500``: the episode budget is static (it sets the number of proposals), so a
   new program;
4. ``step_budget=7360`` (the quick comparison's budget at equal experience): a step-budgeted
   program of its own (bucket 8,192);
5. ``step_budget=8000``: the same bucket, so the same program, only another traced number;
6. ``step_budget=20000``: bucket 32,768, a new program.

Usage::

    python benchmarks/budget_change.py [--seeds 15] [--json budget_change.json]

``--json`` writes ``{"rows": [{"change", "config", "wall_s", "compile_s", "traced", "steps"}],
"machine": ...}``: ``compile_s`` the union of JAX's trace, lower and compile spans in the call,
``traced`` whether the run program was traced (``experiments.program.run_method``), ``steps``
the mean learning steps per run. Run it on a quiet machine (``other_processes_cores``).
"""

from __future__ import annotations

import argparse
import json
import time

import immorl_jax

from _common import CompileTimer, OtherLoad, machine_info

CHANGES = (("first call", {}), ("the same again", {}), ("n_episodes=500", {"n_episodes": 500}),
           ("step_budget=7360", {"step_budget": 7360}), ("step_budget=8000 (same bucket)", {"step_budget": 8000}),
           ("step_budget=20000 (another bucket)", {"step_budget": 20000}))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=15)
    p.add_argument("--json", default=None, metavar="PATH")
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error("--seeds must be positive")
    immorl_jax.use_host_devices()
    import numpy as np

    from immorl_jax.experiments import jobs, preset, program

    traced = []
    real = program.run_method

    def counting(*a):
        traced.append(True)
        return real(*a)

    program.run_method = counting  # counts traces of the run program; this process only
    rows, load = [], OtherLoad()
    for change, fields in CHANGES:
        cfg = preset("quick", method="im-morl", condition="stationary", **fields)
        before = len(traced)
        with CompileTimer() as timer:
            start = time.perf_counter()
            [result] = jobs.run([jobs.Job("dst", cfg, seeds=args.seeds, key=0)], progress=False)
            wall = time.perf_counter() - start
        row = {"change": change, "config": fields, "wall_s": wall, "compile_s": timer.seconds,
               "traced": len(traced) > before, "steps": float(np.mean(result["env_steps"]["learning"]))}
        rows.append(row)
        print(f"{change:<36} {wall:7.2f} s wall, {timer.seconds:6.2f} s tracing/lowering/compiling, "
              f"{'traced' if row['traced'] else 'no trace'}, {row['steps']:,.0f} learning steps per run", flush=True)
    info = {**machine_info(), "other_processes_cores": load.cores()}
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "machine": info}, f, indent=1)
            f.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
