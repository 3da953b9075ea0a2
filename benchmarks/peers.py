"""Today's tabular peers, ours against morl-baselines: MPMOQL-OLS and GPI-LS on the canonical maps.

``mpmoql-ols`` and ``gpi-ls`` (``immorl_jax.methods.mpmoql``, ``methods.gpi_ls``) reimplement
morl-baselines 1.3's ``MPMOQLearning(weight_selection_algo="ols" | "gpi-ls")``: vector
Q-learning at each weight the selection hands out, warm-started from the set's best table, and
GPI over the set at a test preference. This script runs both implementations on the same
worlds, scores both at the same test preferences against the same exact references, and times
them side by side. Per env (``--envs``, default dst, rg, sar), on the **canonical** map
(config field ``layout="canonical"``), at budget 1x (2,500 episodes: 10 weights of 250) on
every env and 10x (25,000: 10 of 2,500) on DST:

- **ours**: ``jobs.run`` of ``preset("default", method=m, condition="stationary",
  layout="canonical", n_episodes=N, episodes_per_weight=N // 10)``, ``--ours-seeds`` (15) seeds
  in one compiled program sharded over the cores (``immorl_jax.use_host_devices()``). Each
  method is run twice in this process: the first call compiles, the second is timed
  (``seconds``: the compiled call's wall time, ``result["seconds"]["group"]``; it includes the
  test phase's 10 x 250 adaptation episodes, which theirs has not); ``compile_s`` is the first
  call's wall time minus the second's.
- **theirs** (impl ``morl-baselines``): ``MPMOQLearning`` on our Gymnasium env
  (``immorl_jax.interop``: ``immorl/deep-sea-treasure-v0`` etc., whose default params are the
  canonical map), with ``learning_rate=0.1, gamma=0.99``, ``initial_epsilon = final_epsilon =
  0.1`` (our S-QL's epsilon: like for like), ``epsilon_ols`` = our config's ``ols_epsilon``
  (0.01), ``use_gpi_policy=False`` while training (each member's Q-learning acts on its own
  table, as ours does), ``transfer_q_table=True`` (as ours), ``log=False``.
  ``total_timesteps`` is our budget in env steps: the mean over our seeds of the learning steps
  ours took on that env at that budget (``result["env_steps"]["learning"]``), and
  ``timesteps_per_iteration`` a tenth of it (10 weights, as ours). ``--seeds`` (3) seeds, run
  one after another in Python. After training the agent acts by GPI (``agent.use_gpi_policy =
  True``; ``act(obs, w) = agent.eval(obs, w)``) and is scored by
  ``immorl_jax.evaluate.score_policy(..., layout="canonical")``: the same 10 test preferences
  (asserted equal to ours') and the same oracle and random values (asserted), each value the
  mean of 10 greedy rollouts (our ``eval_episodes``). ``--decayed-epsilon`` adds rows of theirs
  with the exploration first asked for, epsilon 1 -> 0.05 linearly over the whole budget
  (``epsilon`` field ``"1->0.05"``; the like-for-like rows have ``"0.1"``). Ours' fresh tables are
  zeros, as theirs (``mpmoql_q_init``, the peers' own setting); ``--optimistic`` adds rows of
  ours with ``mpmoql_q_init="optimistic"`` (the shared ``q_init``'s optimism, SPEC 3), on the
  same episode budget (their ``budget_steps`` are their own learning steps).

``--equal-steps`` instead runs both at **one budget in environment steps** per env, the one the
report's comparison at equal experience uses, the env's ``equal_steps``
(``experiments.reproduce.equal_steps_budget``: IM-MORL's mean learning steps at the paper's
budget, 73,600 on DST, 207,000 on RG, 115,800 on SAR; a tenth with ``--quick``), a tenth per
weight: ours with ``step_budget`` (every call stops at exactly N / 10 steps,
``learners.budget``), theirs with ``total_timesteps = N`` and
``timesteps_per_iteration = N / 10``; each with a constant epsilon 0.1 and with epsilon decayed
1 -> 0.05 over the N steps (ours: ``initial_epsilon=1, epsilon=0.05, epsilon_decay_steps=N``, the
same linear formula; theirs restarts each iteration's first step at ``initial_epsilon``, one step
in N / 10). Rows have ``budget`` ``"steps"`` and ``step_budget`` N; theirs' ``--seeds`` default to
5, and a line per pair says whether ours' mean value sum is above, within or below theirs'
per-seed range. With ``--json`` the file's episode-budget rows are kept (and an episode-budget
run keeps its rows at equal steps). ``--keep-theirs`` (with
``--json``) reads theirs' rows from the file instead of running them again, for a change to ours
alone (their code is the same; the rows say when they ran in ``machine``).

Per seed, from the 10 test preferences (both implementations alike):

- ``value_sum``: the sum of the zero-shot values (ours: ``result["per_preference_zero_shot"]``,
  the GPI policy's greedy value; theirs: ``score_policy``'s ``value``): undiscounted ``w .
  return`` of an episode of at most 100 steps, the mean of 10 rollouts;
- ``solved``: how many preferences are within 1 % of the oracle: ``v >= v_oracle - 0.01 *
  (v_oracle - v_random)`` with ``v_oracle`` the exact optimum (``result["oracle"]["zero_shot"]``)
  and ``v_random`` the uniform random policy's exact value (``result["random"]["zero_shot"]``) at
  that preference on that layout, i.e. a cell score (docs/scores.md) of at least 0.99;
- ``policies``: the filled slots of the held coverage set (ours:
  ``result["records"]["held"]["mask"]`` summed; theirs: ``len(agent.policies)``).

``--json PATH`` writes a list of rows, one per (method, impl, env, budget[, epsilon]), with keys
``method``, ``impl`` (``"ours"`` / ``"morl-baselines"``), ``env``, ``budget`` (``"1x"`` /
``"10x"``), ``budget_steps`` (the learning env steps given: ours' mean, theirs'
``total_timesteps``), ``value_sum``, ``solved``, ``policies`` (each ``{"mean", "std" (ddof 1),
"per_seed"}``), ``oracle_sum`` and ``random_sum`` (the sums over the 10 preferences of the
exact references on the canonical map: the scale of ``value_sum``), ``seconds`` (ours: the timed
call, all seeds together; theirs: training plus scoring, all seeds, one after another),
``seconds_per_seed``, ``seeds``, ``epsilon``, ``q_init`` (the initial tables: ours' config
field ``mpmoql_q_init``, ``"zeros"`` for theirs), ``env_steps`` (per-seed learning and evaluation steps; for theirs the learning steps
``agent.global_step``), and per impl: ours ``compile_s``, ``first_call_s``; theirs
``train_s`` and ``score_s`` (per seed), ``random_weights`` (per seed, the iterations whose weight
was random because the selection had none left) and ``env_step_us`` (the mean cost of one step of
our Gymnasium env here, measured before the row: most of theirs' time). A last entry
``{"machine": ...}`` holds the machine and versions (``_common.machine_info`` with torch and
morl-baselines). Timings on a 2-core machine shared with other work are indicative only;
``other_processes_cores`` says how busy the rest of the machine was.

Needs the ``peers`` extra (morl-baselines, torch, pycddlib) in a venv of its own::

    python -m venv /tmp/peers-venv && /tmp/peers-venv/bin/pip install torch==2.13.0
    /tmp/peers-venv/bin/pip install -e ".[peers,gym,report]"
    /tmp/peers-venv/bin/python benchmarks/peers.py --json peers.json          # the full run
    /tmp/peers-venv/bin/python benchmarks/peers.py --quick                    # a small check
    /tmp/peers-venv/bin/python benchmarks/peers.py --equal-steps --json peers.json  # equal steps
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import sys
import time
from importlib import metadata

from _common import OtherLoad, machine_info, machine_line, warn_if_shared

METHODS = {"mpmoql-ols": "ols", "gpi-ls": "gpi-ls"}  # ours -> morl-baselines' weight_selection_algo
GYM_IDS = {"dst": "immorl/deep-sea-treasure-v0", "rg": "immorl/resource-gathering-v0",
           "sar": "immorl/search-rescue-v0"}
EPISODES_1X = 2500  # the paper's training budget (10 weights of 250 episodes)
WEIGHTS = 10  # ours' solver calls: n_episodes // episodes_per_weight
BUDGETS = {"dst": (1, 10), "rg": (1,), "sar": (1,)}
SOLVED = 0.01  # a preference is solved within this share of the oracle's range (oracle - random)
LIKE_FOR_LIKE = "0.1"
DECAYED = "1->0.05"
QUICK_EPISODES = 500  # --quick: 10 weights of 50 episodes


def _stats(per_seed) -> dict:
    values = [float(v) for v in per_seed]
    return {"mean": statistics.fmean(values), "std": statistics.stdev(values) if len(values) > 1 else None,
            "per_seed": values}


def solved_count(value, best, rand):
    """Per seed, the preferences whose value is within ``SOLVED`` of the oracle's range (v_oracle
    - v_random at that preference): ``v >= v_oracle - SOLVED * (v_oracle - v_random)``."""
    import numpy as np

    value, best, rand = (np.asarray(x, np.float64) for x in (value, best, rand))
    return (value >= best - SOLVED * (best - rand)).sum(axis=-1)


def _explore(epsilon: str, steps: int | None) -> dict:
    """Ours' exploration fields for theirs' schedule: a constant 0.1, or 1 -> 0.05 over the
    ``steps`` of a step budget (the schedule needs one: SPEC 7)."""
    if epsilon == LIKE_FOR_LIKE:
        return {"epsilon": 0.1}
    return {"epsilon": 0.05, "initial_epsilon": 1.0, "epsilon_decay_steps": steps}


def _config(method: str, n_episodes: int, q_init: str | None = None, steps: int | None = None,
            epsilon: str = LIKE_FOR_LIKE):
    from immorl_jax.experiments import preset

    extra = {} if q_init is None else {"mpmoql_q_init": q_init}
    return preset("default", method=method, condition="stationary", layout="canonical",
                  n_episodes=n_episodes, episodes_per_weight=n_episodes // WEIGHTS, step_budget=steps,
                  **_explore(epsilon, steps), **extra)


def run_ours(env_name: str, method: str, n_episodes: int, seeds: int, key: int, q_init: str | None = None,
             steps: int | None = None, epsilon: str = LIKE_FOR_LIKE) -> dict:
    """Ours: ``seeds`` seeds in one compiled program; the first call compiles, the second is timed.
    ``q_init``: the config's ``mpmoql_q_init`` (None: the preset's) initial tables; ``steps``: a
    step budget (None: the episode budget); ``epsilon``: ``LIKE_FOR_LIKE`` or ``DECAYED``."""
    import numpy as np

    from immorl_jax.experiments import jobs

    cfg = _config(method, n_episodes, q_init, steps, epsilon)
    job = jobs.Job(env_name, cfg, seeds=seeds, key=key)
    start = time.perf_counter()
    jobs.run([job])
    first = time.perf_counter() - start
    load = OtherLoad()
    start = time.perf_counter()
    [result] = jobs.run([job])
    wall = time.perf_counter() - start
    seconds = float(result["seconds"]["group"])
    zero_shot = np.asarray(result["per_preference_zero_shot"], np.float64)  # (seeds, T)
    best = np.asarray(result["oracle"]["zero_shot"], np.float64)
    rand = np.asarray(result["random"]["zero_shot"], np.float64)
    held = np.asarray(result["records"]["held"]["mask"], bool)
    used = {k: [int(v) for v in vs] for k, vs in result["env_steps"].items()}  # Method.env_steps
    return {
        "method": method, "impl": "ours", "env": env_name, "seeds": seeds, "epsilon": epsilon, "step_budget": steps,
        "q_init": cfg.mpmoql_q_init, "n_episodes": n_episodes, "episodes": result["episodes"], "env_steps": used,
        "budget_steps": float(np.mean(used["learning"])),
        "value_sum": _stats(zero_shot.sum(axis=1)),
        "solved": _stats(solved_count(zero_shot, best, rand)),
        "policies": _stats(held.reshape(seeds, -1).sum(axis=1)),
        "oracle_sum": float(best[0].sum()), "random_sum": float(rand[0].sum()),
        "seconds": seconds, "seconds_per_seed": seconds / seeds, "wall_s": wall,
        "compile_s": max(first - wall, 0.0), "first_call_s": first,
        "other_processes_cores": load.cores(),
        # for theirs' checks: the test preferences and the references they must share
        "_preferences": np.asarray(result["test_preferences"], np.float64),
        "_oracle": best, "_random": rand,
    }


def env_step_us(env_name: str, n: int = 2000) -> float:
    """Microseconds per step of our Gymnasium env (random actions, resets included)."""
    import gymnasium
    import numpy as np

    import immorl_jax.interop  # noqa: F401  (registers the ids)

    env = gymnasium.make(GYM_IDS[env_name], seed=0)
    env.reset()
    env.step(0)  # the first call compiles
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
        if terminated or truncated:
            env.reset()
    return (time.perf_counter() - start) / n * 1e6


def train_theirs(env_name: str, algo: str, total: int, seed: int, epsilon: str, ols_epsilon: float):
    """One morl-baselines ``MPMOQLearning`` trained for ``total`` steps on our Gymnasium env;
    ``(agent, random_weights)``."""
    import gymnasium
    import numpy as np
    from morl_baselines.multi_policy.multi_policy_moqlearning.mp_mo_q_learning import MPMOQLearning

    import immorl_jax.interop  # noqa: F401  (registers the ids)

    env = gymnasium.make(GYM_IDS[env_name], seed=2 * seed)
    env.action_space.seed(2 * seed)  # its epsilon-greedy draws its random actions here
    eval_env = gymnasium.make(GYM_IDS[env_name], seed=2 * seed + 1)
    eval_env.action_space.seed(2 * seed + 1)
    explore = (dict(initial_epsilon=0.1, final_epsilon=0.1) if epsilon == LIKE_FOR_LIKE
               else dict(initial_epsilon=1.0, final_epsilon=0.05, epsilon_decay_steps=total))
    agent = MPMOQLearning(env, learning_rate=0.1, gamma=0.99, weight_selection_algo=algo, epsilon_ols=ols_epsilon,
                          use_gpi_policy=False, transfer_q_table=True, log=False, seed=seed, **explore)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):  # its LinearSupport prints every step of its queue
        agent.train(total_timesteps=total, eval_env=eval_env, ref_point=np.zeros(agent.reward_dim),
                    timesteps_per_iteration=total // WEIGHTS)
    return agent, printed.getvalue().count("Using a random weight instead")


def run_theirs(env_name: str, method: str, ours: dict, seeds: int, key: int, epsilon: str) -> dict:
    import numpy as np

    from immorl_jax.evaluate import score_policy

    per_iter = (ours["step_budget"] or int(round(ours["budget_steps"]))) // WEIGHTS
    total = per_iter * WEIGHTS
    ols_epsilon = _config(method, ours["n_episodes"]).ols_epsilon
    step_us = env_step_us(env_name)
    load = OtherLoad()
    agents, train_s, random_weights, steps = [], [], [], []
    for seed in range(seeds):
        start = time.perf_counter()
        agent, n_random = train_theirs(env_name, METHODS[method], total, seed, epsilon, ols_epsilon)
        train_s.append(time.perf_counter() - start)
        agent.use_gpi_policy = True  # act by GPI over the set at a test preference, as ours
        agents.append(agent)
        random_weights.append(n_random)
        steps.append(int(agent.global_step))
    start = time.perf_counter()
    scored = score_policy([lambda obs, w, a=a: a.eval(obs, w) for a in agents], env_name, runs=seeds, key=key,
                          layout="canonical")
    score_s = time.perf_counter() - start
    # the same test preferences and the same exact references as ours (the canonical map)
    np.testing.assert_allclose(scored["preferences"], ours["_preferences"], rtol=0, atol=1e-6)
    for i in range(seeds):
        np.testing.assert_allclose(scored["oracle"][i], ours["_oracle"][0], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(scored["random"][i], ours["_random"][0], rtol=1e-6, atol=1e-6)
    value = np.asarray(scored["value"], np.float64)
    seconds = sum(train_s) + score_s
    return {
        "method": method, "impl": "morl-baselines", "env": env_name, "seeds": seeds, "epsilon": epsilon,
        "step_budget": ours["step_budget"],
        "q_init": "zeros", "weight_selection_algo": METHODS[method], "epsilon_ols": ols_epsilon,
        "budget_steps": total, "timesteps_per_iteration": per_iter, "env_steps": {"learning": steps},
        "value_sum": _stats(value.sum(axis=1)),
        "solved": _stats(solved_count(value, scored["oracle"], scored["random"])),
        "policies": _stats([len(a.policies) for a in agents]),
        "oracle_sum": float(np.sum(scored["oracle"][0])), "random_sum": float(np.sum(scored["random"][0])),
        "seconds": seconds, "seconds_per_seed": seconds / seeds, "train_s": train_s,
        "score_s": score_s, "random_weights": random_weights, "env_step_us": step_us,
        "other_processes_cores": load.cores(),
    }


def spread_verdict(ours: dict, theirs: dict) -> str:
    """Ours' mean value sum against theirs' per-seed range: "above", "within" or "below"."""
    low, high = min(theirs["value_sum"]["per_seed"]), max(theirs["value_sum"]["per_seed"])
    mean = ours["value_sum"]["mean"]
    return "above" if mean > high else "within" if mean >= low else "below"


def _file_rows(path: str) -> list:
    """The rows of an earlier ``--json`` file, its machine entry left out; none if it is absent."""
    try:
        with open(path) as f:
            return [r for r in json.load(f) if "machine" not in r]
    except FileNotFoundError:
        return []


def _kept_rows(path: str, equal_steps: bool) -> list:
    """The rows of an earlier ``--json`` file that this run does not write: an ``--equal-steps``
    run keeps the episode-budget rows, an episode-budget run the rows at equal steps (the machine
    entry is written again)."""
    return [r for r in _file_rows(path) if (r.get("budget") == "steps") != equal_steps]


def _theirs_rows(path: str) -> dict:
    """Theirs' rows of an earlier ``--json`` file, by (env, method, budget, epsilon)."""
    return {(r["env"], r["method"], r["budget"], r["epsilon"]): r for r in _file_rows(path)
            if r.get("impl") == "morl-baselines"}


