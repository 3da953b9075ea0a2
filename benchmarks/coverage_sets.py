"""How many policies does a world need? The exact coverage-set size of random layouts, per env
(SPEC 2: a layout must keep its env's trade-off).

Draws ``--layouts`` runs' layouts per env two ways: the generator's first draw
(``envs.layouts.initial_layout`` from each run's layout key: uniform cells, RG's guarded
corner) and the layout a run gets (``experiments.layouts.run_layouts``: the first draw, redrawn while
its coverage set has fewer than ``env.min_coverage_set`` points). It computes each one's exact
convex coverage set over the default weight grid (``oracle.coverage_sets``: 11 weights for two
objectives, 66 for three) and prints the histograms of the set sizes, with the canonical map's
size beside them. A layout with one point has one policy optimal at every preference: it
cannot tell coverage sets apart.

    python benchmarks/coverage_sets.py --envs dst rg --layouts 1000 --json out.json

``--json`` keys, one object per env: ``env``, ``layouts``, ``key``, ``canonical_size``,
``sizes`` ({size: count} of the first draws), ``share_at_least_2``, ``screened_sizes`` and
``screened_share_at_least_2`` (of the runs' layouts), ``redrawn`` (runs whose first draw was
replaced), ``seconds`` (the coverage sets' wall time, the first, compiling call included) and
``screen_seconds`` (``run_layouts``' wall time).

``--moved`` measures the non-stationary condition's layouts instead (SPEC 2: a quarter of the
objects move every 100 episodes, unscreened): for ``--layouts`` runs of the default study (run
keys ``split(key(KEY), layouts)``, the default 2,500 training episodes, 10 test preferences of
250 episodes), the layout in force when each test preference's first episode starts, replayed
with the run's own moves (``learners.nonstationary.advance`` and ``layout_at``, the draws the
runs make), and its coverage-set size. Keys ``moved_sizes`` ({size: count} over runs x
preferences), ``moved_one_policy`` (layouts with one point: one policy optimal at every
preference), ``moved_layouts`` and ``first_sizes`` (the runs' initial, screened layouts).

    python benchmarks/coverage_sets.py --moved --layouts 15 --json moved.json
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
    p.add_argument("--moved", action="store_true",
                   help="the layouts in force at the non-stationary runs' test preferences instead")
    args = p.parse_args()
    if args.layouts < 1:
        p.error(f"--layouts must be a positive integer, got {args.layouts}")
    import immorl_jax

    immorl_jax.use_host_devices()
    import jax
    import numpy as np

    from immorl_jax import envs, oracle
    from immorl_jax.envs import layouts
    from immorl_jax.experiments import layouts as screen

    names = args.envs or list(envs.names())
    out = []
    if args.moved:
        out = [moved_layouts(name, args.layouts, args.key) for name in names]
        names = []
    for name in names:
        env, canonical = envs.make(name, layout="canonical")
        random_env, params = envs.make(name, layout="random")
        run_keys = jax.random.split(jax.random.key(args.key), args.layouts)
        with immorl_jax.host.rng_mode():  # the PRNG mode every run's program draws in
            first = np.asarray(jax.jit(jax.vmap(
                lambda k: layouts.initial_layout(random_env, layouts.run_layout_key(k), params).obj_pos))(run_keys))
        start = time.perf_counter()
        screened = screen.run_layouts(random_env, run_keys, params)
        screen_seconds = time.perf_counter() - start
        start = time.perf_counter()
        sizes = [len(c) for c in oracle.coverage_sets(random_env, screened.replace(obj_pos=first))]
        seconds = time.perf_counter() - start
        kept = [len(c) for c in oracle.coverage_sets(random_env, screened)]

        def counts(v):
            return {int(k): int(n) for k, n in zip(*np.unique(v, return_counts=True))}

        row = {"env": name, "layouts": args.layouts, "key": args.key,
               "canonical_size": len(oracle.coverage_set(env, canonical)), "sizes": counts(sizes),
               "share_at_least_2": float(np.mean(np.asarray(sizes) >= 2)), "screened_sizes": counts(kept),
               "screened_share_at_least_2": float(np.mean(np.asarray(kept) >= 2)),
               "redrawn": int(np.sum(np.any(np.asarray(screened.obj_pos) != first, axis=(1, 2)))),
               "seconds": seconds, "screen_seconds": screen_seconds}
        out.append(row)

        def hist(c):
            return ", ".join(f"{k}: {v}" for k, v in c.items())

        print(f"{name}: coverage-set sizes over {args.layouts} layouts: first draws {{{hist(row['sizes'])}}} "
              f"({100 * row['share_at_least_2']:.1f} % >= 2); runs' layouts {{{hist(row['screened_sizes'])}}} "
              f"({100 * row['screened_share_at_least_2']:.1f} % >= 2, {row['redrawn']} redrawn); canonical map: "
              f"{row['canonical_size']} ({seconds:.1f} s coverage sets, {screen_seconds:.1f} s screen)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


def _counts(v) -> dict:
    import numpy as np

    return {int(k): int(n) for k, n in zip(*np.unique(v, return_counts=True))}


def moved_layouts(name: str, runs: int, key: int) -> dict:
    """The coverage-set sizes of the layouts in force at the test preferences of ``runs``
    non-stationary runs of the default study on env ``name`` (``--moved``)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import immorl_jax
    from immorl_jax import envs, oracle
    from immorl_jax.experiments import layouts as screen
    from immorl_jax.experiments import preset
    from immorl_jax.learners import nonstationary

    cfg = preset("default", condition="non-stationary")
    env, params = envs.make(name, layout="random")
    run_keys = jax.random.split(jax.random.key(key), runs)
    first = screen.run_layouts(env, run_keys, params)
    starts = [cfg.n_episodes + t * cfg.test_episodes_per_preference for t in range(cfg.test_preferences)]

    def one_run(run_key, layout):
        clk = nonstationary.clock(run_key, jnp.float32(1.0), cfg.static)
        cells = []
        for e in starts:  # a Python loop over 10 fixed episode numbers, outside any step loop
            before, _ = nonstationary.advance(env, clk, layout, 0, e)
            cells.append(nonstationary.layout_at(env, clk, before, e).obj_pos)
        return jnp.stack(cells)

    start = time.perf_counter()
    with immorl_jax.host.rng_mode():  # the PRNG mode every run's program draws in
        cells = np.asarray(jax.jit(jax.vmap(one_run))(run_keys, first))  # (runs, T, n_objects, 2)
    stack = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x)[:1], cells.shape[0] * cells.shape[1], axis=0),
                                   first).replace(obj_pos=cells.reshape((-1,) + cells.shape[2:]))
    sizes = [len(c) for c in oracle.coverage_sets(env, stack)]
    first_sizes = [len(c) for c in oracle.coverage_sets(env, first)]
    row = {"env": name, "moved_layouts": len(sizes), "runs": runs, "key": key, "moved_sizes": _counts(sizes),
           "moved_one_policy": int(np.sum(np.asarray(sizes) == 1)), "first_sizes": _counts(first_sizes),
           "seconds": time.perf_counter() - start}
    print(f"{name}: layouts in force at {runs} non-stationary runs' {len(starts)} test preferences: coverage-set sizes "
          f"{row['moved_sizes']}; one policy optimal everywhere: {row['moved_one_policy']} of {len(sizes)} "
          f"(initial layouts: {row['first_sizes']}; {row['seconds']:.1f} s)")
    return row


if __name__ == "__main__":
    main()
