"""The speed benchmark's references agree with our JAX envs, and numba with numpy.

``benchmarks/sql_speed.py`` sets our JAX learner beside a sequential numpy implementation of the
same envs (``benchmarks/_reference_numpy.py``) and its numba compilation
(``benchmarks/_reference_numba.py``). These tests make that comparison meaningful:

- the numpy envs make the same transitions as ``immorl_jax``'s on random action sequences fed
  the same uniform draws (RG's attacks, SAR's death times), episode resets included;
- the numba-compiled Q-learning loop gives exactly the numpy one's Q-table and episodes given
  the same injected draws, and the ``prange`` batch driver exactly the serial one's (and the
  CPython loop's, on the same random stream).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax

import _reference_numpy as ref  # from benchmarks/, on pytest's pythonpath (pyproject.toml)

N_STEPS = 6000


def _jax_transitions(env, params, actions, u):
    """Our JAX env stepped through ``actions`` with auto-reset, drawing from ``u`` as the reference.

    Row 0's reset draws start the first episode; step i uses row i + 1's step draws and, when
    that step ends the episode, its reset draws.
    """
    n_step = max(env.n_step_uniforms, 1)
    n_reset = max(env.n_reset_uniforms, 1)
    u = jnp.asarray(u, jnp.float32)

    def body(state, x):
        a, row = x
        u_step = row[ref.U_STEP : ref.U_STEP + n_step]
        obs, nstate, r, terminated, truncated = env.step_from_uniforms(u_step, state, a, params)
        obs_r, state_r = env.reset_from_uniforms(row[ref.U_RESET : ref.U_RESET + n_reset], params)
        done = terminated | truncated
        state = jax.tree_util.tree_map(lambda fresh, cont: jnp.where(done, fresh, cont), state_r, nstate)
        return state, (env.state_index(obs), r, terminated, truncated, env.state_index(obs_r))

    @jax.jit
    def run(actions, u):
        obs0, state0 = env.reset_from_uniforms(u[0, ref.U_RESET : ref.U_RESET + n_reset], params)
        _, out = jax.lax.scan(body, state0, (actions, u[1:]))
        return (env.state_index(obs0),) + out

    return jax.tree_util.tree_map(np.asarray, run(jnp.asarray(actions, jnp.int32), u))


def _numpy_transitions(spec, lay, actions, u):
    st = np.zeros(spec.n_state_vars, dtype=np.int64)
    r = np.zeros(spec.n_objectives)
    s0 = spec.reset(lay, st, u, 0)
    out = {"s": [], "r": [], "term": [], "trunc": [], "s_reset": []}
    for i, a in enumerate(actions, start=1):
        s, terminated, truncated = spec.step(lay, st, int(a), u, i, r)
        out["s"].append(s)
        out["r"].append(r.copy())
        out["term"].append(terminated)
        out["trunc"].append(truncated)
        if terminated or truncated:
            out["s_reset"].append(spec.reset(lay, st, u, i))
        else:
            out["s_reset"].append(-1)
    return s0, {k: np.asarray(v) for k, v in out.items()}


# max_steps short enough that episodes are truncated as well as terminated (a random walk in DST
# soon hits a treasure; in SAR every victim is dead by step 60).
@pytest.mark.parametrize("env_name,max_steps", [("dst", 12), ("rg", 100), ("sar", 45)])
def test_numpy_env_matches_jax_env(env_name, max_steps):
    env, params = immorl_jax.make(env_name, max_steps=max_steps)
    spec = ref.ENVS[env_name]
    lay = spec.layout(max_steps=max_steps)
    assert spec.n_states == env.n_states and spec.n_objectives == env.n_objectives

    rng = np.random.default_rng(1234 + max_steps)
    actions = rng.integers(0, 4, size=N_STEPS)
    # float32 draws, so both sides see exactly the same numbers.
    u = rng.random((N_STEPS + 1, spec.n_uniforms), dtype=np.float32).astype(np.float64)

    s0_j, s_j, r_j, term_j, trunc_j, s_reset_j = _jax_transitions(env, params, actions, u)
    s0_n, out = _numpy_transitions(spec, lay, actions, u)

    assert s0_n == s0_j
    np.testing.assert_array_equal(out["s"], s_j)
    np.testing.assert_array_equal(out["r"].astype(np.float32), r_j)
    np.testing.assert_array_equal(out["term"], term_j)
    np.testing.assert_array_equal(out["trunc"], trunc_j)
    done = term_j | trunc_j
    np.testing.assert_array_equal(out["s_reset"][done], s_reset_j[done])

    # The sequences must exercise what could differ, or the equality says little.
    assert term_j.sum() >= 5 and trunc_j.sum() >= 5
    if env_name == "dst":
        assert len(np.unique(r_j[term_j, 1])) >= 3  # several different treasures
    elif env_name == "rg":
        assert (r_j[:, 1] < 0).sum() >= 5  # attacks
        assert (r_j[:, 0] > 0).sum() >= 5  # deliveries
    else:
        assert (r_j[:, 0] > 0).sum() >= 5  # rescues
        assert (r_j[:, 1] < 0).sum() >= 5  # fire


def _numba():
    pytest.importorskip("numba")
    import _reference_numba

    return _reference_numba


@pytest.mark.parametrize("env_name", ["rg", "sar"])  # DST: test_numba_drivers_equal_cpython
def test_numba_loop_equals_numpy_loop(env_name):
    refnb = _numba()
    spec = ref.ENVS[env_name]
    compiled = refnb.compiled(env_name)
    lay = spec.layout()
    w = np.linspace(1.0, 2.0, spec.n_objectives)
    w /= w.sum()
    rng = np.random.default_rng(7)
    n_train, n_eval = 40, 10
    u_train = rng.random((n_train * 100 + 1, spec.n_uniforms))
    u_eval = rng.random((n_eval * 100 + 1, spec.n_uniforms))
    hp = ref.Hyper(alpha=0.1, epsilon=0.1, gamma=0.99)
    results = []
    for run_agent in (ref.agent_loop(env_name), compiled.run_agent):
        q = np.zeros((spec.n_states, 4))
        lengths = np.zeros(n_train + n_eval, dtype=np.int64)
        returns = np.zeros(n_train + n_eval)
        run_agent(lay, q, w, n_train, True, hp, 0, u_train, lengths[:n_train], returns[:n_train])
        run_agent(lay, q, w, n_eval, False, hp, 0, u_eval, lengths[n_train:], returns[n_train:])
        results.append((q, lengths, returns))
    (q_np, len_np, ret_np), (q_nb, len_nb, ret_nb) = results
    assert np.count_nonzero(q_np) > 10  # it learned something
    np.testing.assert_array_equal(q_nb, q_np)
    np.testing.assert_array_equal(len_nb, len_np)
    np.testing.assert_array_equal(ret_nb, ret_np)


def test_numba_drivers_equal_cpython():
    """Serial numba == prange numba == the same loop under CPython, on their real random streams.

    numba's ``np.random`` is the Mersenne Twister of numpy's legacy ``np.random``, seeded the
    same way, so the CPython loop built with the numba stream functions draws the same numbers.
    """
    refnb = _numba()
    env_name = "dst"
    spec = ref.ENVS[env_name]
    compiled = refnb.compiled(env_name)
    n, n_train, n_eval = 7, 40, 10
    a = np.linspace(0.0, 1.0, n)
    w = np.stack([a, 1.0 - a], axis=1)
    seeds = np.arange(2 * n).reshape(n, 2)
    len_s, ret_s = compiled.run("serial", w, n_train, n_eval, seeds)
    len_p, ret_p = compiled.run("parallel", w, n_train, n_eval, seeds)
    np.testing.assert_array_equal(len_p, len_s)
    np.testing.assert_array_equal(ret_p, ret_s)
    assert len(np.unique(len_s.sum(axis=1))) > 1  # the agents differ, so a mix-up would show

    loop = ref.agent_loop(env_name, refnb.numba_stream, refnb.numba_draw)
    one_agent = ref.make_one_agent(loop, spec.n_states)
    lay = spec.layout()
    len_c, ret_c = ref.run_batch(one_agent, lay, spec.n_uniforms, w, n_train, n_eval, seeds, ref.Hyper())
    np.testing.assert_array_equal(len_c, len_s)
    np.testing.assert_array_equal(ret_c, ret_s)
