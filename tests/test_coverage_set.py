"""The exact coverage set of a layout and the uniform random policy's exact value (SPEC 7:
``oracle.coverage_set``, ``oracle.random_value``).

Expected values come from hand calculation (DST's front: treasure 1 one step away, treasure
124 nineteen steps away; SPEC 2), from the oracle itself where a property ties the two (the
scalarized optimum of the coverage set is ``optimal_value``), and from Monte Carlo runs of the
real envs (the random policy's value).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax import oracle

# DST's objectives are [time, treasure]: the nearest treasure (1) is 1 step away, the farthest
# (124) 19 steps. Linear weights reach only the two ends of the concave front (SPEC 2).
DST_ENDS = np.array([[-19.0, 124.0], [-1.0, 1.0]])


def test_dst_coverage_set_is_the_two_ends_of_its_front_by_hand():
    env, params = immorl_jax.make("dst")
    np.testing.assert_allclose(oracle.coverage_set(env, params), DST_ENDS, atol=1e-9)
    # any grid that holds weights on both sides of the switch gives the same two points ...
    w = np.random.default_rng(0).dirichlet([1.0, 1.0], size=25)
    grid = np.concatenate([[[1.0, 0.0], [0.0, 1.0]], w])
    np.testing.assert_allclose(oracle.coverage_set(env, params, grid), DST_ENDS, atol=1e-9)
    # ... and at w = (0, 1) the tie between every path to 124 resolves to the shortest one
    np.testing.assert_allclose(oracle.coverage_set(env, params, [[0.0, 1.0]]), DST_ENDS[:1], atol=1e-9)
    np.testing.assert_allclose(oracle.coverage_set(env, params, [[1.0, 0.0]]), DST_ENDS[1:], atol=1e-9)


def test_weight_grid_sizes():
    assert oracle.weight_grid(2).shape == (11, 2) and oracle.weight_grid(3).shape == (66, 3)
    np.testing.assert_allclose(oracle.weight_grid(3).sum(axis=1), 1.0)
    assert len({tuple(w) for w in oracle.weight_grid(3)}) == 66


@pytest.mark.parametrize("name", ["dst", "rg", "sar"])
def test_every_point_is_undominated_and_reaches_the_oracle_at_its_weights(name):
    env, params = immorl_jax.make(name)
    grid = oracle.weight_grid(env.n_objectives)
    cs = oracle.coverage_set(env, params, grid)
    for i, p in enumerate(cs):
        for j, q in enumerate(cs):
            assert i == j or not (np.all(q >= p) and np.any(q > p)), (name, p, q)
    # the scalarized optimum of the set at every weight of the grid is the oracle's
    best = np.array([oracle.optimal_value(env, params, w) for w in grid])
    np.testing.assert_allclose((grid @ cs.T).max(axis=1), best, rtol=0, atol=1e-9 * (1 + np.abs(best).max()))


def test_rg_canonical_has_one_point_and_sar_canonical_a_trade_off():
    # RG's canonical map has a safe route to both resources: one policy is optimal everywhere
    rg, rg_p = immorl_jax.make("rg")
    np.testing.assert_allclose(oracle.coverage_set(rg, rg_p), [[2.0, 0.0]], atol=1e-9)
    sar, sar_p = immorl_jax.make("sar")
    assert len(oracle.coverage_set(sar, sar_p)) >= 2


_MC = {}


def random_walk(env, params, w, n_episodes, key):
    """Mean and standard error of ``n_episodes`` real episodes of uniform random moves."""
    if env not in _MC:
        def run(key, params, w):
            def episode(k):
                k_reset, k_moves, k_steps = jax.random.split(k, 3)
                _, state = env.reset(k_reset, params)
                moves = jax.random.randint(k_moves, (env.max_steps,), 0, 4)

                def step(carry, xs):
                    state, ret = carry
                    a, k_t = xs
                    _, new, r, _, _ = env.step(k_t, state, a, params)
                    return (new, ret + jnp.dot(r, w)), None

                (_, ret), _ = jax.lax.scan(step, (state, jnp.float32(0)),
                                           (moves, jax.random.split(k_steps, env.max_steps)))
                return ret

            return jax.vmap(episode)(jax.random.split(key, n_episodes))

        _MC[env] = jax.jit(run, static_argnums=())
    ret = np.asarray(_MC[env](key, params, jnp.asarray(w, jnp.float32)), np.float64)
    return ret.mean(), ret.std(ddof=1) / np.sqrt(n_episodes)


@pytest.mark.parametrize("name, w", [("dst", [0.5, 0.5]), ("dst", [0.1, 0.9]), ("rg", [0.5, 0.5]),
                                     ("sar", [0.4, 0.3, 0.3])])
def test_random_value_matches_monte_carlo_of_the_real_env(name, w):
    env, params = immorl_jax.make(name)
    exact = oracle.random_value(env, params, np.asarray(w))
    mean, se = random_walk(env, params, w, 20_000, jax.random.key(7))
    assert abs(mean - exact) <= 4 * se + 1e-4, (name, w, mean, se, exact)
    # a random walk is no better than the optimum, and (here) strictly worse
    assert exact < oracle.optimal_value(env, params, np.asarray(w))


def test_random_values_batch_equals_one_by_one():
    env, params = immorl_jax.make("dst")
    ws = np.array([[0.2, 0.8], [0.7, 0.3], [0.5, 0.5]])
    stacked = jax.tree_util.tree_map(lambda x: jnp.stack([x] * 3), params)
    np.testing.assert_allclose(oracle.random_values(env, stacked, ws),
                               [oracle.random_value(env, params, w) for w in ws], rtol=1e-12)


@pytest.mark.parametrize("weights, words", [
    ([[0.5, 0.6]], ["weights", "sum to 1"]),  # not on the simplex
    ([[0.2, 0.3, 0.5]], ["weights", "2 objectives"]),  # three entries for a 2-objective env
    ([0.5, 0.5], ["weights", "(n, 2)"]),  # one weight, not a grid of them
    ([[np.nan, 1.0]], ["weights", "finite"]),
])
def test_bad_weights_are_a_value_error_naming_the_argument(weights, words):
    env, params = immorl_jax.make("dst")
    with pytest.raises(ValueError) as info:
        oracle.coverage_set(env, params, weights)
    for word in words:
        assert word in str(info.value), str(info.value)