def _cell(stat: dict, digits: int) -> str:
    std = "-" if stat["std"] is None else f"{stat['std']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {std}"


def print_row(r: dict, budget: str) -> None:
    impl = r["impl"] if r["epsilon"] == LIKE_FOR_LIKE else f"{r['impl']} eps {r['epsilon']}"
    if r["impl"] == "ours" and r["q_init"] != "zeros":
        impl += f" q_init {r['q_init']}"
    print(f"{r['env']:<4} {budget:>4} {r['method']:<11} {impl:<27} {r['budget_steps']:>11,.0f} "
          f"{_cell(r['value_sum'], 2):>18} {_cell(r['solved'], 1):>12} {_cell(r['policies'], 1):>12} "
          f"{r['seconds']:>9.1f} {r['seconds_per_seed']:>8.2f}", flush=True)
    warn_if_shared(r.get("other_processes_cores"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", default="dst,rg,sar")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--seeds", type=int, default=3, help="seeds of theirs (run one after another; default 3)")
    p.add_argument("--ours-seeds", type=int, default=15, help="seeds of ours (one program; default 15)")
    p.add_argument("--key", type=int, default=0, help="the master key of ours' runs and of the scoring")
    p.add_argument("--quick", action="store_true",
                   help=f"a small check: {QUICK_EPISODES} episodes (1x) on each env, no 10x, 2 seeds of theirs")
    p.add_argument("--decayed-epsilon", action="store_true",
                   help="also theirs with epsilon 1 -> 0.05 decaying over the budget")
    p.add_argument("--optimistic", action="store_true",
                   help="also ours with mpmoql_q_init='optimistic' (the shared q_init's optimism) beside the "
                        "default zero tables (theirs')")
    p.add_argument("--equal-steps", action="store_true",
                   help="instead: both implementations at one step budget per env (its equal_steps: IM-MORL's "
                        "learning steps at the paper's budget), with a constant and a decayed epsilon each; "
                        "with --json the file's other rows are kept (and the other way round)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the rows to this file")
    p.add_argument("--keep-theirs", action="store_true",
                   help="with --json: theirs' rows are read from the file, not run again (for a change to ours "
                        "only: their code is the same); ours' rows run again")
    args = p.parse_args(argv)
    envs_ = args.envs.split(",")
    methods = args.methods.split(",")
    for name in envs_:
        if name not in GYM_IDS:
            p.error(f"--envs: {name!r} is not one of {', '.join(GYM_IDS)}")
    for m in methods:
        if m not in METHODS:
            p.error(f"--methods: {m!r} is not one of {', '.join(METHODS)}")
    if args.seeds < 1 or args.ours_seeds < 1:
        p.error("--seeds and --ours-seeds must be positive")
    if args.keep_theirs and not args.json:
        p.error("--keep-theirs reads theirs' rows from --json's file: give --json")
    theirs_kept = _theirs_rows(args.json) if args.keep_theirs else {}

    def theirs_of(name, m, ours, eps, budget):
        """Theirs' row for ours: the file's with --keep-theirs, else a new run."""
        if args.keep_theirs:
            key = (name, m, budget, eps)
            if key not in theirs_kept:
                p.error(f"--keep-theirs: {args.json} has no row of theirs for {key}")
            return theirs_kept[key]
        return run_theirs(name, m, ours, args.seeds, args.key, eps)
    if args.quick and args.seeds == 3:
        args.seeds = 2
    elif args.equal_steps and args.seeds == 3:
        args.seeds = 5  # their value sums vary widely between seeds (DST: 60 to 119): a spread needs 5

    import immorl_jax

    immorl_jax.use_host_devices()  # one XLA CPU device per core, before any JAX work

    info = machine_info()
    for dist in ("morl-baselines", "torch", "pycddlib"):
        try:
            info[dist.replace("-", "_")] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            info[dist.replace("-", "_")] = None
    print(machine_line(info) + f", morl-baselines {info['morl_baselines']}, torch {info['torch']}")
    print(f"# ours: {args.ours_seeds} seeds in one program; theirs: {args.seeds} seeds one after another. "
          f"value sum, solved (of 10 test preferences, within {SOLVED:.0%} of oracle - random) and policies: "
          "mean ± std over seeds")
    print(f"{'env':<4} {'bud':>4} {'method':<11} {'impl':<27} {'steps':>11} {'value sum':>18} {'solved':>12} "
          f"{'policies':>12} {'seconds':>9} {'s/seed':>8}")
    rows = []
    kept = _kept_rows(args.json, args.equal_steps) if args.json else []
    start_all = time.perf_counter()

    def add(row: dict) -> None:
        # each row is written as it comes, so a long run that is stopped keeps its rows
        rows.append({k: v for k, v in row.items() if not k.startswith("_")})
        if args.json:
            with open(args.json, "w") as f:
                json.dump(kept + rows + [{"machine": info}], f, indent=1)
                f.write("\n")

    if args.equal_steps:
        for name in envs_:
            from immorl_jax.experiments.reproduce import equal_steps_budget

            steps = equal_steps_budget(name, quick=args.quick)  # the env's equal_steps, a tenth with --quick
            for m in methods:
                for eps in (LIKE_FOR_LIKE, DECAYED):
                    ours = run_ours(name, m, EPISODES_1X, args.ours_seeds, args.key, steps=steps, epsilon=eps)
                    ours["budget"] = "steps"
                    print_row(ours, "steps")
                    add(ours)
                    theirs = theirs_of(name, m, ours, eps, "steps")
                    theirs["budget"] = "steps"
                    print_row(theirs, "steps")
                    add(theirs)
                    print(f"#   {name} {m} eps {eps}: ours {spread_verdict(ours, theirs)} theirs' spread")
        print(f"# total wall time {time.perf_counter() - start_all:.0f} s")
        return 0

    for name in envs_:
        budgets = (1,) if args.quick else BUDGETS[name]
        for mult in budgets:
            n_episodes = (QUICK_EPISODES if args.quick else EPISODES_1X) * mult
            budget = f"{mult}x"
            for m in methods:
                ours = run_ours(name, m, n_episodes, args.ours_seeds, args.key)
                ours["budget"] = budget
                print_row(ours, budget)
                add(ours)
                for eps in (LIKE_FOR_LIKE, DECAYED) if args.decayed_epsilon else (LIKE_FOR_LIKE,):
                    theirs = theirs_of(name, m, ours, eps, budget)
                    theirs["budget"] = budget
                    print_row(theirs, budget)
                    add(theirs)
                if args.optimistic:
                    optimistic = run_ours(name, m, n_episodes, args.ours_seeds, args.key, q_init="optimistic")
                    optimistic["budget"] = budget
                    print_row(optimistic, budget)
                    add(optimistic)
    print(f"# total wall time {time.perf_counter() - start_all:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
