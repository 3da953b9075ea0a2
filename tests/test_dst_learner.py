"""Learners that learn (SPEC 3): with the default optimistic initial table, plain S-QL reaches
Deep Sea Treasure's front. At the 10 fixed test preferences (the experiments' default set),
2,500 episodes each on canonical DST, the greedy policies' summed value is within 1 % of the
optimum; the optimum comes from the front by hand (SPEC 2) and agrees with the oracle. From
zeros (the old default, an option) S-QL stays at the nearest treasure."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax import oracle
from immorl_jax.experiments import config as C
from immorl_jax.experiments import protocol
from immorl_jax.learners import sql

FRONT_STEPS = np.array([1, 3, 5, 7, 8, 9, 13, 14, 17, 19], float)  # SPEC 2
FRONT_VALUES = np.array([1, 2, 3, 5, 8, 16, 24, 50, 74, 124], float)


def _greedy_sum(q_init_mode: str, prefs, episodes: int = 2500) -> float:
    env, params = immorl_jax.make("dst")
    w = jnp.asarray(prefs, jnp.float32)
    q0 = jax.vmap(lambda wi: sql.initial_q(env, "scalar", wi, q_init_mode, params))(w)
    keys = jax.random.split(jax.random.key(0), len(prefs))
    q, _ = sql.train_batch(keys, env, params, w, episodes, q_init=q0, devices=1)
    stats = sql.evaluate_batch(jax.random.split(jax.random.key(1), len(prefs)), env, params, q, w, 1, devices=1)
    return float(np.sum(np.asarray(stats.scalar_return)))


def test_optimistic_sql_reaches_the_dst_optimum_at_the_fixed_test_preferences():
    cfg = C.preset("default")
    assert cfg.q_init == "optimistic" and cfg.test_preference_draw == "fixed"
    prefs = protocol.fixed_test_preferences(2, cfg.test_preferences, cfg.test_preference_seed).astype(np.float64)
    best = np.array([np.max(-w[0] * FRONT_STEPS + w[1] * FRONT_VALUES) for w in prefs])
    env, params = immorl_jax.make("dst")
    np.testing.assert_allclose([oracle.optimal_value(env, params, w) for w in prefs], best, rtol=1e-5, atol=1e-4)
    got = _greedy_sum("optimistic", prefs)
    assert got >= 0.99 * best.sum(), (got, best.sum())
    # From zeros, the old default: the nearest treasure at every preference, w . (-1, 1).
    zeros = _greedy_sum("zeros", prefs)
    assert zeros == pytest.approx(float(np.sum(prefs @ np.array([-1.0, 1.0]))), abs=1e-3)
