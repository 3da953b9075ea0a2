"""reset / step / the layout functions compile once per env, whatever the params' values."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax.envs import layouts


@pytest.mark.parametrize("name", ["dst", "rg", "sar"])
def test_reset_and_step_trace_once_across_keys_actions_and_layouts(name):
    env, params = immorl_jax.make(name)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def reset(key, p):
        return env.reset(key, p)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(key, state, action, p):
        return env.step(key, state, action, p)

    relocate = jax.jit(lambda k, p_: layouts.relocate(env, k, p_))
    p = params
    for i in range(4):
        obs, state = reset(jax.random.key(i), p)
        for a in range(4):
            obs, state, reward, terminated, truncated = step(jax.random.key(10 * i + a), state, jnp.int32(a), p)
            assert reward.shape == (env.n_objectives,) and reward.dtype == jnp.float32
        p = relocate(jax.random.key(100 + i), p)  # new object positions: no retrace
    chex.clear_trace_counter()


@pytest.mark.parametrize("name", ["dst", "rg", "sar"])
def test_step_with_precomputed_tables_equals_plain_step(name):
    env, params = immorl_jax.make(name)
    tables = env.tables(params)
    step_plain = jax.jit(lambda u, s, a: env.step_from_uniforms(u, s, a, params))
    step_fast = jax.jit(lambda u, s, a: env.step_from_uniforms(u, s, a, params, tables))
    rng = np.random.default_rng(0)
    obs, state = env.reset(jax.random.key(0), params)
    plain, fast = state, state
    for t in range(60):
        a = jnp.int32(rng.integers(4))
        u = jnp.asarray(rng.random(max(env.n_step_uniforms, 1)), jnp.float32)
        out_p = step_plain(u, plain, a)
        out_f = step_fast(u, fast, a)
        for x, y in zip(jax.tree_util.tree_leaves(out_p), jax.tree_util.tree_leaves(out_f)):
            assert bool(jnp.all(x == y))
        plain, fast = out_p[1], out_f[1]


def test_random_layout_and_relocate_trace_once():
    env, params = immorl_jax.make("sar", layout="random")

    @jax.jit
    @chex.assert_max_traces(n=1)
    def draw(key, p):
        return layouts.relocate(env, key, layouts.initial_layout(env, key, p))

    for i in range(3):
        draw(jax.random.key(i), params)
    chex.clear_trace_counter()
