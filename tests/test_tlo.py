"""TLO's action choice (SPEC 6; Vamplew's TLO.compare) on hand-made vector Q rows, one test per rule."""

import immorl_jax  # noqa: F401
import jax.numpy as jnp
import numpy as np
import pytest

from immorl_jax.learners import tlo

DST_BOUNDS = ((-100.0, 0.0), (-1.0, 124.0))  # [time, treasure]
W = jnp.array([0.3, 0.7])  # treasure ranked first; its threshold 0 + 0.7 * 124 = 86.8


def best(q):
    order, thr = tlo.ranking(W, DST_BOUNDS)
    return np.flatnonzero(np.asarray(tlo.best_actions(jnp.asarray(q, jnp.float32), order, thr))).tolist()


def test_ranking_and_thresholds_by_hand():
    order, thr = tlo.ranking(W, DST_BOUNDS)
    assert order.tolist() == [1, 0]
    np.testing.assert_allclose(np.asarray(thr), [86.8, -100 + 0.3 * 99], rtol=1e-6)
    # Equal weights keep index order (stable); SAR [victim, fire, time], w = (0.2, 0.5, 0.3):
    # fire, time, victim; thresholds -300 + 0.5 * 300 = -150 and -60 + 0.3 * 59 = -42.3.
    assert tlo.ranking(jnp.array([0.5, 0.5]), DST_BOUNDS)[0].tolist() == [0, 1]
    order, thr = tlo.ranking(jnp.array([0.2, 0.5, 0.3]), ((0.0, -300.0, -60.0), (12.0, 0.0, -1.0)))
    assert order.tolist() == [1, 2, 0]
    np.testing.assert_allclose(np.asarray(thr)[:2], [-150.0, -42.3], rtol=1e-6)


def test_rule_1_thresholded_first_objective_decides_below_the_threshold():
    # Treasure 80 beats 50 (both below 86.8) although its time is worse.
    assert best([[-10, 50], [-20, 80], [-30, 10], [-40, 0]]) == [1]


def test_rule_2_last_objective_decides_once_the_threshold_is_met():
    # 100 and 120 both cap at 86.8: the faster one (time -10) wins despite less treasure.
    assert best([[-10, 100], [-20, 120], [-5, 20], [-40, 0]]) == [0]


def test_rule_3_raw_values_break_the_remaining_tie():
    # Capped treasure and time tie: the larger raw treasure (120) wins.
    assert best([[-10, 100], [-10, 120], [-5, 20], [-40, 0]]) == [1]


def test_full_ties_are_broken_uniformly():
    q = jnp.asarray([[-10, 50], [-10, 50], [-30, 10], [-10, 50]], jnp.float32)
    order, thr = tlo.ranking(W, DST_BOUNDS)
    assert best(q) == [0, 1, 3]
    picks = [int(tlo.greedy_tlo_action(q, order, thr, jnp.float32(u))) for u in (0.1, 0.4, 0.9)]
    assert picks == [0, 1, 3]  # u in thirds of [0, 1) picks the first, second, third tied action


@pytest.mark.parametrize("seed", range(3))
def test_tlo_reduces_to_lexicographic_order_when_thresholds_are_unreachable(seed):
    # With w = (0, 1) the treasure threshold is its upper bound 124, never exceeded by values
    # below it: the choice is lexicographic on (treasure, time), as Python orders tuples.
    rng = np.random.default_rng(seed)
    q = np.stack([rng.integers(-5, 0, 4), rng.integers(0, 3, 4)], axis=1).astype(np.float32)
    order, thr = tlo.ranking(jnp.array([0.0, 1.0]), DST_BOUNDS)
    got = np.flatnonzero(np.asarray(tlo.best_actions(jnp.asarray(q), order, thr))).tolist()
    key = [tuple(r) for r in q[:, [1, 0]]]
    want = [i for i, k in enumerate(key) if k == max(key)]
    assert got == want


# --- the learner: vector Q-learning acting with TLO's order ---------------------------------
import jax  # noqa: E402

from immorl_jax.learners import sql  # noqa: E402


@pytest.fixture(scope="module")
def dst():
    return immorl_jax.make("dst")


