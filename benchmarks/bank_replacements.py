"""Does the region bank rank its policies? (SPEC 4; the measurement behind
``rfpb.bank.SCALED_STD_FLOOR``.)

For every env, IM-MORL's training run at the default budget (2,500 episodes, 100 proposals,
stationary) with beta on the raw returns (the literal Eq. 4, std floored at 1e-6) and on the
returns scaled to [0, 1] by the preference's bounds with several std floors. Prints one JSON
line per (env, variant): how many commits displaced a stored policy per run
(``replacements``), the share of bank slots whose beta exceeds 1e3 at the end
(``beta_over_1e3``: a policy nothing can displace), and the share of proposals with a negative
beta (``negative_beta``: where mean / std ranks the noisier of two policies higher).

    python benchmarks/bank_replacements.py [--seeds 5] [--envs dst rg sar]
"""

from __future__ import annotations

import argparse
import json

FLOORS = (1e-6, 0.01, 0.05, 0.1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--envs", nargs="+", default=None, help="envs (default: every registered one)")
    args = p.parse_args()
    import immorl_jax

    immorl_jax.use_host_devices()
    args.envs = args.envs or list(immorl_jax.envs.names())
    import jax
    import numpy as np

    from immorl_jax.experiments import config as C
    from immorl_jax.experiments import training
    from immorl_jax.rfpb import bank

    variants = [("raw", None)] + [("scaled", f) for f in FLOORS]
    for env_name in args.envs:
        for scale, floor in variants:
            cfg = C.preset("default", robustness_returns=scale)
            env, params = immorl_jax.make(env_name, layout=cfg.layout)
            keys = jax.random.split(jax.random.key(0), args.seeds)
            saved = bank.SCALED_STD_FLOOR
            if floor is not None:
                bank.SCALED_STD_FLOOR = floor  # read when the program is traced
            training.clear_cache()  # a new floor: trace again
            try:
                state, rec = training.run_seeds(keys, env, params, cfg, devices=1)
            finally:
                bank.SCALED_STD_FLOOR = saved
            replaced = np.asarray(rec.replaced).sum(axis=-1)
            beta = np.asarray(state.bank.beta)[np.asarray(state.bank.occupied)]
            print(json.dumps({
                "env": env_name, "returns": scale, "std_floor": 1e-6 if floor is None else floor,
                "replacements": float(replaced.mean()), "replacements_min": int(replaced.min()),
                "beta_over_1e3": float(np.mean(beta > 1e3)),
                "negative_beta": float(np.mean(np.asarray(rec.beta) < 0)),
                "seeds": args.seeds, "proposals": int(np.asarray(rec.beta).shape[-1]),
            }), flush=True)


if __name__ == "__main__":
    main()
