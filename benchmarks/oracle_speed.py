"""The oracle's speed (``immorl_jax.oracle``, SPEC section 7): one finite-horizon DP per
(layout, preference) pair, for every env, at a batch of 1 and of 150 pairs.

``compile_s`` is the first call of a batch size (trace + compile + one run) less ``run_s``;
``run_s`` is the median of ``--repeats`` later calls of the same size, each on other layouts and
preferences (drawn before timing: random layouts, Dirichlet(1) preferences), so they run the
compiled program again; ``per_layout_ms = 1000 * run_s / batch``. Each call is the public
``oracle.optimal_values`` (input checks, model build, DP, transfer back), which returns numpy
values, so nothing is left running when the clock stops. Prints one JSON line per (env, batch);
``other_processes_cores`` is the CPU other processes kept busy meanwhile (the timings assume the
machine is ours: the batch is sharded over one XLA CPU device per core).

``--coverage N`` times the exact coverage sets instead (``oracle.coverage_sets``, SPEC 7: per
layout one DP and one policy evaluation at each weight of ``oracle.weight_grid``, 11 for two
objectives, 66 for three) of N random layouts a call, with the same clock; its lines say
``"solver": "coverage_sets"`` and give ``weights`` and ``per_pair_ms`` (per layout and weight)
in place of ``per_layout_ms``. What a study's results and the layout screen wait for.

    python benchmarks/oracle_speed.py [--envs dst,rg,sar] [--batches 1,150] [--repeats 3] [--coverage N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from _common import OtherLoad


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", default="dst,rg,sar", help="comma-separated env names")
    p.add_argument("--batches", default="1,150", help="comma-separated batch sizes")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per (env, batch)")
    p.add_argument("--coverage", type=int, default=None, metavar="N",
                   help="time oracle.coverage_sets of N random layouts a call instead")
    args = p.parse_args()
    if args.coverage is not None and args.coverage < 1:
        p.error(f"--coverage must be a positive number of layouts, got {args.coverage}")
    import immorl_jax

    immorl_jax.use_host_devices()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from immorl_jax import oracle

    batches = [args.coverage] if args.coverage is not None else [int(b) for b in args.batches.split(",")]
    for name in args.envs.split(","):
        env, params = immorl_jax.make(name)
        n_weights = len(oracle.weight_grid(env.n_objectives))
        if args.coverage:  # the layouts only: every weight of the grid, each layout
            solve = lambda layouts, _: oracle.coverage_sets(env, layouts)  # noqa: E731
        else:
            solve = lambda layouts, prefs: oracle.optimal_values(env, layouts, prefs)  # noqa: E731
        for batch in batches:
            key = jax.random.key(batch)
            rng = np.random.default_rng(batch)
            draw = jax.jit(jax.vmap(lambda k: immorl_jax.envs.random_layout(env, k, params)))
            inputs = []
            for _ in range(args.repeats + 1):
                key, sub = jax.random.split(key)
                layouts = draw(jax.random.split(sub, batch))
                prefs = rng.dirichlet(np.ones(env.n_objectives), size=batch)
                inputs.append((jax.block_until_ready(jax.tree_util.tree_map(jnp.asarray, layouts)), prefs))
            load = OtherLoad()
            t0 = time.perf_counter()
            solve(*inputs[0])
            first = time.perf_counter() - t0
            runs = []
            for layouts, prefs in inputs[1:]:
                t0 = time.perf_counter()
                solve(layouts, prefs)
                runs.append(time.perf_counter() - t0)
            run_s = statistics.median(runs)
            other = load.cores()
            per = ({"solver": "coverage_sets", "weights": n_weights,
                    "per_pair_ms": round(1000 * run_s / (batch * n_weights), 3)} if args.coverage
                   else {"per_layout_ms": round(1000 * run_s / batch, 2)})
            print(json.dumps({"env": name, "batch": batch, "compile_s": round(first - run_s, 2),
                              "run_s": round(run_s, 4), **per,
                              "repeats": len(runs), "devices": jax.device_count(), "cores": os.cpu_count(),
                              "other_processes_cores": None if other is None else round(other, 2),
                              "jax": jax.__version__}), flush=True)


if __name__ == "__main__":
    main()
