"""The TLO baseline (Gabor et al. 1998; paper section 3.1.2; SPEC section 6): a coverage set of
TLO policies learned at uniform preferences.

``tlo_preferences`` preferences drawn uniformly from the simplex share the training budget
equally; at each, vector Q-learning acts and bootstraps with TLO's thresholded lexicographic
order (``learners.tlo``), starting from a fresh table (``q_init``: zeros, or optimistic). Every policy joins the coverage set with
its vector value measured by greedy TLO rollouts; at a test preference the method starts from
the policy with the highest ``w . value`` (SPEC 7).

Decision: SPEC 6 fixes no acceptance threshold for TLO, so every learned policy is kept (a
dominated one is never picked at test time, so keeping it changes no result).
"""

from __future__ import annotations

from typing import Optional

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax.baselines import coverage_set
from immorl_jax.envs.base import GridEnv
from immorl_jax.learners import budget, engine, nonstationary, sql
from immorl_jax.learners import tlo as tlo_learner
from immorl_jax.preferences import uniform_preference


@struct.dataclass
class TLORecords:
    """One row per training preference of TLO (SPEC 6; leading axis: ``tlo_preferences``)."""

    weight: chex.Array  # (P, M) the training preference
    value: chex.Array  # (P, M) its policy's vector value (greedy TLO rollouts)
    scalar_return: chex.Array  # (P,) mean scalarized return of its training episodes
    moved: chex.Array  # (P,) int32 objects moved during its episodes
    steps: chex.Array  # (P,) int32 environment steps of its training episodes
    eval_steps: chex.Array  # (P,) int32 environment steps of the rollouts measuring its value
    episodes: chex.Array  # (P,) int32 training episodes it finished (a step budget cuts the last short)


def train(key, env: GridEnv, clk: nonstationary.Clock, params, hp: sql.SQLHyperparams, *,
          n_preferences: int, episodes: int, eval_episodes: int, q_init: str = "zeros",
          plan: Optional[budget.Plan] = None):
    """TLO training (SPEC 6), one seed, traced: ``n_preferences`` uniform preferences, ``episodes``
    episodes of the run's clock each from a fresh ``q_init`` vector table, each policy's value
    from ``eval_episodes`` greedy TLO rollouts; ``plan``: the run's budget over the preferences
    (``learners.budget``; a step budget caps each one's steps), or None for ``episodes`` each at
    ``hp`` (``budget.episode_plan``). Returns ``(cs, params, records)``."""
    sql.check_inputs(key, env, params, hp)
    n_pref = n_preferences
    per = episodes
    plan = budget.episode_plan(hp, n_pref, per) if plan is None else plan
    k_prefs, k_loop = jax.random.split(key)
    weights = jax.vmap(lambda k: uniform_preference(k, env.n_objectives))(jax.random.split(k_prefs, n_pref))

    def one(params, i):
        k_sql, k_eval = jax.random.split(jax.random.fold_in(k_loop, i))
        pref = tlo_learner.preference(weights[i], env.objective_bounds(params))
        q0 = sql.initial_q(env, "vector", weights[i], q_init, params)
        ran = engine.learn_and_measure(env, clk, (k_sql, k_eval), params, pref, q0, plan.hp_of(i), i * per,
                                       plan.rows, eval_episodes, plan.capped)
        stats = ran.stats
        ret = budget.mean_over_episodes(plan, stats, stats.scalar_return)
        return ran.params, (ran.q, TLORecords(weights[i], ran.value, ret, ran.moved, jnp.sum(stats.length),
                                              ran.eval_steps, budget.episodes_run(stats)))

    params, (qs, records) = jax.lax.scan(one, params, jnp.arange(n_pref))
    cs = coverage_set.CoverageSet(q=qs, value=records.value, weight=weights, mask=jnp.ones((n_pref,), bool))
    return cs, params, records
