"""Where the paper's compile time goes: every program of ``immorl-jax reproduce``, from cold.

Runs ``reproduce.paper_jobs`` (``--quick``: the quick preset) one program at a time (the groups
``jobs.run`` makes: one per env x method, both conditions in one call), in a fresh process with
no compile cache, and records for each program the wall time inside JAX's three compile
stages (monitoring events): ``trace_s`` (Python tracing to a jaxpr), ``lower_s`` (jaxpr to
StableHLO) and ``compile_s`` (XLA), then ``run_s`` (the rest of the call: the run itself, the
oracle's DP, the summaries). A program evicted and needed again is not: each group runs once.

Usage::

    python benchmarks/compile_profile.py [--quick] [--envs dst,rg,sar] [--methods ...] [--bundled] [--json]

``--bundled`` runs each env's groups in one ``jobs.run`` call, as ``reproduce`` does: one
program per bundle (``jobs.BUNDLE``), one row per env (its ``method`` the bundle's methods,
joined by ``+``), compiling ahead as in the CLI.

``kernels`` counts the kernels (``_common.hlo_kernels``) of the ``parallel.sharded`` programs a
group compiled (its ``programs``: the method's, both conditions in one, or the bundle's; and
the oracle's DPs and the layout screen where this group is the first to need them): what its
compile time follows.

``rollout_traces`` counts how often S-QL's batch-level loop (``learners.loop.rollout_batch``)
was traced for the unit: once per inlined copy (and again where ``vmap``'s batching rule traces
a copy), the count the one-engine design would bring to one.

``--cache DIR`` turns the on-disk cache on in ``DIR`` (``immorl_jax.disk_cache``: traced
programs, XLA's compile cache, the oracle's solutions), as the CLI does. ``--cold-and-rerun``
runs this benchmark twice in fresh processes on one new, empty cache folder: ``phase`` "cold"
(the cache empty: trace, lower, compile, and store), then "rerun" (what a second ``reproduce``
with the same HOME does: read the programs, lower their one-call wrappers, load the executables
from XLA's cache); the other options are passed on.

``--json`` prints one JSON object per group (``env``, ``method``, ``configs``, ``trace_s``,
``lower_s``, ``compile_s``, ``run_s``, ``wall_s``, ``programs``, ``kernels``,
``rollout_traces``, ``phase``), then a total line (``total_s``, ``trace_s``, ``lower_s``,
``compile_s``, ``run_s``, ``kernels``, ``rollout_traces``). ``compile_s`` is XLA's compile, or
its load of a cached executable. Run it on a quiet machine (``other_processes_cores``).
"""

from __future__ import annotations

import immorl_jax

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import jax

from immorl_jax import disk_cache
from immorl_jax.experiments import jobs, reproduce
from immorl_jax.learners import loop

from _common import CompileTimer, OtherLoad, hlo_kernels, machine_info

STAGES = {
    "/jax/core/compile/jaxpr_trace_duration": "trace_s",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
    "/jax/core/compile/backend_compile_duration": "compile_s",
}


class StageTimer:
    """Wall time inside each compile stage: one ``CompileTimer`` (which merges nested spans, so
    no second is counted twice) per stage."""

    def __init__(self):
        self.timers = {}
        for event, name in STAGES.items():
            timer = CompileTimer()
            timer.EVENTS = (event,)
            self.timers[name] = timer

    def __enter__(self):
        for timer in self.timers.values():
            timer.__enter__()
        return self

    def __exit__(self, *exc):
        for timer in self.timers.values():
            timer.__exit__(*exc)

    def seconds(self) -> dict:
        return {name: timer.seconds for name, timer in self.timers.items()}


