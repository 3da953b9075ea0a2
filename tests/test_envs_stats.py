"""Statistical tests of the envs' randomness, drawn through the public key API under vmap.

Expected rates come from SPEC section 2: RG attacks with probability 0.1 per step on an enemy
cell; SAR death times are Uniform{20..60}, i.e. 41 equally likely integers with mean 40 and
variance (41^2 - 1) / 12 = 140. Tolerances are binomial / CLT bounds of 5 sigma (a false alarm
about once in 3.5 million runs per check), computed in each test from those numbers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax

N_KEYS = 20_000
U, D, L, R = 0, 1, 2, 3


_JIT = {}


def _fns(env):
    """Jitted (reset, step_from_uniforms, vmap-over-keys step, vmap-over-keys reset), one
    compile per env (envs are hashable; attack_prob / death times live in params)."""
    if env not in _JIT:
        _JIT[env] = (
            jax.jit(env.reset),
            jax.jit(env.step_from_uniforms),
            jax.jit(jax.vmap(env.step, in_axes=(0, None, None, None))),
            jax.jit(jax.vmap(env.reset, in_axes=(0, None))),
        )
    return _JIT[env]


def _walk(env, params, actions):
    """Deterministic approach walk (u = 0.5: no attack even if an enemy were crossed)."""
    reset, step, _, _ = _fns(env)
    obs, state = reset(jax.random.PRNGKey(0), params)
    for a in actions:
        obs, state, _, _, _ = step(jnp.full((1,), 0.5), state, jnp.int32(a), params)
    return obs, state


def _binomial_ok(count, n, p, sigmas=5.0):
    sd = np.sqrt(n * p * (1 - p))
    return abs(count - n * p) <= sigmas * sd, (count, n * p, sd)


@pytest.mark.parametrize(
    "approach,last,enemy",
    [
        # Hand (SPEC map): up, up from home (4,2) reaches (2,2); up enters enemy (1,2).
        ([U, U], U, (1, 2)),
        # Hand: up x4 reaches (0,2) (through (1,2), no attack at u = 0.5) -- the gold; right
        # enters enemy (0,3) while carrying gold.
        ([U, U, U, U], R, (0, 3)),
    ],
)
@pytest.mark.parametrize("attack_prob", [0.1, 0.3])
def test_rg_attack_rate(approach, last, enemy, attack_prob):
    env, params = immorl_jax.make("rg", attack_prob=attack_prob)
    obs, state = _walk(env, params, approach)
    carrying = np.asarray(obs)[2:].tolist()
    keys = jax.random.split(jax.random.PRNGKey(123), N_KEYS)
    obs, _, reward, term, trunc = map(np.asarray, _fns(env)[2](keys, state, jnp.int32(last), params))
    attacked = reward[:, 1] == -1.0
    ok, info = _binomial_ok(attacked.sum(), N_KEYS, attack_prob)
    assert ok, f"attacks {info[0]} vs expected {info[1]:.0f} +- {info[2]:.1f}"
    # Paper semantics: attacked -> home, bag empty; not attacked -> on the enemy cell, bag kept.
    np.testing.assert_array_equal(obs[attacked], np.tile([4, 2, 0, 0], (attacked.sum(), 1)))
    np.testing.assert_array_equal(
        obs[~attacked], np.tile(list(enemy) + carrying, ((~attacked).sum(), 1))
    )
    assert set(np.unique(reward[:, 1]).tolist()) <= {0.0, -1.0}
    assert not term.any() and not trunc.any()


def test_rg_no_attack_off_enemy_cells():
    # SPEC: only steps on an enemy cell can be attacked. Hand: up from home reaches (3,2), no
    # enemy: 20,000 keys, zero attacks.
    env, params = immorl_jax.make("rg")
    _, state = _walk(env, params, [])
    keys = jax.random.split(jax.random.PRNGKey(5), N_KEYS)
    obs, _, reward, _, _ = map(np.asarray, _fns(env)[2](keys, state, jnp.int32(U), params))
    assert (reward[:, 1] == 0).all()
    assert (obs == [3, 2, 0, 0]).all()


def test_rg_same_key_same_outcome_and_keys_vary():
    env, params = immorl_jax.make("rg", attack_prob=0.5)
    _, state = _walk(env, params, [U, U])
    keys = jax.random.split(jax.random.PRNGKey(9), N_KEYS)  # N_KEYS: reuses the compile
    step = _fns(env)[2]
    a = np.asarray(step(keys, state, jnp.int32(U), params)[2])
    b = np.asarray(step(keys, state, jnp.int32(U), params)[2])
    np.testing.assert_array_equal(a, b)  # same keys -> same draws
    # different keys -> different outcomes (p = 0.5)
    ok, info = _binomial_ok((a[:, 1] == -1).sum(), N_KEYS, 0.5)
    assert ok, info


@pytest.fixture(scope="module")
def sar_deaths():
    env, params = immorl_jax.make("sar")
    keys = jax.random.split(jax.random.PRNGKey(2024), N_KEYS)
    _, states = _fns(env)[3](keys, params)
    return keys, np.asarray(states.death)


def test_sar_death_times_range_and_coverage(sar_deaths):
    _, death = sar_deaths
    assert death.shape == (N_KEYS, 4)
    assert death.dtype.kind == "i"
    assert death.min() == 20 and death.max() == 60  # SPEC: Uniform{20..60}, both ends drawn
    # Each of the 41 values is equally likely: per victim a count ~ Binomial(N, 1/41).
    p = 1.0 / 41
    sd = np.sqrt(N_KEYS * p * (1 - p))
    for v in range(4):
        counts = np.bincount(death[:, v] - 20, minlength=41)
        assert counts.shape == (41,)
        assert np.all(np.abs(counts - N_KEYS * p) <= 5 * sd), (v, counts.min(), counts.max())


def test_sar_death_time_moments(sar_deaths):
    _, death = sar_deaths
    n = death.size
    # Mean 40, variance 140 (discrete uniform on 41 values). CLT bounds: se(mean) =
    # sqrt(140 / n); se(variance) ~ sqrt((mu4 - sigma^4) / n) with mu4 = sum((k-40)^4)/41.
    k = np.arange(20, 61)
    mu4 = np.mean((k - 40.0) ** 4)
    assert abs(death.mean() - 40.0) <= 5 * np.sqrt(140.0 / n)
    assert abs(death.var() - 140.0) <= 5 * np.sqrt((mu4 - 140.0**2) / n)
    # The four victims draw independently: pairwise correlations ~ N(0, 1/N).
    corr = np.corrcoef(death.T)
    off = corr[~np.eye(4, dtype=bool)]
    assert np.all(np.abs(off) <= 5 / np.sqrt(N_KEYS)), corr


def test_sar_death_times_vary_with_key_and_repeat_with_same_key(sar_deaths):
    keys, death = sar_deaths
    # 41^4 = 2.8M combinations; 20,000 draws give ~70 expected repeats (birthday bound), so
    # far more than 19,500 distinct tuples unless keys are ignored.
    assert len({tuple(row) for row in death}) > 19_500
    env, params = immorl_jax.make("sar")
    reset = _fns(env)[0]
    for i in (0, 1, 777):
        _, s1 = reset(keys[i], params)
        _, s2 = reset(keys[i], params)
        np.testing.assert_array_equal(s1.death, s2.death)  # same key -> same death times
        np.testing.assert_array_equal(s1.death, death[i])  # vmapped == one at a time
    three = [np.asarray(reset(jax.random.PRNGKey(k), params)[1].death) for k in (1, 2, 3)]
    assert len({tuple(d) for d in three}) > 1


def test_sar_death_range_override():
    # SPEC: death_min/death_max are params; Uniform{5..7} gives exactly the values 5, 6, 7.
    env, params = immorl_jax.make("sar", death_min=5, death_max=7)
    keys = jax.random.split(jax.random.PRNGKey(0), N_KEYS)
    _, states = _fns(env)[3](keys, params)
    death = np.asarray(states.death)
    assert set(np.unique(death).tolist()) == {5, 6, 7}
    counts = np.bincount(death.ravel())[5:]
    ok, info = _binomial_ok(counts[0], death.size, 1 / 3)
    assert ok, info


def test_sar_steps_ignore_the_key():
    # SPEC: the randomness is at reset only; a step with two different keys is identical.
    env, params = immorl_jax.make("sar")
    _, state = _fns(env)[0](jax.random.PRNGKey(0), params)
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    out = _fns(env)[2](keys, state, jnp.int32(D), params)
    out1 = jax.tree_util.tree_map(lambda x: x[0], out)
    out2 = jax.tree_util.tree_map(lambda x: x[1], out)
    for x, y in zip(jax.tree_util.tree_leaves(out1), jax.tree_util.tree_leaves(out2)):
        np.testing.assert_array_equal(x, y)
