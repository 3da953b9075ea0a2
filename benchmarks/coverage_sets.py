"""How many policies does a world need? The exact coverage-set size of random layouts, per env
(SPEC 2: a layout must keep its env's trade-off).

Draws ``--layouts`` layouts per env with the experiments' generator
(``envs.layouts.initial_layout``, the draw every run's first layout comes from), computes each
one's exact convex coverage set over the default weight grid (``oracle.coverage_set``: 11
weights for two objectives, 66 for three) and prints the histogram of the set sizes, with the
canonical map's size beside it. A layout with one point has one policy optimal at every
preference: it cannot tell coverage sets apart.

    python benchmarks/coverage_sets.py --envs dst rg --layouts 1000 --json out.json

``--json`` keys, one object per env: ``env``, ``layouts``, ``key``, ``canonical_size``,
``sizes`` ({size: count}), ``share_at_least_2``, ``seconds`` (the DP's wall time, the first,
compiling call included).
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", nargs="+", default=None, help="envs (default: every registered one)")
    p.add_argument("--layouts", type=int, default=1000, help="random layouts per env (default: 1000)")
    p.add_argument("--key", type=int, default=0, help="the master key the layouts are drawn from")
    p.add_argument("--json", default=None, help="write the histograms to this file")
    args = p.parse_args()
    if args.layouts < 1:
        p.error(f"--layouts must be a positive integer, got {args.layouts}")
    import immorl_jax

    immorl_jax.use_host_devices()
    import jax
    import numpy as np

    from immorl_jax import envs, oracle
    from immorl_jax.envs import layouts

    names = args.envs or list(envs.names())
    out = []
    for name in names:
        env, canonical = envs.make(name, layout="canonical")
        random_env, params = envs.make(name, layout="random")
        draw = jax.jit(jax.vmap(lambda k: layouts.initial_layout(random_env, k, params)))
        stack = jax.tree_util.tree_map(np.asarray, draw(jax.random.split(jax.random.key(args.key), args.layouts)))
        start = time.perf_counter()
        sizes = [len(oracle.coverage_set(random_env, jax.tree_util.tree_map(lambda x: x[i], stack)))
                 for i in range(args.layouts)]
        seconds = time.perf_counter() - start
        counts = {int(k): int(v) for k, v in zip(*np.unique(sizes, return_counts=True))}
        row = {"env": name, "layouts": args.layouts, "key": args.key,
               "canonical_size": len(oracle.coverage_set(env, canonical)), "sizes": counts,
               "share_at_least_2": float(np.mean(np.asarray(sizes) >= 2)), "seconds": seconds}
        out.append(row)
        hist = ", ".join(f"{k}: {v}" for k, v in counts.items())
        print(f"{name}: coverage-set sizes over {args.layouts} random layouts {{{hist}}}; "
              f"{100 * row['share_at_least_2']:.1f} % have >= 2 points; canonical map: {row['canonical_size']} "
              f"({seconds:.1f} s)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
