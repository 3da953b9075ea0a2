"""The paper's quick grid (``immorl-jax reproduce --quick``: 3 envs x 4 methods x 2 conditions x
15 seeds, 24 configurations in 12 compiled programs) in this process against a Dask
``LocalCluster`` of 2 worker processes, side by side in one run, each from cold (no compile
cache) and again warm; then, from the measured per-program times, how the grid's wall time
would scale with 8 and 64 workers (a simulation: each program one task, longest first onto the
least loaded worker).

- ``in_process``: ``jobs.run`` here, every local device (one XLA CPU device per core).
  ``compile_s`` is the time inside JAX's trace / lower / compile events, ``run_s`` the rest.
- ``local_cluster``: the same ``jobs.run`` with ``executor=client.get_executor()``: 2 worker
  processes, one thread and one XLA CPU device each; their compile time is inside the
  tasks (reported per task, ``task_s``).
- ``simulated``: the makespan of per-program times over W workers, and its floor, the longest
  program: for the quick grid, the cold times measured here (compile included); for the full
  grid, the per-program times the committed ``docs/results`` runs recorded (that run had a
  warm compile cache, so they are nearly all run time: add a program's compile time per worker
  that has not compiled it).

    python benchmarks/cluster_speed.py [--seeds 15] [--json]
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import time
from pathlib import Path

from _common import CompileTimer, machine_info


def makespan(times, workers: int) -> float:
    """Longest-processing-time-first list scheduling of ``times`` on ``workers`` workers."""
    loads = [0.0] * workers
    heapq.heapify(loads)
    for t in sorted(times, reverse=True):
        heapq.heappush(loads, heapq.heappop(loads) + t)
    return max(loads)


def program_times(results) -> list:
    """One cold wall time per compiled program (the results of a group share it)."""
    seen = {}
    for r in results:
        seen.setdefault((r["env"], r["method"], json.dumps(r["seconds"])), r["seconds"]["group"])
    return list(seen.values())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=15)
    p.add_argument("--json", action="store_true", help="one JSON line instead of the table")
    args = p.parse_args()

    import immorl_jax

    immorl_jax.use_host_devices()
    import distributed

    from immorl_jax.experiments import jobs, reproduce, store

    grid = reproduce.paper_jobs(quick=True, seeds=args.seeds, key=0)
    out = {"machine": machine_info(), "configs": len(grid), "programs": len(jobs.groups(grid))}

    with CompileTimer() as ct:
        start = time.perf_counter()
        here = jobs.run(grid)
        total = time.perf_counter() - start
    start = time.perf_counter()
    jobs.run(grid)
    out["in_process"] = {"cold_s": round(total, 1), "compile_s": round(ct.seconds, 1), "run_s": round(total - ct.seconds, 1),
                         "warm_s": round(time.perf_counter() - start, 2)}

    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None,
                                       env={"XLA_FLAGS": "--xla_force_host_platform_device_count=1"})
    client = distributed.Client(cluster)
    try:
        start = time.perf_counter()
        there = jobs.run(grid, executor=client.get_executor(pure=False))
        cold = time.perf_counter() - start
        start = time.perf_counter()
        jobs.run(grid, executor=client.get_executor(pure=False))
        warm = time.perf_counter() - start
    finally:
        client.close()
        cluster.close()
    task_s = sorted(program_times(there), reverse=True)
    out["local_cluster"] = {"workers": 2, "cold_s": round(cold, 1), "warm_s": round(warm, 2),
                            "task_s": [round(t, 1) for t in task_s]}
    quick = program_times(here)
    out["simulated"] = {"quick_grid": {f"{w}_workers_s": round(makespan(quick, w), 1) for w in (1, 2, 8, 64)}}
    out["simulated"]["quick_grid"]["floor_s"] = round(max(quick), 1)
    full_dir = Path(__file__).resolve().parent.parent / "docs" / "results"
    if (full_dir / store.MANIFEST).exists():
        full = program_times(store.load_all(str(full_dir)))
        out["simulated"]["full_grid"] = {f"{w}_workers_s": round(makespan(full, w), 1) for w in (1, 2, 8, 64)}
        out["simulated"]["full_grid"]["floor_s"] = round(max(full), 1)
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    main()
