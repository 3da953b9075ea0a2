"""``immorl-jax sql``: a multi-seed S-QL run (paper Algorithm 1) in one compiled program.

Trains ``--seeds`` agents on one env under one preference, then rolls out each greedy policy,
and prints a per-seed table with the first call's time (compilation included) apart from a
second call's. Example::

    immorl-jax sql --env dst --seeds 15 --episodes 2500 --w 0.3 0.7
"""

from __future__ import annotations

import argparse
import time


def add_arguments(p: argparse.ArgumentParser) -> None:
    from immorl_jax import envs

    p.add_argument("--env", default=envs.DEFAULT, choices=envs.names(), help=f"grid world (default: {envs.DEFAULT})")
    p.add_argument("--seeds", type=int, default=15, help="independent runs (default: 15)")
    p.add_argument("--episodes", type=int, default=2500, help="training episodes per run (default: 2500)")
    p.add_argument("--eval-episodes", type=int, default=100, help="greedy episodes per run (default: 100)")
    p.add_argument("--w", type=float, nargs="+", default=None,
                   help="preference, one weight per objective summing to 1 (default: uniform)")
    p.add_argument("--layout", default="canonical", choices=("canonical", "random"),
                   help="canonical map for every run, or a random layout per run")
    p.add_argument("--alpha", type=float, default=0.1, help="learning rate (default: 0.1)")
    p.add_argument("--epsilon", type=float, default=0.1, help="exploration rate (default: 0.1)")
    p.add_argument("--gamma", type=float, default=0.99, help="discount (default: 0.99)")
    p.add_argument("--q-init", type=float, default=0.0,
                   help="initial value of every Q entry (default: 0, the paper's arbitrary init); "
                        "an optimistic value such as 130 on DST makes epsilon-greedy explore")
    p.add_argument("--key", type=int, default=0, help="master PRNG seed (default: 0)")


def prepare(args: argparse.Namespace):
    """Checks the options (a ``ValueError`` names the bad one) and returns the action."""
    import numpy as np

    from immorl_jax import envs, validation
    from immorl_jax.learners import sql

    env, params = envs.make(args.env, layout=args.layout)
    validation.check_positive_int("--seeds", args.seeds)
    validation.check_positive_int("--episodes", args.episodes)
    validation.check_positive_int("--eval-episodes", args.eval_episodes)
    w = np.full(env.n_objectives, 1.0 / env.n_objectives) if args.w is None else np.asarray(args.w)
    validation.check_preference("--w", w, env.n_objectives)
    hp = sql.SQLHyperparams(alpha=args.alpha, epsilon=args.epsilon, gamma=args.gamma)
    validation.check_finite("--q-init", args.q_init)
    for name in ("alpha", "epsilon", "gamma"):
        validation.check_unit_interval(f"--{name}", getattr(args, name))
    return lambda: _run(args, env, params, w, hp)


def _run(args, env, params, w, hp) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from immorl_jax import envs
    from immorl_jax.learners import sql

    key_layout, key_train, key_eval = jax.random.split(jax.random.key(args.key), 3)
    layouts = jax.vmap(lambda k: envs.initial_layout(env, k, params))(
        jax.random.split(key_layout, args.seeds)
    )
    w = jnp.asarray(w, jnp.float32)
    train_keys = jax.random.split(key_train, args.seeds)
    eval_keys = jax.random.split(key_eval, args.seeds)

    q0 = jnp.full(sql.zero_q(env).shape, args.q_init, jnp.float32)

    start = time.perf_counter()
    q, stats = sql.train_batch(train_keys, env, layouts, w, args.episodes, hp=hp, q_init=q0)
    greedy = sql.evaluate_batch(eval_keys, env, layouts, q, w, args.eval_episodes)
    jax.block_until_ready((q, greedy))
    first = time.perf_counter() - start
    start = time.perf_counter()
    q, stats = sql.train_batch(train_keys, env, layouts, w, args.episodes, hp=hp, q_init=q0)
    greedy = sql.evaluate_batch(eval_keys, env, layouts, q, w, args.eval_episodes)
    jax.block_until_ready((q, greedy))
    run = time.perf_counter() - start

    names = env.objective_names
    last = max(1, min(100, args.episodes // 10))
    print(
        f"S-QL on {env.name} ({args.layout} layout), {args.seeds} seeds x {args.episodes} episodes, "
        f"w = {np.round(np.asarray(w), 3).tolist()}, {len(jax.local_devices())} device(s)"
    )
    header = (
        f"{'seed':>4}  {'train w.R (last ' + str(last) + ')':>22}  "
        + "  ".join(f"{'greedy ' + n:>14}" for n in names)
        + f"  {'greedy w.R':>10}  {'env steps':>9}"
    )
    print(header)
    print("-" * len(header))
    steps = np.asarray(stats.length.sum(1) + greedy.length.sum(1))
    for i in range(args.seeds):
        vec = np.asarray(greedy.vector_return[i].mean(0))
        print(
            f"{i:>4}  {float(stats.scalar_return[i, -last:].mean()):>22.3f}  "
            + "  ".join(f"{v:>14.3f}" for v in vec)
            + f"  {float(greedy.scalar_return[i].mean()):>10.3f}  {int(steps[i]):>9d}"
        )
    mean_vec = np.asarray(greedy.vector_return.mean((0, 1)))
    print("-" * len(header))
    print(f"mean  {'':>22}  " + "  ".join(f"{v:>14.3f}" for v in mean_vec))
    print(
        f"first call (compile + run) {first:.2f} s; run alone {run:.3f} s; "
        f"{int(steps.sum()):,} env steps ({steps.sum() / run / 1e6:.1f} M steps/s)"
    )
    return 0
