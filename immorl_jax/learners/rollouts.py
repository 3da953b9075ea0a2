"""S-QL for use inside larger traced programs (paper Algorithm 1): ``make_rollout`` (one agent)
and ``make_rollouts`` (a batch of agents on one layout), whose ``vmap`` is the batch-level loop
of ``immorl_jax.learners.loop`` rather than a ``vmap``-ed ``while_loop``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from immorl_jax.envs.base import GridEnv
from immorl_jax.learners import loop


@functools.lru_cache(maxsize=None)
def make_rollout(env: GridEnv, n_episodes: int, budgeted: bool = False, counted: bool = False):
    """``rollout(key, params, w, q, hp) -> (q, stats)``, S-QL (Algorithm 1) for use inside a
    traced program.

    The unchecked, unjitted S-QL loop of one agent (``train``'s body, evaluation with
    ``greedy_hyperparams``), for callers that run S-QL as one stage of a bigger traced
    program (the IM-MORL proposal loop, OLS, the test protocol). Under ``vmap`` it does not
    become a ``vmap``-ed ``while_loop`` (which re-selects the whole carry, Q-tables included,
    between old and new values at every iteration) but the batch-level loop of ``train_batch``,
    through ``jax.custom_batching.custom_vmap``. Results are the same either way (tested).
    ``budgeted``: the loop honours ``hp.step_cap`` and the epsilon schedule (``loop.rollout_batch``).
    ``counted``: ``rollout(key, params, w, q, hp, episodes)`` runs a traced ``episodes`` (at most
    ``n_episodes``, the records' rows), so one traced loop serves segments of any length
    (``learners.engine``).
    """

    def per_agent(key, params, w, q, hp, episodes):
        return loop.rollout_one(key, env, params, w, q, hp, n_episodes, budgeted, episodes)

    def batched(axis_size, in_batched, key, params, w, q, hp, episodes):
        def lead(x, batched):
            return x if batched else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x))

        # A layout shared by the batch stays unbatched: its tables are built once.
        shared = not any(jax.tree_util.tree_leaves(in_batched[1]))
        key, w, q, hp, episodes = (
            jax.tree_util.tree_map(lead, arg, flags)
            for arg, flags in zip((key, w, q, hp, episodes), in_batched[:1] + in_batched[2:])
        )
        if not shared:
            params = jax.tree_util.tree_map(lead, params, in_batched[1])
        out = loop.rollout_batch(key, env, params, w, q, hp, n_episodes, shared=shared, budgeted=budgeted,
                                 episodes=episodes)[:2]
        return out, jax.tree_util.tree_map(lambda _: True, out)

    if counted:
        @jax.custom_batching.custom_vmap
        def rollout(key, params, w, q, hp, episodes):
            return per_agent(key, params, w, q, hp, episodes)

        @rollout.def_vmap
        def _counted_rule(axis_size, in_batched, key, params, w, q, hp, episodes):
            return batched(axis_size, in_batched, key, params, w, q, hp, episodes)

        return rollout

    @jax.custom_batching.custom_vmap
    def rollout(key, params, w, q, hp):
        return per_agent(key, params, w, q, hp, None)

    @rollout.def_vmap
    def _rule(axis_size, in_batched, key, params, w, q, hp):
        return batched(axis_size, tuple(in_batched) + (None,), key, params, w, q, hp, None)

    return rollout


@functools.lru_cache(maxsize=None)
def make_rollouts(env: GridEnv, n_episodes: int):
    """``rollouts(keys, params, w, q, hp) -> (q, stats)``: ``make_rollout`` for a batch of
    agents on one layout, e.g. the policies of a set measured at once (``baselines.gpi``).

    ``keys``, ``w`` and ``q`` carry a leading agent axis; ``params`` and ``hp`` are the batch's.
    Under ``vmap`` (over seeds) the seeds' agents join one batch-level loop, agents x seeds
    rows, as ``make_rollout``'s agents do, instead of a ``vmap``-ed loop of loops.
    """

    def per_agent(x, n):
        return jnp.broadcast_to(x, (n,) + jnp.shape(x))

    @jax.custom_batching.custom_vmap
    def rollouts(keys, params, w, q, hp):
        n = keys.shape[0]
        hp = jax.tree_util.tree_map(lambda x: per_agent(x, n), hp)
        return loop.rollout_batch(keys, env, params, w, q, hp, n_episodes, shared=True)[:2]

    @rollouts.def_vmap
    def _rule(axis_size, in_batched, keys, params, w, q, hp):
        def lead(x, batched):
            return x if batched else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x))

        keys, w, q = (lead(x, b) for x, b in zip((keys, w, q), (in_batched[0], in_batched[2], in_batched[3])))
        n = keys.shape[1]
        flat = lambda x: x.reshape((axis_size * n,) + x.shape[2:])  # noqa: E731  (seed, agent) -> row
        hp = jax.tree_util.tree_map(lambda x, b: flat(per_agent(lead(x, b), n).swapaxes(0, 1)), hp, in_batched[4])
        shared = not any(jax.tree_util.tree_leaves(in_batched[1]))
        if not shared:  # each seed's layout, repeated for its agents
            params = jax.tree_util.tree_map(lambda x, b: flat(per_agent(lead(x, b), n).swapaxes(0, 1)),
                                            params, in_batched[1])
        q_out, stats = loop.rollout_batch(flat(keys), env, params, flat(w), flat(q), hp, n_episodes, shared=shared)[:2]
        unflat = lambda x: x.reshape((axis_size, n) + x.shape[1:])  # noqa: E731
        out = (unflat(q_out), jax.tree_util.tree_map(unflat, stats))
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return rollouts
