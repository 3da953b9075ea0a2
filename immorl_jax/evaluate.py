"""Score any agent on the scale of the library's methods (SPEC 7's cell score; docs/scores.md).

``score_policy(act, env_name)`` plays a policy ``act(obs, w) -> action`` (a morl-baselines
agent's ``eval``, a hand-written rule, a JAX function) greedily in our Gymnasium env
(``immorl_jax.interop.GridWorldEnv``) on the layouts and at the test preferences that
``immorl-jax reproduce`` scores its methods on, and sets each (run, test preference) value
between the same two exact references (``immorl_jax.oracle``)::

    cell = (v - v_random) / (v_oracle - v_random)

0 is the uniform random policy, 1 the optimum. The cells, the per-run scores and the
aggregates (IQM with its stratified bootstrap interval, mean, optimality gap) come from
``immorl_jax.experiments.compare``, the functions the report's tables use, so an outside agent's
numbers sit in the same table as the zero-shot rows of OLS, TLO and IM-MORL.

``layouts(env_name)`` gives the runs' layouts beforehand, so an agent can be trained on each
run's own world (as every method of run i is), and ``act`` may then be one policy per run.
Both take ``layout="canonical"`` to play on the paper's map in every run instead (the runs a
config with ``layout="canonical"`` makes, e.g. ``benchmarks/peers.py``'s).
"""

from __future__ import annotations

from typing import Callable, Sequence, Union

import jax
import numpy as np

from immorl_jax import envs, host, oracle, validation
from immorl_jax.experiments import compare, protocol
from immorl_jax.experiments.config import CONDITIONS, LAYOUTS, preset
from immorl_jax.experiments.layouts import run_layouts

# ``immorl-jax reproduce``'s defaults (``experiments.reproduce.paper_jobs``, the CLI's
# ``--seeds`` and ``--key``, ``experiment2``): 15 runs, master key 0. tests/test_evaluate.py
# checks that they still are.
REPRODUCE_RUNS = 15
REPRODUCE_KEY = 0
# Only this condition is scored: in the other the layout moves during play, every 100
# episodes, on a clock that an outside agent's episodes do not drive.
SCORED_CONDITIONS = ("stationary",)
# The stream of a run key that seeds the Gymnasium env's rollouts at each test preference
# (folded in as ``protocol``'s streams are, so the values are a function of the run key).
ROLLOUT_STREAM = 0x6576616C  # "eval"

Policy = Callable[[np.ndarray, np.ndarray], object]


def _config():
    """The config ``reproduce`` runs (``preset("default")``): its layout rule, test preferences
    and greedy rollouts."""
    return preset("default")


def _env_name(env_name) -> str:
    allowed = tuple(envs.names()) + tuple(envs.aliases())
    return validation.check_choice("env_name", env_name, allowed)


def _run_keys(key: int, runs: int):
    # As ``jobs`` draws them: run i of ``reproduce --seeds runs --key key`` has
    # ``split(key(key), runs)[i]`` (``jobs.Job``, ``jobs.summarize``).
    return jax.random.split(jax.random.key(key), runs)


def _layout(layout) -> str:
    """The layout rule: the default config's (``reproduce``'s) for None, else a checked name."""
    return _config().layout if layout is None else validation.check_choice("layout", layout, LAYOUTS)


def _make(env_name: str, layout=None):
    """``(env, canonical params)`` under the layout rule ``layout`` (None: the default config's)."""
    return envs.make(env_name, layout=_layout(layout))


def layouts(env_name: str, *, runs: int = REPRODUCE_RUNS, key: int = REPRODUCE_KEY, layout: str | None = None) -> list:
    """The runs' layouts that ``score_policy`` plays on (SPEC 2's per-run layouts): run i's first
    layout, ``experiments.layouts.run_layouts`` from run i's key ``split(key(key), runs)[i]``, as ``immorl-jax
    reproduce --seeds runs --key key`` draws it for every method of run i.

    ``layout`` is the config field's rule: None (default) the default config's, ``reproduce``'s
    (``"random"``: each run its own draw); ``"canonical"`` the env's canonical map for every
    run, as a config with ``layout="canonical"`` plays.

    Returns:
        A list of ``runs`` params of the env, each one layout: pass one as
        ``GridWorldEnv(env_name, params=layout)`` (``immorl_jax.interop``) to train an agent
        on run i's world, or to ``immorl_jax.oracle``.
    """
    env, params = _make(_env_name(env_name), layout)
    runs = validation.check_positive_int("runs", runs)
    stack = run_layouts(env, _run_keys(validation.check_int_seed("key", key), runs), params)
    return [jax.tree_util.tree_map(lambda x, i=i: np.array(x[i]), stack) for i in range(runs)]


def _test_preferences(env, preferences) -> np.ndarray:
    if preferences is None:
        cfg = _config()
        return protocol.fixed_test_preferences(env.n_objectives, cfg.test_preferences,
                                               cfg.test_preference_seed).astype(np.float64)
    arr = validation.check_points("preferences", preferences, env.n_objectives)  # (T, M), finite
    # a preference is scored as given: this function has no normalize option to suggest
    return validation.check_preference("preferences", arr, env.n_objectives, rescale_hint=False)


