"""Experiment 1 speed: all seeds in one vmapped program against the same code seed by seed.

The workload is Experiment 1 (paper 5.1.1, SPEC 7): for each env and method (IM-MORL,
RM-MORL), ``--seeds`` runs of ``--episodes`` episodes with the default ``IMMORLConfig``
(25 episodes a proposal, 20 warm-up proposals, 8 DDPG updates a proposal). Two ways to run it,
measured side by side in one process:

- ``vmapped``: ``training.run_seeds``, every seed in one ``jit(vmap(run))`` program sharded over
  the local devices (one XLA CPU device per core, set up by ``immorl_jax.use_host_devices()``);
- ``loop``: the same per-seed function ``training.run`` (one ``jit``, no ``vmap``) called seed
  after seed in a Python loop.

Compile time is measured apart (JAX's trace / lower / compile events during the first call,
which is not a timed run); run times are the median of ``--repeats`` calls with fresh keys.
``other_processes_cores`` says how many cores other processes kept busy meanwhile (timings are
only meaningful near 0).

Usage::

    python benchmarks/experiment1_speed.py [--envs sar,dst,rg] [--methods im-morl,rm-morl]
        [--seeds 15] [--episodes 2500] [--repeats 3] [--skip-loop] [--json]

``--json`` also prints one JSON object per (env, method) on its own line (lines start with
"{"), with at least ``env``, ``method``, ``seeds``, ``compile_s``, ``vmapped_s``, ``loop_s``.
"""

from __future__ import annotations

import immorl_jax

import argparse
import json
import statistics
import sys

import jax

from immorl_jax import envs
from immorl_jax.experiments import IMMORLConfig, training
from immorl_jax.experiments.exp1 import predicting_methods

from _common import (
    CompileTimer, OtherLoad, add_grid_options, check_grid, machine_info, machine_line, timed, warn_if_shared,
)

METHODS = predicting_methods()  # IM-MORL and RM-MORL


def measure(env_name: str, method: str, args) -> dict:
    cfg = IMMORLConfig(method=method, n_episodes=args.episodes)
    env, params = envs.make(env_name, layout=cfg.layout)  # the layout is part of the env
    load = OtherLoad()

    def keys(i):
        return jax.random.split(jax.random.key(1000 + i), args.seeds)

    with CompileTimer() as ct:
        first = timed(lambda: training.run_seeds(keys(0), env, params, cfg)[1])
    vmapped = [timed(lambda i=i: training.run_seeds(keys(i + 1), env, params, cfg)[1]) for i in range(args.repeats)]
    rec = {
        "env": env_name,
        "method": method,
        "seeds": args.seeds,
        "episodes": args.episodes,
        "devices": len(jax.local_devices()),
        "compile_s": ct.seconds,
        "first_call_s": first,
        "vmapped_s": statistics.median(vmapped),
        "vmapped_runs": len(vmapped),
        "loop_compile_s": None,
        "loop_s": None,
        "speedup": None,
    }
    if not args.skip_loop:
        def loop(k):
            return [training.run(kk, env, params, cfg)[1] for kk in k]

        with CompileTimer() as ct_loop:
            timed(lambda: loop(keys(0)[:1]))
        loops = [timed(lambda i=i: loop(keys(i + 1))) for i in range(args.repeats)]
        rec.update(loop_compile_s=ct_loop.seconds, loop_s=statistics.median(loops))
        rec["speedup"] = rec["loop_s"] / rec["vmapped_s"]
    rec["other_processes_cores"] = load.cores()
    return rec


def main(argv=None) -> int:
    immorl_jax.use_host_devices()  # one XLA CPU device per core, before any JAX work
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_grid_options(p, METHODS)
    p.add_argument("--episodes", type=int, default=2500)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--skip-loop", action="store_true", help="only the vmapped program")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    check_grid(p, args, METHODS)

    info = machine_info()
    print(machine_line(info))
    head = f"{'env':<4} {'method':<8} {'seeds':>5} {'compile s':>10} {'vmapped s':>10} {'loop s':>8} {'speed-up':>9}"
    print(head)
    records = []
    for name in args.envs.split(","):
        for m in args.methods.split(","):
            r = measure(name, m, args)
            records.append(r)
            loop = "-" if r["loop_s"] is None else f"{r['loop_s']:.2f}"
            sp = "-" if r["speedup"] is None else f"{r['speedup']:.1f}x"
            print(f"{name:<4} {m:<8} {r['seeds']:>5} {r['compile_s']:>10.1f} {r['vmapped_s']:>10.2f} {loop:>8} {sp:>9}", flush=True)
            warn_if_shared(r["other_processes_cores"])
    total = sum(r["vmapped_s"] for r in records)
    print(f"# Experiment 1 run time, all rows above (vmapped, compile excluded): {total:.1f} s")
    if args.json:
        for r in records:
            print(json.dumps({**r, "machine": info}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
