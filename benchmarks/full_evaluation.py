"""The whole paper end to end, and how S-QL and IM-MORL throughput scales with agents and devices.

``--part paper`` (default: both parts): Experiment 1 and the full Experiment 2 grid (3 envs x
4 methods x 2 conditions x 15 seeds, 2,500 training + 2,500 test episodes a run; Table 4 comes
from the stationary IM-MORL / RM-MORL runs, see ``experiments.reproduce``), run as a user runs
``immorl-jax reproduce``: ``jobs.run`` from cold in a fresh process, no compile cache. Reported:
``total_s`` (wall), ``compile_s`` (inside JAX's trace / lower / compile events) and ``run_s``
(the rest). Beside it, the same per-seed function (``program.run``: one ``jit``, no ``vmap``)
called seed after seed in a Python loop: ``loop_s`` (warm; ``--loop-seeds k`` times k seeds per
configuration and scales by seeds / k, flagged ``loop_extrapolated``) and ``loop_compile_s``.

``--part scaling``: agent-episodes per second of S-QL (``sql.train_batch``, DST, 2,500
episodes an agent) and of the IM-MORL training run (``training.run_seeds``, DST, the quick
preset's 250 episodes), for 15, 150, 1,000 and 10,000 agents, on 1 device and on every local
device; the peak resident memory of the process after each row. The table and a PNG plot
(matplotlib) go to ``--plot``.

Usage::

    python benchmarks/full_evaluation.py [--part paper|scaling|all] [--seeds 15] [--loop-seeds 15]
        [--agents 15,150,1000,10000] [--plot benchmarks/scaling.png] [--json]

``--json``: one JSON object per row, then a last line with ``total_s``, ``compile_s``,
``run_s``, ``loop_s``, ``loop_compile_s``, ``speedup`` (loop_s / run_s) and the scaling rows.
Run it on a quiet machine (``other_processes_cores`` near 0).
"""

from __future__ import annotations

import immorl_jax

import argparse
import json
import resource
import sys
import time

import jax
import jax.numpy as jnp

from immorl_jax import envs
from immorl_jax.experiments import jobs, preset, program, reproduce, training
from immorl_jax.learners import sql

from _common import CompileTimer, OtherLoad, check_loop_seeds, machine_info, timed


def paper(args) -> dict:
    job_list = reproduce.paper_jobs(seeds=args.seeds, key=0)
    load = OtherLoad()
    with CompileTimer() as ct:
        start = time.perf_counter()
        jobs.run(job_list)
        total = time.perf_counter() - start
    out = {"configs": len(job_list), "programs": len(jobs.groups(job_list)), "seeds": args.seeds,
           "total_s": total, "compile_s": ct.seconds, "run_s": total - ct.seconds,
           "loop_s": None, "loop_compile_s": None, "loop_seeds": None}
    if not args.skip_loop:
        k = args.loop_seeds
        loop_s = loop_compile = 0.0
        for group in jobs.groups(job_list):
            env, params = envs.make(group[0].env, layout=group[0].config.layout)
            with CompileTimer() as c:
                timed(lambda: program.run(jax.random.key(0), env, params, group[0].config))
            loop_compile += c.seconds
            for j in group:
                keys = jax.random.split(jax.random.key(j.key), j.seeds)[:k]
                loop_s += timed(lambda: [program.run(kk, env, params, j.config) for kk in keys]) * j.seeds / k
        out.update(loop_s=loop_s, loop_compile_s=loop_compile, loop_seeds=k, speedup=loop_s / out["run_s"],
                   loop_extrapolated=k < args.seeds)
    out["other_processes_cores"] = load.cores()
    return out


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def scaling_row(kind: str, n: int, devices, args) -> dict:
    keys = jax.random.split(jax.random.key(n), n)
    if kind == "sql":
        env, params = envs.make(envs.DEFAULT)  # the scaling rows run on the default env (DST)
        episodes = 2500
        w = jnp.full((n, 2), 0.5)

        def call():
            return sql.train_batch(keys, env, params, w, episodes, devices=devices)
    else:
        cfg = preset("quick")
        env, params = envs.make(envs.DEFAULT, layout=cfg.layout)  # the layout is part of the env
        episodes = cfg.n_episodes

        def call():
            return training.run_seeds(keys, env, params, cfg, devices)
    load = OtherLoad()
    with CompileTimer() as ct:
        cold = timed(call)
    warm = min(timed(call) for _ in range(args.repeats))
    return {"kind": kind, "agents": n, "devices": len(jax.local_devices()) if devices == "all" else devices,
            "episodes": episodes, "compile_s": ct.seconds, "cold_s": cold, "run_s": warm,
            "agent_episodes_per_s": n * episodes / warm, "peak_rss_mib": _peak_mib(),
            "other_processes_cores": load.cores()}


