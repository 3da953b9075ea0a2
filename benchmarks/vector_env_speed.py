"""Vector env speed: our ``GridWorldVectorEnv`` (one ``jit(vmap(step))`` call for all copies)
against MO-Gymnasium's ``MOSyncVectorEnv`` over its own DST and RG, side by side in one run.

Both are driven the same way, through Gymnasium's vector API with numpy actions (uniform
random, pre-sampled so sampling is not timed) and auto-reset; a step of N copies counts as N
env steps. Our first calls (compilation) are timed apart and not counted; each side then runs
``--steps`` vector steps (MO-Gymnasium at least ``--min-seconds`` worth). Our reward order is
the paper's (DST ``[time, treasure]``), MO-Gymnasium's its own; the dynamics are the same
(tested in ``tests/test_mogym_crosscheck.py``).

Usage::

    python benchmarks/vector_env_speed.py [--envs dst,rg] [--copies 16,256,4096] [--steps 200] [--json]

``--json`` prints one JSON object per (env, copies) with at least ``env``, ``copies``,
``ours_steps_per_s``, ``mo_gymnasium_steps_per_s``.
"""

from __future__ import annotations

import immorl_jax

import argparse
import json
import sys
import time

import gymnasium as gym
import mo_gymnasium as mo_gym
import numpy as np

from immorl_jax.interop import GridWorldVectorEnv

from _common import OtherLoad, machine_info, machine_line, warn_if_shared

MO_IDS = {"dst": "deep-sea-treasure-v0", "rg": "resource-gathering-v0"}


def _run(venv, actions) -> float:
    """Seconds for ``len(actions)`` vector steps (auto-reset inside)."""
    start = time.perf_counter()
    for a in actions:
        venv.step(a)
    return time.perf_counter() - start


def measure(name: str, n: int, args) -> dict:
    rng = np.random.default_rng(0)
    load = OtherLoad()
    ours = GridWorldVectorEnv(name, num_envs=n, seed=0)
    t0 = time.perf_counter()
    ours.reset(seed=0)
    ours.step(np.zeros(n, np.int64))  # compiles reset and step
    first_s = time.perf_counter() - t0
    acts = rng.integers(0, 4, (args.steps, n))
    ours_s = _run(ours, acts)

    ref = mo_gym.wrappers.vector.MOSyncVectorEnv([lambda: mo_gym.make(MO_IDS[name]) for _ in range(n)])
    ref.reset(seed=0)
    # As many steps as fit in --min-seconds (at least 5), so 4,096 copies stay affordable.
    probe = _run(ref, rng.integers(0, 4, (2, n))) / 2
    ref_steps = max(5, min(args.steps, int(args.min_seconds / max(probe, 1e-9))))
    ref_s = _run(ref, rng.integers(0, 4, (ref_steps, n)))
    ref.close()
    rec = {
        "env": name, "copies": n,
        "ours_compile_s": first_s, "ours_vector_steps": args.steps, "ours_s": ours_s,
        "ours_steps_per_s": args.steps * n / ours_s,
        "mo_gymnasium_vector_steps": ref_steps, "mo_gymnasium_s": ref_s,
        "mo_gymnasium_steps_per_s": ref_steps * n / ref_s,
    }
    rec["speedup"] = rec["ours_steps_per_s"] / rec["mo_gymnasium_steps_per_s"]
    rec["other_processes_cores"] = load.cores()
    return rec


def main(argv=None) -> int:
    immorl_jax.use_host_devices()  # one XLA CPU device per core, before any JAX work
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", default="dst,rg")
    p.add_argument("--copies", default="16,256,4096")
    p.add_argument("--steps", type=int, default=2000, help="vector steps timed for ours (default 2000)")
    p.add_argument("--min-seconds", type=float, default=3.0, help="MO-Gymnasium time budget per row")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    names = args.envs.split(",")
    for name in names:
        if name not in MO_IDS:
            p.error(f"--envs: {name!r} is not one of {', '.join(MO_IDS)} (MO-Gymnasium has no SAR)")
    copies = [int(c) for c in args.copies.split(",")]
    info = machine_info()
    print(machine_line(info) + f", gymnasium {gym.__version__}, mo-gymnasium {mo_gym.__version__}")
    print(f"{'env':<4} {'copies':>6} {'ours steps/s':>14} {'MO-Gym steps/s':>15} {'speed-up':>9} {'ours compile s':>15}")
    rows = []
    for name in names:
        for n in copies:
            r = measure(name, n, args)
            rows.append(r)
            print(f"{name:<4} {n:>6} {r['ours_steps_per_s']:>14,.0f} {r['mo_gymnasium_steps_per_s']:>15,.0f} "
                  f"{r['speedup']:>8.1f}x {r['ours_compile_s']:>15.2f}", flush=True)
            warn_if_shared(r["other_processes_cores"])
    if args.json:
        for r in rows:
            print(json.dumps({**r, "machine": info}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
