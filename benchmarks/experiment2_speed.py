"""Experiment 2 speed: the whole grid with every seed in one vmapped program, against the same
code seed by seed.

The workload is Experiment 2 (paper 5.1.2, SPEC 7): for each env, condition and method (OLS,
TLO, IM-MORL), ``--seeds`` runs of 2,500 training and 2,500 test episodes with the default
``IMMORLConfig``. Two ways to run it, measured side by side in one process:

- ``vmapped``: ``program.run_seeds``, every seed in one ``jit(vmap(run_method))`` program
  sharded over the local devices; the two conditions of one (env, method) share it (the
  condition is traced), so the grid compiles 9 programs;
- ``loop``: the same per-seed function ``program.run`` (one ``jit``, no ``vmap``) called seed
  after seed in a Python loop.

Per (env, method): a cold stationary call (compilation included; compile time measured apart
from JAX's trace / lower / compile events), then warm stationary and non-stationary calls with
fresh keys. ``total_s`` is the grid as a user meets it from cold (each cold stationary call
plus the non-stationary call); ``vmapped_s`` the warm run time of all 18 cells, ``compile_s``
the vmapped programs' compile time. ``loop_s`` is the loop's warm run time over the same cells
(``--loop-seeds k`` times k seeds and scales by seeds / k, flagged ``loop_extrapolated``),
``loop_compile_s`` its compile time. ``other_processes_cores`` says how many cores other
processes kept busy meanwhile (timings are only meaningful near 0).

Usage::

    python benchmarks/experiment2_speed.py [--envs sar,dst,rg] [--methods ols,tlo,im-morl]
        [--seeds 15] [--loop-seeds 15] [--skip-loop] [--json]

``--json`` prints one JSON object per (env, method) row, then a last line with the grid's
``total_s``, ``compile_s``, ``vmapped_s``, ``loop_s``, ``loop_compile_s``, ``speedup``.
"""

from __future__ import annotations

import immorl_jax

import argparse
import json
import sys

import jax

from immorl_jax import envs
from immorl_jax import methods as registry
from immorl_jax.experiments import preset, program
from immorl_jax.experiments.exp2 import default_methods

from _common import (
    CompileTimer, OtherLoad, add_grid_options, check_grid, check_loop_seeds, machine_info, machine_line, timed,
    warn_if_shared,
)

METHODS = default_methods()
CONDITIONS = ("stationary", "non-stationary")


def measure(env_name: str, method: str, args) -> dict:
    cfgs = {c: preset("default", method=method, condition=c) for c in CONDITIONS}
    env, params = envs.make(env_name, layout=cfgs["stationary"].layout)  # the layout is part of the env
    load = OtherLoad()

    def keys(i, n=args.seeds):
        return jax.random.split(jax.random.key(1000 + i), n)

    with CompileTimer() as ct:
        cold = timed(lambda: program.run_seeds(keys(0), env, params, cfgs["stationary"]))
    warm = {c: timed(lambda c=c: program.run_seeds(keys(1), env, params, cfgs[c])) for c in CONDITIONS}
    rec = {
        "env": env_name, "method": method, "seeds": args.seeds, "devices": len(jax.local_devices()),
        "compile_s": ct.seconds, "cold_s": cold,
        "total_s": cold + warm["non-stationary"],
        "vmapped_s": sum(warm.values()),
        **{f"vmapped_{c}_s": warm[c] for c in CONDITIONS},
        "loop_compile_s": None, "loop_s": None, "loop_seeds": None, "speedup": None,
    }
    if not args.skip_loop:
        k = args.loop_seeds

        def loop(c):
            return [program.run(kk, env, params, cfgs[c]) for kk in keys(2, k)]

        with CompileTimer() as ct_loop:
            timed(lambda: program.run(keys(0, 1)[0], env, params, cfgs["stationary"]))
        loops = {c: timed(lambda c=c: loop(c)) * args.seeds / k for c in CONDITIONS}
        rec.update(loop_compile_s=ct_loop.seconds, loop_s=sum(loops.values()), loop_seeds=k,
                   **{f"loop_{c}_s": loops[c] for c in CONDITIONS})
        rec["speedup"] = rec["loop_s"] / rec["vmapped_s"]
    rec["other_processes_cores"] = load.cores()
    return rec


def main(argv=None) -> int:
    immorl_jax.use_host_devices()  # one XLA CPU device per core, before any JAX work
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_grid_options(p, METHODS)
    p.add_argument("--loop-seeds", type=int, default=None, help="seeds the loop times (default: --seeds)")
    p.add_argument("--skip-loop", action="store_true", help="only the vmapped programs")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    check_loop_seeds(p, args)
    check_grid(p, args, registry.names())

    info = machine_info()
    print(machine_line(info))
    head = (f"{'env':<4} {'method':<8} {'seeds':>5} {'compile s':>10} {'cold s':>7} {'vmapped s':>10} "
            f"{'loop s':>8} {'speed-up':>9}")
    print(head)
    rows = []
    for name in args.envs.split(","):
        for m in args.methods.split(","):
            r = measure(name, m, args)
            rows.append(r)
            loop = "-" if r["loop_s"] is None else f"{r['loop_s']:.1f}"
            sp = "-" if r["speedup"] is None else f"{r['speedup']:.1f}x"
            print(f"{name:<4} {m:<8} {r['seeds']:>5} {r['compile_s']:>10.1f} {r['cold_s']:>7.1f} "
                  f"{r['vmapped_s']:>10.2f} {loop:>8} {sp:>9}", flush=True)
            warn_if_shared(r["other_processes_cores"])
    total = {key: sum(r[key] for r in rows) for key in ("total_s", "compile_s", "vmapped_s")}
    has_loop = not args.skip_loop
    total["loop_s"] = sum(r["loop_s"] for r in rows) if has_loop else None
    total["loop_compile_s"] = sum(r["loop_compile_s"] for r in rows) if has_loop else None
    total["speedup"] = total["loop_s"] / total["vmapped_s"] if has_loop else None
    total["speedup_with_compile"] = (
        (total["loop_s"] + total["loop_compile_s"]) / total["total_s"] if has_loop else None
    )
    total["loop_extrapolated"] = has_loop and args.loop_seeds < args.seeds
    print(f"# grid from cold (compile included): {total['total_s']:.1f} s, of which compile {total['compile_s']:.1f} s; "
          f"warm vmapped run {total['vmapped_s']:.1f} s"
          + (f"; seed loop {total['loop_s']:.1f} s (+{total['loop_compile_s']:.1f} s compile): "
             f"{total['speedup']:.1f}x warm, {total['speedup_with_compile']:.1f}x with compile" if has_loop else ""))
    if args.json:
        for r in rows:
            print(json.dumps({**r, "machine": info}))
        print(json.dumps({"grid": True, "envs": args.envs.split(","), "methods": args.methods.split(","),
                          "seeds": args.seeds, "loop_seeds": args.loop_seeds if has_loop else None,
                          **total, "machine": info}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