def plot(rows, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4))
    for kind, label in (("sql", "S-QL"), ("im-morl", "IM-MORL training")):
        for d in sorted({r["devices"] for r in rows}):
            pts = sorted((r["agents"], r["agent_episodes_per_s"]) for r in rows if r["kind"] == kind and r["devices"] == d)
            if pts:
                ax.plot(*zip(*pts), marker="o", linestyle="-" if d > 1 else "--", label=f"{label}, {d} device(s)")
    ax.set(xscale="log", yscale="log", xlabel="agents (seeds) in one program", ylabel="agent-episodes per second",
           title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=110, bbox_inches="tight")


def main(argv=None) -> int:
    immorl_jax.use_host_devices()  # one XLA CPU device per core, before any JAX work
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--part", choices=("paper", "scaling", "all"), default="all")
    p.add_argument("--seeds", type=int, default=15)
    p.add_argument("--loop-seeds", type=int, default=None, help="seeds per configuration the loop times (default: --seeds)")
    p.add_argument("--skip-loop", action="store_true")
    p.add_argument("--agents", default="15,150,1000,10000")
    p.add_argument("--repeats", type=int, default=2, help="warm calls per scaling row (the fastest counts)")
    p.add_argument("--plot", default=None, help="PNG for the scaling plot")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    check_loop_seeds(p, args)
    info = machine_info()
    print(f"# {info['cpu']}, {info['cores']} cores, {info['devices']} XLA devices ({info['device_kind']}), jax {info['jax']}")
    summary = {}
    if args.part in ("paper", "all"):
        r = paper(args)
        summary.update(r)
        print(f"paper: {r['configs']} configurations in {r['programs']} programs, {r['seeds']} seeds: "
              f"{r['total_s']:.1f} s from cold = {r['compile_s']:.1f} s compile + {r['run_s']:.1f} s run", flush=True)
        if r["loop_s"] is not None:
            print(f"       seed loop: {r['loop_s']:.1f} s run (+{r['loop_compile_s']:.1f} s compile): "
                  f"{r['speedup']:.1f}x slower than the batched run", flush=True)
    rows = []
    if args.part in ("scaling", "all"):
        print(f"{'kind':<8} {'agents':>7} {'devices':>7} {'compile s':>9} {'run s':>8} {'agent-ep/s':>11} {'peak MiB':>9}")
        for kind in ("sql", "im-morl"):
            for n in (int(x) for x in args.agents.split(",")):
                for devices in (1, "all"):
                    r = scaling_row(kind, n, devices, args)
                    rows.append(r)
                    print(f"{kind:<8} {n:>7} {r['devices']:>7} {r['compile_s']:>9.1f} {r['run_s']:>8.2f} "
                          f"{r['agent_episodes_per_s']:>11.0f} {r['peak_rss_mib']:>9.0f}", flush=True)
                    if args.json:
                        print(json.dumps({**r, "machine": info}), flush=True)
        if args.plot:
            plot(rows, args.plot, f"{info['device_kind']} x {info['devices']} devices, {info['cores']} cores")
            print(f"plot: {args.plot}")
    if args.json:
        print(json.dumps({**summary, "scaling": rows, "machine": info}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
