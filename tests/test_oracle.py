"""The oracle (``immorl_jax.oracle``, SPEC section 7): finite-horizon DP values checked against
hand calculations, the paper's DST front, and Monte Carlo runs of the real envs.

Where the expected numbers come from:

- DST: the undiscounted front of SPEC section 2 (steps 1, 3, ..., 19; values 1, 2, ..., 124),
  in closed form with numpy below; none from the oracle's code.
- RG canonical: by hand, a path that avoids both enemies collects gold and gem and goes home,
  (4,2) up (3,2) (2,2) left (2,1) up (1,1) (0,1) right (0,2) gold, back left (0,1) down (1,1)
  (2,1) right (2,2) (2,3) (2,4) up (1,4) gem, down (2,4) (3,4) (4,4) left (4,3) (4,2) home: 18
  steps, no attack possible, so ``resources = 2, enemy = 0``, and no policy does better on
  either objective (at most 2 resources, never a positive enemy reward). The oracle is
  therefore exactly ``2 * w_resources`` for every ``w``, under either attack semantics.
- Stochastic cases (RG with enemies in the way, SAR): the DP's own optimal time-indexed policy
  followed in the real env (``env.reset`` / ``env.step``, vmapped over episodes) must return the
  DP's value on average, within 3 standard errors (a false alarm about once in 370 checks).
- Greedy S-QL policies never beat the oracle beyond 3 standard errors.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax import oracle
from immorl_jax.envs import sar as sar_module
from immorl_jax.learners import sql

# SPEC section 2: the concave DST front, (steps, value) of each treasure.
FRONT_STEPS = np.array([1, 3, 5, 7, 8, 9, 13, 14, 17, 19], dtype=np.float64)
FRONT_VALUES = np.array([1, 2, 3, 5, 8, 16, 24, 50, 74, 124], dtype=np.float64)


def dst_closed_form(w, max_steps=100):
    """max over the front (and over never reaching a treasure) of w . (-steps, value)."""
    w = np.asarray(w, np.float64)
    best = np.max(-w[0] * FRONT_STEPS + w[1] * FRONT_VALUES)
    return max(best, -w[0] * max_steps)


def stack(layouts):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *layouts)


_LAYOUTS = {}


def random_layouts(env, params, key, n):
    """n random layouts (``envs.random_layout``), stacked; one compile per env (an eager call
    takes about a second each)."""
    if env not in _LAYOUTS:
        draw = lambda k, p: immorl_jax.envs.random_layout(env, k, p)  # noqa: E731
        _LAYOUTS[env] = jax.jit(jax.vmap(draw, in_axes=(0, None)))
    return _LAYOUTS[env](jax.random.split(key, n), params)


def row(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


# ------------------------------------------------------------------ following a DP policy
_FOLLOW = {}


def _sar_index(params, s, new, obs):
    """SAR's DP state after a step (the encoding of ``SearchAndRescue.dp_model``): the cell and,
    per victim, whether it is done (rescued, or its cell entered when it was dead)."""
    del obs
    bits = 2 ** jnp.arange(sar_module.N_VICTIMS)
    entered = jnp.all(params.obj_pos[: sar_module.N_VICTIMS] == new.pos, axis=-1)
    done = ((s // bits) % 2 == 1) | new.rescued | entered
    cell = new.pos[0] * 9 + new.pos[1]
    return cell * 2**sar_module.N_VICTIMS + jnp.sum(jnp.where(done, bits, 0))


def follow(env, key, params, action, w, n_episodes):
    """Mean and standard error of the scalarized return of ``n_episodes`` real episodes that
    take ``action[t, s]`` after ``t`` steps in DP state ``s``."""
    if (env, n_episodes) not in _FOLLOW:
        if env.name == "sar":
            index, start = _sar_index, lambda p, obs: (obs[0] * 9 + obs[1]) * 2**sar_module.N_VICTIMS
        else:  # DST and RG: the DP state is the tabular state
            index = lambda p, s, new, obs: env.state_index(obs)  # noqa: E731
            start = lambda p, obs: env.state_index(obs)  # noqa: E731

        def run(key, params, action, w):
            def episode(k):
                k_reset, k_steps = jax.random.split(k)
                obs, state = env.reset(k_reset, params)

                def step(carry, xs):
                    state, s, ret = carry
                    t, k_t = xs
                    obs, new, r, _, _ = env.step(k_t, state, action[t, s], params)
                    return (new, index(params, s, new, obs), ret + jnp.dot(r, w)), None

                xs = (jnp.arange(env.max_steps), jax.random.split(k_steps, env.max_steps))
                (_, _, ret), _ = jax.lax.scan(step, (state, start(params, obs), jnp.float32(0)), xs)
                return ret

            return jax.vmap(episode)(jax.random.split(key, n_episodes))

        _FOLLOW[(env, n_episodes)] = jax.jit(run)
    ret = np.asarray(
        _FOLLOW[(env, n_episodes)](key, params, jnp.asarray(action), jnp.asarray(w, jnp.float32)), np.float64
    )
    return ret.mean(), ret.std(ddof=1) / np.sqrt(n_episodes)


def check_policy_by_simulation(env, params, w, key, n_episodes):
    policy = oracle.optimal_policy(env, params, w)
    value = oracle.optimal_value(env, params, w)
    # DP states: the tabular states for RG; SAR's cell x done-mask, also 81 x 16.
    assert policy.q.shape == (env.max_steps, env.n_states, 4)
    assert policy.value[0, policy.start] == pytest.approx(value, abs=1e-9)
    mean, se = follow(env, key, params, policy.action, w, n_episodes)
    assert abs(mean - value) <= 3 * se + 1e-4, (env.name, w, mean, se, value)
    return value, mean, se


# ------------------------------------------------------------------ 1. DST
def test_dst_matches_the_front():
    env, params = immorl_jax.make("dst")
    grid = [np.array([w0, 1.0 - w0]) for w0 in np.linspace(0.0, 1.0, 11)]
    rng = np.random.default_rng(7)
    randoms = [np.array([u, 1.0 - u]) for u in rng.uniform(size=10)]
    for w in grid + randoms:
        assert oracle.optimal_value(env, params, w) == pytest.approx(dst_closed_form(w), abs=1e-9), w
    # Hand: w = (1, 0) counts only time, the nearest treasure is one step away.
    assert oracle.optimal_value(env, params, np.array([1.0, 0.0])) == pytest.approx(-1.0, abs=1e-9)


def test_dst_cap_counts_the_last_step():
    """With max_steps = 9 the treasure 9 steps away still counts (the step that reaches the
    cap is paid, then truncated), the one 13 steps away does not; never reaching a treasure
    costs 9 steps."""
    env, params = immorl_jax.make("dst", max_steps=9)
    reach = FRONT_STEPS <= 9
    for w0 in (0.0, 0.2, 0.5, 1.0):
        w = np.array([w0, 1 - w0])
        expected = max(np.max(-w0 * FRONT_STEPS[reach] + w[1] * FRONT_VALUES[reach]), -9 * w0)
        assert oracle.optimal_value(env, params, w) == pytest.approx(expected, abs=1e-9), w


def test_dst_sum_over_the_even_ten_point_grid():
    """SPEC 3 quotes 535.9 "over an even 10-point grid": the grid of the ten cell midpoints
    w0 = 0.05, 0.15, ..., 0.95 (535.95 in closed form); the end-point grid
    w0 = 0, 1/9, ..., 1 gives 545.33 and the 11-point grid 0, 0.1, ..., 1 gives 599.4."""
    env, params = immorl_jax.make("dst")
    mid = np.stack([(np.arange(10) + 0.5) / 10, 1 - (np.arange(10) + 0.5) / 10], axis=1)
    ends = np.stack([np.linspace(0, 1, 10), 1 - np.linspace(0, 1, 10)], axis=1)
    closed_mid = sum(dst_closed_form(w) for w in mid)
    closed_ends = sum(dst_closed_form(w) for w in ends)
    assert closed_mid == pytest.approx(535.95, abs=1e-9)
    assert closed_ends == pytest.approx(545.0 + 1.0 / 3.0, abs=1e-9)
    got = oracle.optimal_values(env, stack([params] * 10), mid)
    assert got.dtype == np.float64 and got.shape == (10,)
    assert got.sum() == pytest.approx(closed_mid, abs=1e-4)
    got_ends = oracle.optimal_values(env, stack([params] * 10), ends)
    assert got_ends.sum() == pytest.approx(closed_ends, abs=1e-4)


# ------------------------------------------------------------------ 2. RG
@pytest.mark.parametrize("attack_ends_episode", [False, True])
def test_rg_canonical_is_twice_the_resource_weight(attack_ends_episode):
    env, params = immorl_jax.make("rg", attack_ends_episode=attack_ends_episode)
    for w0 in (0.0, 0.3, 0.5, 1.0):
        w = np.array([w0, 1.0 - w0])
        assert oracle.optimal_value(env, params, w) == pytest.approx(2.0 * w0, abs=1e-6), w


def _rg_guarded(attack_ends_episode):
    """Gold in the corner (0,0) behind enemies at (0,1) and (1,0): it cannot be fetched
    without two enemy steps, so the optimum weighs the 10 % attacks."""
    env, params = immorl_jax.make("rg", attack_ends_episode=attack_ends_episode)
    objects = jnp.asarray([[0, 0], [1, 4], [0, 1], [1, 0]], jnp.int32)  # gold, gem, enemy, enemy
    return env, params.replace(obj_pos=objects)


@pytest.mark.parametrize("attack_ends_episode", [False, True])
def test_rg_dp_policy_matches_simulation(attack_ends_episode):
    env, params = _rg_guarded(attack_ends_episode)
    key = jax.random.key(11)
    for i, w0 in enumerate((0.5, 0.8)):
        w = np.array([w0, 1.0 - w0])
        value, _, _ = check_policy_by_simulation(env, params, w, jax.random.fold_in(key, i), 4000)
        # Hand: the safe gem alone gives w0; with gold on top at most 2 w0.
        assert w0 - 1e-6 <= value <= 2 * w0 + 1e-6


def _sql_never_beats_oracle(env, params, prefs, key, n_episodes):
    n = len(prefs)
    prefs = jnp.asarray(prefs, jnp.float32)
    q0 = jnp.stack([sql.initial_q(env, "scalar", w, "optimistic", params) for w in prefs])
    k_train, k_eval = jax.random.split(key)
    q, _ = sql.train_batch(jax.random.split(k_train, n), env, params, prefs, n_episodes, q_init=q0)
    stats = sql.evaluate_batch(jax.random.split(k_eval, n), env, params, q, prefs, n_episodes)
    best = oracle.optimal_values(env, stack([params] * n), np.asarray(prefs, np.float64))
    ret = np.asarray(stats.scalar_return, np.float64)  # (n, episodes)
    mean, se = ret.mean(1), ret.std(1, ddof=1) / np.sqrt(n_episodes)
    assert np.all(mean <= best + 3 * se + 1e-4), (mean, se, best)
    return mean, best


def test_rg_sql_never_beats_oracle():
    env, params = _rg_guarded(False)
    mean, best = _sql_never_beats_oracle(env, params, [[0.5, 0.5], [0.9, 0.1]], jax.random.key(3), 3000)
    # Not vacuous: at (0.9, 0.1) S-QL's greedy policy comes within 0.01 of the oracle (measured:
    # 1.7756 against 1.7765, gold fetched through the enemies).
    assert mean[1] > best[1] - 0.05


# ------------------------------------------------------------------ 3. SAR
def test_sar_probabilities_are_a_distribution():
    """Every (t, s, a) the episode can be in (some victim unknown, t < death_max) has outcome
    probabilities summing to 1; the others are all zero."""
    env, params = immorl_jax.make("sar")
    model = jax.jit(env.dp_model)(params)  # eager, the model's vmapped env step takes ~10 s
    p = np.asarray(model.prob_table)[:, np.asarray(model.prob_class)]  # (T, S, A, K)
    total = p.sum(-1)
    assert np.all(p >= 0)
    s = np.arange(81 * 16)
    unknown = np.sum((s[:, None] // 2 ** np.arange(4)) % 2 == 0, axis=1)
    live = (np.arange(env.max_steps)[:, None] < 60) & (unknown[None, :] > 0)  # (T, S)
    np.testing.assert_allclose(total[live], 1.0, atol=1e-6)
    np.testing.assert_array_equal(total[~live], 0.0)
    # The env's own end flag (from its step on the constructed states) agrees with the outcome
    # class of every outcome that can happen: types 1, 3, 5 (none / alive / dead, then over) end.
    kind = np.asarray(model.prob_class) // 5
    possible = p.max(axis=0) > 0  # (S, A, K)
    assert possible.sum() > 9_000  # about two outcomes for each of the 1,296 x 4 (s, a)
    np.testing.assert_array_equal(np.asarray(model.ends)[possible], (kind % 2 == 1)[possible])


def test_sar_dp_policy_matches_simulation():
    env, params = immorl_jax.make("sar")
    # Layout 5 of this draw keeps the victims apart: its optimum is a gamble on the death
    # times (layout 0's rescues all four before step 20, a deterministic 5.0 at prefs[0]).
    layout = row(random_layouts(env, params, jax.random.key(5), 6), 5)
    key = jax.random.key(2018)
    prefs = [np.array([0.6, 0.2, 0.2]), np.array([1 / 3, 1 / 3, 1 / 3])]
    for i, (p, w) in enumerate([(params, prefs[0]), (params, prefs[1]), (layout, prefs[0])]):
        _, _, se = check_policy_by_simulation(env, p, w, jax.random.fold_in(key, i), 8000)
        assert se > 1e-3  # the returns do vary: the comparison tests the probabilities


def test_sar_sql_never_beats_oracle():
    env, params = immorl_jax.make("sar")
    _sql_never_beats_oracle(env, params, [[0.6, 0.2, 0.2], [0.2, 0.2, 0.6]], jax.random.key(4), 1000)


# ------------------------------------------------------------------ 4. batches
def test_batch_equals_one_by_one_and_compiles_once():
    env, params = immorl_jax.make("sar")
    layouts = random_layouts(env, params, jax.random.key(9), 6)
    rng = np.random.default_rng(1)
    prefs = rng.dirichlet(np.ones(3), size=6)
    first = oracle.optimal_values(env, row(layouts, slice(0, 3)), prefs[:3])
    traces = oracle._TRACES[env]
    second = oracle.optimal_values(env, row(layouts, slice(3, 6)), prefs[3:])
    assert oracle._TRACES[env] == traces, "a second batch of the same size compiled again"
    one_by_one = [oracle.optimal_value(env, row(layouts, i), w) for i, w in enumerate(prefs)]
    np.testing.assert_allclose(np.concatenate([first, second]), one_by_one, rtol=0, atol=1e-9)
    assert len(set(np.round(one_by_one, 6))) == 6  # the layouts and preferences differ


@pytest.mark.parametrize("name", ["dst", "rg"])
def test_one_pair_program_vmaps(name):
    """The DP of one (layout, preference) is pure JAX: jit(vmap) of it gives the batch."""
    env, params = immorl_jax.make(name)
    layouts = random_layouts(env, params, jax.random.key(2), 4)
    prefs = np.random.default_rng(3).dirichlet(np.ones(2), size=4)
    with jax.enable_x64(True):
        one_pair = jax.jit(jax.vmap(lambda p, w: oracle._value(env, p, w)))
        vmapped = np.asarray(one_pair(layouts, jnp.asarray(prefs)))
    np.testing.assert_allclose(vmapped, oracle.optimal_values(env, layouts, prefs), rtol=0, atol=1e-9)


# ------------------------------------------------------------------ 5. bad inputs
@pytest.mark.parametrize(
    "case,field",
    [
        ("sum", "w"),
        ("entries", "w"),
        ("nan", "w"),
        ("negative", "w"),
        ("other env", "params"),
        ("not an env", "env"),
        ("batch rows", "w"),
        ("batch params", "params"),
    ],
)
def test_bad_inputs(case, field):
    env, params = immorl_jax.make("rg")
    _, dst_params = immorl_jax.make("dst")
    call = {
        "sum": lambda: oracle.optimal_value(env, params, [0.5, 0.6]),
        "entries": lambda: oracle.optimal_value(env, params, [0.2, 0.3, 0.5]),
        "nan": lambda: oracle.optimal_value(env, params, [np.nan, 1.0]),
        "negative": lambda: oracle.optimal_policy(env, params, [-0.5, 1.5]),
        "other env": lambda: oracle.optimal_value(env, dst_params, [0.5, 0.5]),
        "not an env": lambda: oracle.optimal_value("rg", params, [0.5, 0.5]),
        "batch rows": lambda: oracle.optimal_values(env, stack([params] * 2), np.full((3, 2), 0.5)),
        "batch params": lambda: oracle.optimal_values(env, params, np.full((1, 2), 0.5)),
    }[case]
    with pytest.raises(ValueError, match=field):
        call()
