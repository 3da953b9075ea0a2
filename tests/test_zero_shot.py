"""The two measures of a test preference (SPEC 7) and the oracle they are scored against, through
the whole runner: a method whose start policy is known by hand, on canonical DST.

The hand method (``Down``) starts every test preference from a table whose greedy action is
"down" everywhere: from the start (0, 0) that reaches the first treasure (value 1) in one step,
so its zero-shot value at ``w`` is ``w . (-1, 1)`` exactly. The oracle at ``w`` is the best
``w . (-steps, value)`` over DST's front (SPEC 2), computed here by hand from the front.
"""

import jax.numpy as jnp
import numpy as np
import pytest

from immorl_jax import methods
from immorl_jax.experiments import config as C
from immorl_jax.experiments import jobs, protocol
from immorl_jax.learners import nonstationary
from immorl_jax.methods.base import OTHER, Method, Trained, run_streams
from immorl_jax.methods.null import NullRecords, Nothing

FRONT_STEPS = np.array([1, 3, 5, 7, 8, 9, 13, 14, 17, 19], float)  # SPEC 2
FRONT_VALUES = np.array([1, 2, 3, 5, 8, 16, 24, 50, 74, 124], float)
TINY = dict(n_episodes=20, test_preferences=10, test_episodes_per_preference=10, eval_episodes=2,
            layout="canonical", relocate_every=10)


def dst_optimum(w) -> float:
    """max over the front of w . (-steps, value); never reaching a treasure (w . (-100, 0)) is worse."""
    w = np.asarray(w, float)
    return float(max(np.max(-w[0] * FRONT_STEPS + w[1] * FRONT_VALUES), -100.0 * w[0]))


class Down(Method):
    name = "down-test"
    label = "down"
    doc = "a test method: greedy 'down' everywhere"
    role = OTHER

    def train(self, key, env, clk, params, run, numbers):
        layout, _ = run_streams(env, key, params)
        layout, moved = nonstationary.advance(env, clk, layout, 0, run.n_episodes)
        return Trained(records=NullRecords(moved=moved), held=Nothing(), params=layout)

    def start(self, env, run, params, held, w):
        q = jnp.zeros((env.n_states, env.n_actions), jnp.float32).at[:, 1].set(1.0)
        return q, jnp.int32(-1)


@pytest.fixture(scope="module")
def down():
    methods.register(Down())
    yield "down-test"
    methods.unregister("down-test")


