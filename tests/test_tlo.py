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
