"""Scalarized Q-learning (paper Algorithm 1): optimality on DST, determinism, compile-once."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax.learners import loop, sql


def dst_value_iteration(env, params, w, gamma=0.99, sweeps=400):
    """Exact optimal Q of DST under ``w`` by value iteration over our env's tabular model.

    DST is deterministic, so the model read off the env (the cell each action leads to, the
    object on each cell) makes this DP exact; it shares no code with the learner.
    """
    tables = env.tables(params)
    nxt = np.asarray(tables.next_cell).reshape(env.n_cells, 4)
    slot = np.asarray(tables.slot)
    values = np.asarray(params.values)
    ends = slot[nxt] < len(values)
    treasure = np.where(ends, values[np.minimum(slot[nxt], len(values) - 1)], 0.0)
    reward = w[0] * -1.0 + w[1] * treasure
    v = np.zeros(env.n_cells)
    for _ in range(sweeps):
        q = reward + gamma * np.where(ends, 0.0, v[nxt])
        v = q.max(axis=1)
    # The greedy policy's undiscounted vector return from the start.
    cell, ret = 0, np.zeros(2)
    for _ in range(env.max_steps):
        a = int(q[cell].argmax())
        ret += [-1.0, treasure[cell, a]]
        if ends[cell, a]:
            break
        cell = nxt[cell, a]
    return ret


# Preferences chosen in the middle of each optimal treasure's weight interval (found with the
# DP above), so S-QL's approximate Q separates the best action clearly.
CASES = [("concave", w0) for w0 in (0.1, 0.5, 0.95)] + [
    ("convex", w0) for w0 in (0.1, 0.3125, 0.375, 0.4375, 0.5125, 0.575, 0.7, 0.9)
]


@pytest.mark.parametrize("values,w0", CASES)
def test_sql_greedy_policy_matches_dynamic_programming(values, w0):
    env, params = immorl_jax.make("dst", values=values)
    w = np.array([w0, 1.0 - w0])
    expected = dst_value_iteration(env, params, w)
    # An optimistic initial Q (above any return) makes epsilon-greedy explore every branch;
    # from zeros, the first treasure found is as good as the untried actions and wins.
    q_init = jnp.full((env.n_states, 4), float(params.values.max()) + 10.0)
    keys = jax.random.split(jax.random.key(7), 3)
    q, _ = sql.train_batch(keys, env, params, jnp.asarray(w, jnp.float32), 3000, q_init=q_init)
    got = sql.evaluate_batch(keys, env, params, q, jnp.asarray(w, jnp.float32), 2)
    for seed in range(3):
        np.testing.assert_allclose(np.asarray(got.vector_return[seed]), [expected, expected])


def test_vector_q_matches_dynamic_programming_on_convex_dst():
    env, params = immorl_jax.make("dst", values="convex")
    w = np.array([0.5125, 0.4875])
    expected = dst_value_iteration(env, params, w)
    q_init = jnp.zeros((env.n_states, 4, 2)).at[..., 1].set(40.0)
    keys = jax.random.split(jax.random.key(1), 2)
    q, _ = sql.train_batch(keys, env, params, jnp.asarray(w, jnp.float32), 3000, q_init=q_init)
    assert q.shape == (2, env.n_states, 4, 2)
    got = sql.evaluate_batch(keys, env, params, q, jnp.asarray(w, jnp.float32), 1)
    np.testing.assert_allclose(np.asarray(got.vector_return[:, 0]), [expected, expected])


def test_episode_records_are_consistent():
    env, params = immorl_jax.make("rg")
    w = jnp.array([0.7, 0.3])
    q, stats = sql.train(jax.random.key(0), env, params, w, 300)
    assert stats.vector_return.shape == (300, 2) and stats.length.shape == (300,)
    # Every episode ran at least one step and at most max_steps (truncation).
    assert int(stats.length.min()) >= 1 and int(stats.length.max()) <= env.max_steps
    np.testing.assert_allclose(stats.scalar_return, stats.vector_return @ np.asarray(w), rtol=1e-6)
    # RG (paper semantics): resources per episode are 0, 1 or 2 (hand rule of the env).
    assert set(np.unique(np.asarray(stats.vector_return[:, 0]))) <= {0.0, 1.0, 2.0}
    assert np.all(np.asarray(stats.vector_return[:, 1]) <= 0)


def test_same_seed_same_result_and_seeds_differ():
    env, params = immorl_jax.make("sar")
    w = jnp.array([0.5, 0.3, 0.2])
    keys = jax.random.split(jax.random.key(3), 4)
    q1, s1 = sql.train_batch(keys, env, params, w, 40)
    q2, s2 = sql.train_batch(keys, env, params, w, 40)
    assert bool(jnp.all(q1 == q2)) and bool(jnp.all(s1.vector_return == s2.vector_return))
    # Different seeds must give different runs (a vmapped-RNG bug would make them equal).
    for i in range(1, 4):
        assert not bool(jnp.all(s1.vector_return[0] == s1.vector_return[i]))


def test_batch_equals_single_agent_runs_and_devices_do_not_matter():
    env, params = immorl_jax.make("dst")
    w = jnp.array([[0.2, 0.8], [0.6, 0.4], [0.9, 0.1]])
    keys = jax.random.split(jax.random.key(5), 3)
    qb, sb = sql.train_batch(keys, env, params, w, 200)
    q1, s1 = sql.train_batch(keys, env, params, w, 200, devices=1)
    assert bool(jnp.all(qb == q1)) and bool(jnp.all(sb.length == s1.length))
    for i in range(3):
        qi, si = sql.train(keys[i], env, params, w[i], 200)
        assert bool(jnp.all(qi == qb[i])) and bool(jnp.all(si.vector_return == sb.vector_return[i]))


def test_vmap_over_layouts_and_hyperparameters():
    env, params = immorl_jax.make("rg", layout="random")
    keys = jax.random.split(jax.random.key(0), 4)
    layouts = jax.vmap(lambda k: immorl_jax.envs.initial_layout(env, k, params))(keys)
    hp = sql.SQLHyperparams(alpha=jnp.array([0.05, 0.1, 0.2, 0.3]), epsilon=0.2, gamma=0.95)
    q, stats = sql.train_batch(keys, env, layouts, jnp.array([0.5, 0.5]), 50, hp=hp)
    assert q.shape == (4, env.n_states, 4)
    for i in range(4):
        hp_i = sql.SQLHyperparams(alpha=hp.alpha[i], epsilon=0.2, gamma=0.95)
        layout_i = jax.tree_util.tree_map(lambda x: x[i], layouts)
        qi, _ = sql.train(keys[i], env, layout_i, jnp.array([0.5, 0.5]), 50, hp=hp_i)
        np.testing.assert_allclose(np.asarray(qi), np.asarray(q[i]), rtol=1e-6, atol=1e-6)


def test_train_compiles_once_across_seeds_preferences_and_hyperparameters():
    env, params = immorl_jax.make("dst")

    @jax.jit
    @chex.assert_max_traces(n=1)
    def run(key, w, alpha, epsilon, gamma, q0):
        hp = sql.SQLHyperparams(alpha=alpha, epsilon=epsilon, gamma=gamma)
        return sql.train(key, env, params, w, 20, hp=hp, q_init=q0)

    q0 = sql.zero_q(env)
    for i, (w0, alpha) in enumerate([(0.1, 0.1), (0.5, 0.3), (0.9, 0.05)]):
        run(jax.random.key(i), jnp.array([w0, 1 - w0]), alpha, 0.1 * i, 0.9, q0)
    chex.clear_trace_counter()


def test_batched_program_compiles_once_per_configuration():
    env, params = immorl_jax.make("rg")
    sql._batched.cache_clear()
    for seed in range(3):
        keys = jax.random.split(jax.random.key(seed), 6)
        sql.train_batch(keys, env, params, jnp.array([0.3 + 0.1 * seed, 0.7 - 0.1 * seed]), 30,
                        hp=sql.SQLHyperparams(alpha=0.1 * (seed + 1)))
    # Greedy evaluation is the same program with alpha = epsilon = 0: no second compilation.
    q = jnp.zeros((6, env.n_states, 4))
    sql.evaluate_batch(keys, env, params, q, jnp.array([0.5, 0.5]), 30)
    fn = sql._batched(env, 30, len(jax.local_devices()), None, False)  # False: no step cap, no schedule
    assert fn.compilations == 1
    # A single agent: train and evaluate share one compiled program too.
    sql._rollout_compiled.clear_cache()
    q1, _ = sql.train(jax.random.key(0), env, params, jnp.array([0.5, 0.5]), 30)
    sql.evaluate(jax.random.key(1), env, params, q1, jnp.array([0.2, 0.8]), 30)
    sql.train(jax.random.key(2), env, params, jnp.array([0.1, 0.9]), 30, hp=sql.SQLHyperparams(0.3, 0.2, 0.9))
    assert sql._rollout_compiled._cache_size() == 1


@pytest.mark.parametrize(
    "w,match",
    [
        ([0.5, 0.3, 0.2], "2 entries"),
        ([-0.5, 1.5], ">= 0"),
        ([0.5, 0.6], "sum to 1"),
        ([float("nan"), 1.0], "finite"),
    ],
)
def test_bad_preference_is_refused_naming_the_field(w, match):
    env, params = immorl_jax.make("dst")
    with pytest.raises(ValueError, match=match) as err:
        sql.train(jax.random.key(0), env, params, jnp.array(w), 10)
    assert "w" in str(err.value)
    keys = jax.random.split(jax.random.key(0), 2)
    with pytest.raises(ValueError, match=match):
        sql.train_batch(keys, env, params, jnp.array([w, w]), 10)


@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_non_positive_episode_count_is_refused(n):
    env, params = immorl_jax.make("dst")
    with pytest.raises(ValueError, match="n_episodes"):
        sql.train(jax.random.key(0), env, params, jnp.array([0.5, 0.5]), n)


def test_bad_hyperparameters_and_tables_are_refused():
    env, params = immorl_jax.make("dst")
    w = jnp.array([0.5, 0.5])
    with pytest.raises(ValueError, match="epsilon"):
        sql.train(jax.random.key(0), env, params, w, 5, hp=sql.SQLHyperparams(epsilon=1.5))
    with pytest.raises(ValueError, match="q_init"):
        sql.train(jax.random.key(0), env, params, w, 5, q_init=jnp.zeros((3, 4)))
    with pytest.raises(ValueError, match="q_kind"):
        sql.train(jax.random.key(0), env, params, w, 5, q_kind="vectr")
    with pytest.raises(ValueError, match="keys"):
        sql.train_batch(jax.random.key(0), env, params, w, 5)
    keys = jax.random.split(jax.random.key(0), 2)
    with pytest.raises(ValueError, match="q_init"):
        sql.train_batch(keys, env, params, w, 5, q_init=jnp.zeros((3, env.n_states, 4)))
    with pytest.raises(ValueError, match="alpha"):
        sql.train_batch(keys, env, params, w, 5, hp=sql.SQLHyperparams(alpha=jnp.array([0.1, 0.2, 0.3])))


@pytest.mark.parametrize(
    "values,tied",
    [([1.0, 3.0, 3.0, 0.0], [1, 2]), ([2.0, 2.0, 0.0, 2.0], [0, 1, 3]), ([0.0] * 4, [0, 1, 2, 3]),
     ([5.0, 1.0, 2.0, 3.0], [0])],
)
def test_greedy_ties_are_broken_uniformly_and_only_among_the_best(values, tied):
    # Hand rule: the greedy action is uniform over the maximal entries, never another one.
    u = jnp.linspace(0.0, 1.0, 1200, endpoint=False)
    picks = np.asarray(jax.vmap(lambda x: sql.greedy_action(jnp.array(values), x))(u))
    counts = np.bincount(picks, minlength=4)
    assert set(np.flatnonzero(counts)) == set(tied)
    np.testing.assert_array_equal(counts[tied], 1200 // len(tied))


def test_make_rollout_under_vmap_equals_the_per_agent_loop():
    # make_rollout's custom_vmap rule swaps in the batch-level loop; the results must be those
    # of vmapping the per-agent loop, and of separate train calls.
    from immorl_jax import host

    env, params = immorl_jax.make("dst")
    rollout = sql.make_rollout(env, 20)
    hp = sql.as_float32(sql.SQLHyperparams())
    keys = jax.random.split(jax.random.key(3), 5)
    w = jnp.array([[0.3, 0.7], [0.5, 0.5], [0.9, 0.1], [0.2, 0.8], [0.6, 0.4]])
    q0 = sql.zero_q(env)
    with host.rng_mode():
        got = jax.jit(jax.vmap(rollout, in_axes=(0, None, 0, None, None)))(keys, params, w, q0, hp)
        want = jax.jit(jax.vmap(lambda k, w_: loop.rollout_one(k, env, params, w_, q0, hp, 20)))(keys, w)
    for g, x in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        assert bool(jnp.all(g == x))
    for i in range(5):
        q, stats = sql.train(keys[i], env, params, w[i], 20)
        assert bool(jnp.all(stats.scalar_return == got[1].scalar_return[i]))


def test_initial_q_zeros_and_optimistic_by_hand():
    env, params = immorl_jax.make("dst")  # objective bounds: time [-100, -1], treasure [0, 124]
    w = jnp.array([0.5, 0.5])
    assert float(jnp.abs(sql.initial_q(env, "scalar", w)).max()) == 0.0
    opt = sql.initial_q(env, "scalar", w, "optimistic", params)
    assert opt.shape == (env.n_states, 4)
    np.testing.assert_allclose(opt, 0.5 * -1 + 0.5 * 124)  # w . hi
    vec = sql.initial_q(env, "vector", w, "optimistic", params)
    assert vec.shape == (env.n_states, 4, 2)
    np.testing.assert_allclose(vec[3, 2], [-1.0, 124.0])  # hi per objective


def _same(a, b, what):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=what)


@pytest.mark.parametrize("q_kind", ["scalar", "vector"])
def test_lanes_give_every_agent_its_own_numbers(q_kind):
    # 13 agents through 4 lanes (a lane takes the next waiting agent when its own finishes), each
    # with its own layout, preference and learning rate, against one lane per agent and against
    # each agent trained alone: bit for bit. Expected values: the same agents run without lanes.
    env, params = immorl_jax.make("rg", layout="random")
    n = 13
    keys = jax.random.split(jax.random.key(7), n)
    layouts = jax.vmap(lambda k: immorl_jax.envs.initial_layout(env, k, params))(keys)
    w = jax.random.dirichlet(jax.random.key(8), jnp.ones(2), (n,)).astype(jnp.float32)
    hp = sql.SQLHyperparams(alpha=jnp.linspace(0.05, 0.4, n), epsilon=0.1, gamma=0.95)
    q4, s4 = sql.train_batch(keys, env, layouts, w, 40, hp=hp, q_kind=q_kind, lanes=4, devices=1)
    qn, sn = sql.train_batch(keys, env, layouts, w, 40, hp=hp, q_kind=q_kind, devices=1)
    _same((q4, s4), (qn, sn), "4 lanes against one lane per agent")
    for i in (0, 5, 12):
        layout_i = jax.tree_util.tree_map(lambda x: x[i], layouts)
        qi, si = sql.train(keys[i], env, layout_i, w[i], 40, hp=sql.SQLHyperparams(hp.alpha[i], 0.1, 0.95), q_kind=q_kind)
        _same((qi, si), jax.tree_util.tree_map(lambda x: x[i], (q4, s4)), f"agent {i} alone")
    e3 = sql.evaluate_batch(keys, env, layouts, q4, w, 9, lanes=3, devices=1)
    en = sql.evaluate_batch(keys, env, layouts, q4, w, 9, devices=1)
    _same(e3, en, "greedy evaluation, 3 lanes")
    if len(jax.local_devices()) >= 2:  # 7 + 6 rows (one padded) over 2 devices, 2 lanes each
        q2, s2 = sql.train_batch(keys, env, layouts, w, 40, hp=hp, q_kind=q_kind, lanes=2, devices=2)
        _same((q2, s2), (qn, sn), "2 lanes on each of 2 devices")


def test_lane_report_counts_the_schedule_by_hand():
    # An agent starts at a block boundary and needs ceil(T / BLOCK) blocks for its T steps. With
    # one lane per agent the batch runs as long as its slowest agent; with one lane, the agents
    # one after another. The lane-steps follow by hand from each agent's recorded episode lengths.
    env, params = immorl_jax.make("dst")
    n = 6
    keys = jax.random.split(jax.random.key(3), n)
    w = jnp.array([[0.9, 0.1], [0.1, 0.9], [0.5, 0.5], [0.3, 0.7], [0.7, 0.3], [0.2, 0.8]])
    _, stats, wide = sql.train_batch(keys, env, params, w, 30, devices=1, report=True)
    _, _, narrow = sql.train_batch(keys, env, params, w, 30, devices=1, lanes=1, report=True)
    steps = np.asarray(stats.length, np.int64).sum(axis=1)
    blocks = -(-steps // sql.BLOCK)
    assert wide.steps == narrow.steps == steps.sum()
    assert wide.lane_steps == n * blocks.max() * sql.BLOCK
    assert narrow.lane_steps == blocks.sum() * sql.BLOCK
    assert wide.utilisation == pytest.approx(steps.sum() / (n * blocks.max() * sql.BLOCK))
    assert 0 < wide.utilisation < narrow.utilisation <= 1


@pytest.mark.parametrize("lanes", [0, -1, 2.5, True])
def test_a_bad_lane_count_is_refused_naming_the_field(lanes):
    env, params = immorl_jax.make("dst")
    keys = jax.random.split(jax.random.key(0), 2)
    with pytest.raises(ValueError, match="lanes"):
        sql.train_batch(keys, env, params, jnp.array([0.5, 0.5]), 5, lanes=lanes)