def test_zero_shot_and_oracle_on_hand_values(down):
    cfg = C.preset("default", method=down, **TINY)
    (r,) = jobs.run([jobs.Job("dst", cfg, seeds=2, key=3)], devices=1)
    prefs = np.asarray(r["test_preferences"], float)
    # one fixed set: the documented draw, the same for both runs
    np.testing.assert_array_equal(prefs.astype(np.float32), protocol.fixed_test_preferences(2, 10, cfg.test_preference_seed))
    np.testing.assert_allclose(np.asarray(r["records"]["test"]["preference"])[1], prefs, rtol=0)
    by_hand = prefs @ np.array([-1.0, 1.0])
    np.testing.assert_allclose(np.asarray(r["per_preference_zero_shot"]), [by_hand, by_hand], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(r["metrics"]["zero_shot"], [by_hand.sum()] * 2, rtol=1e-5)
    best = np.array([dst_optimum(w) for w in prefs])
    np.testing.assert_allclose(np.asarray(r["oracle"]["zero_shot"]), [best, best], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.asarray(r["oracle"]["adaptation"]), [best, best], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(r["oracle"]["zero_shot_sum"], [best.sum()] * 2, rtol=1e-6)


def test_adapted_value_is_the_greedy_value_of_the_table_adaptation_leaves(down):
    """With alpha 0 the adaptation episodes change no entry, so the adapted table is the start
    table and its greedy value is the zero-shot one, w . (-1, 1) by hand; the stationary
    layout does not move, so the adapted references are the zero-shot ones."""
    cfg = C.preset("default", method=down, alpha=0.0, **TINY)
    (r,) = jobs.run([jobs.Job("dst", cfg, seeds=2, key=3)], devices=1)
    prefs = np.asarray(r["test_preferences"], float)
    by_hand = prefs @ np.array([-1.0, 1.0])
    np.testing.assert_allclose(np.asarray(r["adapted"]["value"]), [by_hand, by_hand], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.asarray(r["adapted"]["vector"]), np.broadcast_to([-1.0, 1.0], (2, 10, 2)))
    assert r["oracle"]["adapted"] == r["oracle"]["zero_shot"]
    assert r["random"]["adapted"] == r["random"]["zero_shot"]
    # the exact coverage set of canonical DST, the two ends of its front (tests/test_coverage_set.py)
    np.testing.assert_allclose(np.asarray(r["coverage_set"]), [[[-19.0, 124.0], [-1.0, 1.0]]] * 2, atol=1e-9)


def test_adapted_value_follows_learning_and_never_beats_the_oracle(down):
    """With learning on, the adapted greedy values move away from the start table's, and on
    deterministic DST no policy's value exceeds the optimum on the same layout (non-stationary:
    the layout in force when the preference's episodes end)."""
    cfg = C.preset("default", method=down, condition="non-stationary", **{**TINY, "relocate_every": 5})
    (r,) = jobs.run([jobs.Job("dst", cfg, seeds=2, key=1)], devices=1)
    prefs = np.asarray(r["test_preferences"], float)
    adapted = np.asarray(r["adapted"]["value"])
    assert not np.allclose(adapted, prefs @ np.array([-1.0, 1.0]))
    assert np.all(adapted <= np.asarray(r["oracle"]["adapted"]) + 1e-4)
    assert np.all(adapted >= -100.0)  # DST's lowest return: 100 steps at w_time <= 1 (SPEC 2)
    np.testing.assert_allclose(adapted, np.einsum("stm,tm->st", np.asarray(r["adapted"]["vector"]), prefs),
                               rtol=1e-5, atol=1e-4)
    assert r["coverage_set"] is None  # the layouts move: no one coverage set


def test_experiment2_carries_the_scores_oracle_and_paired_tests(down):
    """The keys SPEC 7's measures add to ``experiment2``, and the zero-shot score recomputed by
    hand from the per-preference values: the sum over preferences of (down - random) over
    the sum of (oracle - random), the oracle by hand from DST's front, the random walk's exact value from
    the result (tested against Monte Carlo in tests/test_coverage_set.py)."""
    from immorl_jax.experiments import exp2

    res = exp2.experiment2("dst", "stationary", seeds=2, key=3, methods=("down-test", "null"), devices=1, **TINY)
    prefs = np.asarray(res["test_preferences"], float)
    assert prefs.shape == (10, 2)
    best = np.array([dst_optimum(w) for w in prefs])
    np.testing.assert_allclose(res["oracle"]["zero_shot"], [best.sum()] * 2, rtol=1e-6)
    down_z = np.asarray(res["down-test"]["result"]["per_preference_zero_shot"], float)
    null_z = np.asarray(res["null"]["result"]["per_preference_zero_shot"], float)
    rand = np.asarray(res["down-test"]["result"]["random"]["zero_shot"], float)
    # SPEC 7's run score, the ratio of the sums over the preferences (it was the mean of the
    # cells until the verdicts moved to the run score)
    by_hand = (down_z - rand).sum(axis=1) / (best - rand).sum(axis=1)
    np.testing.assert_allclose(res["down-test"]["zero_shot_score"], by_hand, rtol=1e-6)
    assert len(res["down-test"]["adaptation_score"]) == 2
    t = res["paired_tests"]["zero_shot"]["down-test vs null"]
    assert set(t) >= {"mean_difference", "ci95", "p_t", "p_wilcoxon"}
    np.testing.assert_allclose(t["mean_difference"], np.mean(down_z.sum(1) - null_z.sum(1)), rtol=1e-5)


def test_per_run_draws_differ_between_runs_and_fixed_ones_do_not(down):
    cfg = C.preset("default", method=down, test_preference_draw="per-run", **TINY)
    (r,) = jobs.run([jobs.Job("dst", cfg, seeds=2, key=3)], devices=1)
    prefs = np.asarray(r["test_preferences"], float)
    assert prefs.shape == (2, 10, 2) and not np.allclose(prefs[0], prefs[1])
    by_hand = prefs @ np.array([-1.0, 1.0])
    np.testing.assert_allclose(np.asarray(r["per_preference_zero_shot"]), by_hand, rtol=1e-6, atol=1e-6)


def test_non_stationary_oracle_follows_the_layout_in_force(down):
    """With moves inside a test preference (every 5 episodes of 10: two chunks per preference),
    the adaptation oracle is the mean of the chunks' optima, the zero-shot one the first's."""
    import immorl_jax
    from immorl_jax import oracle

    cfg = C.preset("default", method=down, condition="non-stationary", **{**TINY, "relocate_every": 5})
    (r,) = jobs.run([jobs.Job("dst", cfg, seeds=1, key=0)], devices=1)
    env, params = immorl_jax.make("dst")
    prefs = np.asarray(r["test_preferences"], float)
    assert np.all(np.asarray(r["records"]["test"]["moved"]) > 0)
    # Replay the run's layouts by hand: the clock of run 0, the moves before every 5th episode.
    import jax

    from immorl_jax import host

    key = jax.random.split(jax.random.key(0), 1)[0]  # run 0's key, as jobs.run splits it
    with host.rng_mode():  # the PRNG mode the programs draw in
        clk = nonstationary.clock(key, 1.0, cfg.static)
        layout = params
        for e in (5, 10, 15):  # the training period's moves
            layout = nonstationary.layout_at(env, clk, layout, e)
        want_zero, want_adapt = [], []
        for t in range(10):
            chunks = []
            for e in range(20 + 10 * t, 30 + 10 * t, 5):
                layout = nonstationary.layout_at(env, clk, layout, e)
                chunks.append(oracle.optimal_value(env, layout, prefs[t]))
            want_zero.append(chunks[0])
            want_adapt.append(np.mean(chunks))
    np.testing.assert_allclose(r["oracle"]["zero_shot"][0], want_zero, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(r["oracle"]["adaptation"][0], want_adapt, rtol=1e-6, atol=1e-6)


def test_null_zero_shot_is_the_random_walk_whose_exact_value_the_result_records():
    # A fresh table is all ties, so null's greedy policy at a test preference is a uniform
    # random walk (ties broken at random at every step): over runs and preferences its
    # zero-shot values match the uniform random policy's exact value on the same layouts
    # (result["random"], oracle.random_values) within Monte Carlo error.
    cfg = C.preset("default", method="null", **{**TINY, "eval_episodes": 20, "layout": "random"})
    (r,) = jobs.run([jobs.Job("dst", cfg, seeds=8, key=11)], devices=1)
    z = np.asarray(r["per_preference_zero_shot"], float)
    ref = np.asarray(r["random"]["zero_shot"], float)
    assert z.shape == ref.shape == (8, 10)
    np.testing.assert_allclose(r["random"]["zero_shot_sum"], ref.sum(axis=1))
    d = (z - ref).ravel()
    assert abs(d.mean()) <= 4 * d.std(ddof=1) / np.sqrt(d.size), (d.mean(), d.std(ddof=1))
    # and the random walk lies below the optimum in every cell of these layouts
    assert np.all(ref < np.asarray(r["oracle"]["zero_shot"]))