def main(argv=None) -> int:
    immorl_jax.use_host_devices()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="the quick preset")
    p.add_argument("--envs", default=",".join(reproduce.default_envs()))
    p.add_argument("--methods", default=",".join(reproduce.default_methods()))
    p.add_argument("--bundled", action="store_true", help="each env's groups in one jobs.run call (one program per bundle)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--cache", default=None, help="turn the on-disk cache on in this folder (default: off)")
    p.add_argument("--cold-and-rerun", action="store_true",
                   help="run twice in fresh processes on one new cache folder: cold, then rerun")
    p.add_argument("--phase", default=None, help=argparse.SUPPRESS)  # set by --cold-and-rerun
    args = p.parse_args(argv)
    if args.cold_and_rerun:
        rest = [a for a in (argv if argv is not None else sys.argv[1:]) if a != "--cold-and-rerun"]
        with tempfile.TemporaryDirectory(prefix="immorl_jax_profile_") as cache:
            for phase in ("cold", "rerun"):
                print(f"--- {phase}", flush=True)
                subprocess.run([sys.executable, os.path.abspath(__file__), *rest, "--cache", cache, "--phase", phase],
                               check=True)
        return 0
    if args.cache:
        disk_cache.enable(args.cache)
    phase = args.phase or ("cached" if args.cache else "no cache")
    job_list = reproduce.paper_jobs(quick=args.quick, envs=args.envs.split(","), methods=args.methods.split(","))
    load = OtherLoad()
    rows, start_all = [], time.perf_counter()
    print(f"{'env':<4} {'method':<8} {'configs':>7} {'trace s':>8} {'lower s':>8} {'compile s':>9} {'run s':>7} "
          f"{'kernels':>7}")
    compiled = []  # the runs' programs (parallel.sharded compiles through Lowered.compile)
    real_compile = jax.stages.Lowered.compile

    def spy(self, *a, **kw):
        exe = real_compile(self, *a, **kw)
        compiled.append(exe)
        return exe

    jax.stages.Lowered.compile = spy
    rollouts = [0]
    real_rollout = loop.rollout_batch

    def counting_rollout(*a, **kw):  # runs once per trace of an inlined copy
        rollouts[0] += 1
        return real_rollout(*a, **kw)

    loop.rollout_batch = counting_rollout
    units = jobs.groups(job_list)
    if args.bundled:
        by_env = {}
        for group in units:
            by_env.setdefault(group[0].env, []).extend(group)
        units = list(by_env.values())
    for group in units:
        compiled.clear()
        rollouts[0] = 0
        with StageTimer() as timer:
            start = time.perf_counter()
            jobs.run(group)
            wall = time.perf_counter() - start
        s = timer.seconds()
        texts = [exe.as_text() for exe in compiled]
        names = "+".join(dict.fromkeys(j.config.method for j in group))
        row = {"env": group[0].env, "method": names, "configs": len(group), **s,
               "run_s": wall - sum(s.values()), "wall_s": wall,
               "programs": [t.split()[1].rstrip(",") if t.startswith("HloModule") else "?" for t in texts],
               "kernels": sum(len(hlo_kernels(t)) for t in texts), "rollout_traces": rollouts[0], "phase": phase}
        rows.append(row)
        print(f"{row['env']:<4} {row['method']:<8} {row['configs']:>7} {s['trace_s']:>8.1f} {s['lower_s']:>8.1f} "
              f"{s['compile_s']:>9.1f} {row['run_s']:>7.1f} {row['kernels']:>7}", flush=True)
        if args.json:
            print(json.dumps(row), flush=True)
    total = {k: sum(r[k] for r in rows) for k in ("trace_s", "lower_s", "compile_s", "run_s", "kernels", "rollout_traces")}
    summary = {"bench": "compile_profile", "quick": args.quick, "bundled": args.bundled, "phase": phase,
               "programs": sum(len(r["programs"]) for r in rows), "configs": len(job_list),
               "total_s": time.perf_counter() - start_all, **total, "other_processes_cores": load.cores(),
               **machine_info()}
    print(f"total: {summary['total_s']:.1f} s = trace {total['trace_s']:.1f} + lower {total['lower_s']:.1f} + "
          f"compile {total['compile_s']:.1f} + run {total['run_s']:.1f}")
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