def _policies(act, runs: int) -> list:
    if callable(act):
        return [act] * runs
    if isinstance(act, (str, bytes)) or not isinstance(act, Sequence):
        raise ValueError(f"act must be a callable act(obs, w) -> action, or a list of {runs} of them (one per "
                         f"run), got {type(act).__name__}")
    if len(act) != runs or not all(callable(a) for a in act):
        raise ValueError(f"act as a list must hold {runs} callables act(obs, w) -> action, one per run, got "
                         f"{len(act)} items")
    return list(act)


def _action(a, n_actions: int, where: str) -> int:
    """``act``'s return as an int action, or a ValueError naming it (no float, no NaN, no
    array of several actions, no bool)."""
    try:
        arr = np.asarray(a)
    except Exception:  # an object numpy cannot read (a torch tensor on a GPU, ...)
        arr = None
    if arr is None or arr.shape != () or arr.dtype.kind not in "iu":
        raise ValueError(f"act must return one integer action in 0..{n_actions - 1} (a Python or numpy int, or a "
                         f"0-d integer array), got {a!r} ({type(a).__name__}) {where}")
    v = int(arr)
    if not 0 <= v < n_actions:
        raise ValueError(f"act returned {v} {where}, outside the allowed actions 0..{n_actions - 1} "
                         "(0 up, 1 down, 2 left, 3 right)")
    return v


def _rollout_seeds(keys, n_preferences: int) -> np.ndarray:
    """(runs, T) Gymnasium seeds in [0, 2**31): one per (run, test preference), from the run's
    ``ROLLOUT_STREAM``."""
    def one(run_key):
        base = jax.random.fold_in(run_key, ROLLOUT_STREAM)
        bits = jax.vmap(lambda t: jax.random.bits(jax.random.fold_in(base, t), dtype=np.uint32))(
            np.arange(n_preferences))
        return bits >> 1

    with host.rng_mode():  # the library's PRNG mode, so the seeds do not depend on the global one
        return np.asarray(jax.vmap(one)(keys)).astype(np.int64)


def _play(gym_env, policy: Policy, w: np.ndarray, episodes: int, seed: int, where: str) -> np.ndarray:
    """The mean vector return of ``episodes`` greedy episodes of ``policy`` at ``w``
    (undiscounted, each episode truncated at the env's ``max_steps``, as the oracle's horizon)."""
    n_actions = int(gym_env.action_space.n)
    total = np.zeros(len(w), np.float64)
    for e in range(episodes):
        obs, _ = gym_env.reset(seed=seed if e == 0 else None)  # one stream for the episodes
        done, step = False, 0
        while not done:
            # a fresh copy each call: an agent that writes into w changes nothing here
            a = _action(policy(obs, w.copy()), n_actions, f"({where}, episode {e}, step {step})")
            obs, reward, terminated, truncated, _ = gym_env.step(a)
            total += reward
            done, step = terminated or truncated, step + 1
    return total / episodes