@pytest.mark.parametrize("w", [(0.5, 0.5), (0.8, 0.2), (0.2, 0.8)])
def test_tlo_learner_finds_the_threshold_optimal_dst_policy(dst, w):
    # Hand analysis with SPEC 2's front (steps 1..19 to treasures 1..124) and gamma 0.99:
    # (0.5, 0.5) and (0.8, 0.2) rank time first with thresholds -50.5 and -20.8, and the
    # 19-step path's discounted time -(1 - 0.99^19) / 0.01 = -17.4 meets both, so the best last
    # objective, treasure 124, wins: (-19, 124). (0.2, 0.8) ranks treasure first with threshold
    # 99.2; only 124 meets it (discounted 124 * 0.99^18 = 103.2), then the shortest time: (-19, 124).
    # An optimistic treasure value (124) makes epsilon-greedy explore; from zeros every
    # preference settles on the nearest treasure (the same as S-QL).
    env, params = dst
    q0 = sql.zero_q(env, "vector").at[..., 1].set(124.0)
    for seed in range(3):
        q, _ = tlo.train(jax.random.key(seed), env, params, jnp.array(w), 2500, q_init=q0)
        greedy = tlo.evaluate(jax.random.key(100 + seed), env, params, q, jnp.array(w), 3)
        np.testing.assert_allclose(np.asarray(greedy.vector_return), [[-19.0, 124.0]] * 3)


def test_tlo_inside_a_vmapped_program_equals_separate_runs(dst):
    env, params = dst
    rollout = sql.make_rollout(env, 30)
    w = jnp.array([[0.5, 0.5], [0.8, 0.2], [0.2, 0.8]])
    prefs = jax.vmap(tlo.preference, in_axes=(0, None))(w, env.objective_bounds(params))
    keys = jax.random.split(jax.random.key(5), 3)
    q0 = sql.zero_q(env, "vector")
    hp = sql.as_float32(sql.SQLHyperparams())
    from immorl_jax import host

    with host.rng_mode():
        q, stats = jax.jit(jax.vmap(rollout, in_axes=(0, None, 0, None, None)))(keys, params, prefs, q0, hp)
    for i in range(3):
        qi, si = tlo.train(keys[i], env, params, w[i], 30)
        assert bool(jnp.all(qi == q[i])) and bool(jnp.all(si.scalar_return == stats.scalar_return[i]))
        # The scalarized record still uses the weights.
        np.testing.assert_allclose(np.asarray(si.scalar_return), np.asarray(si.vector_return) @ np.asarray(w[i]), rtol=1e-6)


def test_tlo_bad_input_names_the_field(dst):
    env, params = dst
    with pytest.raises(ValueError, match="w"):
        tlo.train(jax.random.key(0), env, params, jnp.array([0.5, 0.6]), 10)
    with pytest.raises(ValueError, match="q_init"):
        tlo.train(jax.random.key(0), env, params, jnp.array([0.5, 0.5]), 10, q_init=sql.zero_q(env))


def test_tlo_acts_at_a_test_preference_by_the_rule_it_was_selected_by():
    """``tlo_test_rule``: "tlo" hands the test phase TLO's thresholded preference at w (the rule
    its policies' values were measured under), "linear" w itself (SPEC 6, 7)."""
    from immorl_jax import methods
    from immorl_jax.experiments import config as C

    env, params = immorl_jax.make("dst")
    method = methods.get("tlo")
    for rule in ("tlo", "linear"):
        run = C.preset("default", method="tlo", tlo_test_rule=rule).static
        got = method.acting(env, run, params, W)
        if rule == "linear":
            assert got is W
        else:
            want = tlo.preference(W, env.objective_bounds(params))
            for field in ("weights", "order", "thresholds"):
                np.testing.assert_array_equal(np.asarray(getattr(got, field)), np.asarray(getattr(want, field)))
            # by hand: treasure first, its threshold 0 + 0.7 * 124 (test_ranking_and_thresholds_by_hand)
            assert np.asarray(got.order).tolist() == [1, 0]
    with pytest.raises(ValueError, match="tlo_test_rule"):
        C.preset("default", method="tlo", tlo_test_rule="greedy")
