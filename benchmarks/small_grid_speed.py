"""What a user waits for on a small grid: every env x the paper's methods x condition (24
configurations in 12 compiled programs; test_experiment2's budget, 3 seeds, 1 device) through
``jobs.run``, cold (trace + compile + run, no persistent compile cache) and warm (the same call
again, the programs in memory).

Used to check that a restructuring costs no speed: run it on the code before and after, on the
same machine, back to back (``benchmarks/README.md``). Prints one JSON line.

    python benchmarks/small_grid_speed.py [--label NAME]
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--label", default="", help="a name for the JSON line (e.g. the commit)")
    args = p.parse_args()
    t0 = time.perf_counter()
    import immorl_jax

    immorl_jax.use_host_devices()
    import jax

    from immorl_jax.experiments import config as C
    from immorl_jax.experiments import jobs

    small = dict(n_episodes=200, episodes_per_proposal=25, warmup_proposals=2, predictor_fit_steps=20,
                 predictor_steps_per_sample=2, explorer_updates_per_proposal=2, explorer_batch_size=4,
                 episodes_per_weight=50, tlo_preferences=4, test_preferences=3, test_episodes_per_preference=100,
                 eval_episodes=2)
    grid = [jobs.Job(e, C.preset("default", method=m, condition=c, **small), seeds=3, key=0)
            for e in immorl_jax.envs.names() for m in immorl_jax.methods.paper_methods() for c in C.CONDITIONS]
    t1 = time.perf_counter()
    jobs.run(grid, devices=1)
    t2 = time.perf_counter()
    jobs.run(grid, devices=1)
    t3 = time.perf_counter()
    print(json.dumps({"label": args.label, "configs": len(grid), "programs": len(jobs.groups(grid)),
                      "import_s": round(t1 - t0, 2), "cold_s": round(t2 - t1, 1), "warm_s": round(t3 - t2, 2),
                      "jax": jax.__version__}))


if __name__ == "__main__":
    main()