def score_policy(
    act: Union[Policy, Sequence[Policy]],
    env_name: str,
    *,
    preferences=None,
    runs: int = REPRODUCE_RUNS,
    key: int = REPRODUCE_KEY,
    episodes: int | None = None,
    condition: str = "stationary",
    layout: str | None = None,
) -> dict:
    """SPEC 7's cell scores of any policy, on the runs and test preferences of ``immorl-jax
    reproduce`` (docs/scores.md).

    Run i is ``reproduce``'s run i: its key is ``split(key(key), runs)[i]`` (``jobs.Job``: the
    CLI's ``--key``, default 0, and ``--seeds``, default 15; run i of ``runs=3`` is run i of
    ``reproduce --seeds 3``), and its layout is the first layout every method of that run plays,
    ``experiments.layouts.run_layouts`` (SPEC 2: drawn from the run key's layout stream, ``run_layout_key``,
    and screened for a trade-off) under the layout rule ``layout`` (default the default
    config's). The test
    preferences are the config's fixed set (``protocol.fixed_test_preferences``: its
    ``test_preferences`` and ``test_preference_seed``), unless given.

    At each (run, preference) the policy plays ``episodes`` episodes in our Gymnasium env
    (``interop.GridWorldEnv`` with that run's layout), seeded from the run key, and its value
    ``v`` is the mean undiscounted scalarized return ``w . sum_t r_t`` of an episode capped at the
    env's ``max_steps``: the measure of a method's zero-shot value (greedy rollouts,
    ``protocol.test_phase``) and the oracle's horizon. ``v_oracle`` is
    ``oracle.optimal_values`` and ``v_random`` ``oracle.random_values`` on the same layout and
    preference; ``compare.cell_scores`` sets ``v`` between them (a degenerate gap gives NaN).
    For SAR the oracle is a bound (it sees the step count and the victims found dead).

    Args:
        act: ``act(obs, w) -> action``: ``obs`` the int32 observation the Gymnasium env returns,
            ``w`` the (M,) float64 preference; an int action in ``0..3`` (a Python or numpy int
            or a 0-d integer array, JAX's included). Or a list of ``runs`` such callables, run i
            played by ``act[i]`` (an agent trained on ``layouts(env_name)[i]``).
        env_name: an env name or alias (``immorl_jax.envs.names()``, ``aliases()``).
        preferences: (T, M) test preferences, each row on the simplex; default the fixed set.
        runs: how many of the runs (``reproduce``'s ``--seeds``).
        key: the master seed (``reproduce``'s ``--key``).
        episodes: rollouts per cell; default the config's ``eval_episodes``, what a method's
            zero-shot value is the mean of. With an env without randomness (DST) and a
            deterministic ``act``, 1 gives the same value.
        condition: ``"stationary"`` only (a non-stationary layout moves during play).
        layout: the layout rule (the config field ``layout``): None (default) the default
            config's, ``reproduce``'s (``"random"``); ``"canonical"``: every run plays the
            env's canonical map (the runs of a config with ``layout="canonical"``: the same
            oracle and random values as its results' at each preference). The run keys, test
            preferences and rollout seeds are the same either way.

    Returns:
        ``{"env", "condition", "layout"`` (the rule played), ``"runs", "key", "episodes",
        "preferences"`` (T, M),
        ``"layouts"`` (runs, n_objects, 2) int32 object cells (the rest of each layout is the
        env's canonical params), ``"value"``, ``"oracle"``, ``"random"``, ``"cells"`` (each
        (runs, T) float64), ``"vector"`` (runs, T, M) mean vector returns, ``"score"`` (runs,)
        each run's run score over its scorable cells (``compare.scores``, the ratio of the sums; NaN for a run with none),
        ``"aggregates"`` (``compare.aggregates(cells)``: IQM, its stratified bootstrap 95 %
        interval, mean, optimality gap and counts)``}``.

    Raises:
        ValueError: an unknown env name, layout or condition, the non-stationary condition, bad
            ``preferences``, ``runs``, ``key`` or ``episodes``, an ``act`` that is not callable,
            and, while playing, an action that is not one integer in 0..3 (naming ``act``,
            what it returned and where).
    """
    name = _env_name(env_name)
    validation.check_choice("condition", condition, CONDITIONS)
    if condition not in SCORED_CONDITIONS:
        raise ValueError(f"condition={condition!r} is not supported by score_policy: only "
                         f"{', '.join(map(repr, SCORED_CONDITIONS))} (in the other the layout moves during play)")
    runs = validation.check_positive_int("runs", runs)
    key = validation.check_int_seed("key", key)
    episodes = _config().eval_episodes if episodes is None else validation.check_positive_int("episodes", episodes)
    policies = _policies(act, runs)
    env, params = _make(name, layout)
    prefs = _test_preferences(env, preferences)
    from immorl_jax.interop import GridWorldEnv  # the gym extra, needed only to play

    keys = _run_keys(key, runs)
    stack = run_layouts(env, keys, params)
    n_prefs, m = prefs.shape
    seeds = _rollout_seeds(keys, n_prefs)

    vector = np.zeros((runs, n_prefs, m), np.float64)
    for i in range(runs):
        world = jax.tree_util.tree_map(lambda x, i=i: np.asarray(x[i]), stack)
        gym_env = GridWorldEnv(name, params=world, layout=env.layout)
        for t in range(n_prefs):
            vector[i, t] = _play(gym_env, policies[i], prefs[t], episodes, int(seeds[i, t]), f"run {i}, preference {t}")
    value = np.einsum("rtm,tm->rt", vector, prefs)

    # every (run, preference) pair as one row of the oracle's batch
    rows = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), n_prefs, axis=0), stack)
    w_rows = np.tile(prefs, (runs, 1))
    best = oracle.optimal_values(env, rows, w_rows).reshape(runs, n_prefs)
    rand = oracle.random_values(env, rows, w_rows).reshape(runs, n_prefs)

    # a result as ``jobs.summarize`` writes it, with what ``compare`` reads of its zero-shot measure
    result = {"seeds": runs, "test_preferences": prefs,
              "objective_bounds": np.asarray(env.objective_bounds(params), np.float64),
              "per_preference_zero_shot": value, "oracle": {"zero_shot": best}, "random": {"zero_shot": rand}}
    cells = compare.cell_scores(result, "zero_shot")
    score = np.array([np.nan if s is None else s for s in compare.scores(result)["zero_shot_score"]], np.float64)
    return {"env": env.name, "condition": condition, "layout": env.layout, "runs": runs, "key": key,
            "episodes": episodes,
            "preferences": prefs, "layouts": np.asarray(stack.obj_pos, np.int32).copy(),
            "value": value, "oracle": best, "random": rand, "cells": cells, "vector": vector,
            "score": score, "aggregates": compare.aggregates(cells)}
