"""Tests of the intrinsically motivated explorer's parts (paper section 4.2, Table 2, Eq. 11;
SPEC section 5): the reward predictor, its dataset, the relative error and region accuracy, and
the uniform preference (DDPG's parts are in test_ddpg.py).

Every expected value comes from a hand calculation, an analytic optimum or a closed-form
distribution written in the comment beside it, never from running the code.
"""

import functools

import immorl_jax  # noqa: F401

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from immorl_jax.explorers import predictor
from immorl_jax.preferences import uniform_preference

# One jitted copy of each function, shared by every test (each compile costs ~0.3-2 s).
# fit(key, state, data, n_regions, n_steps, dropout_rate, kind)
FIT = jax.jit(predictor.fit, static_argnums=(3, 4, 6))
PREDICT = jax.jit(predictor.predict, static_argnums=(2,))
LOSS = jax.jit(predictor.loss, static_argnums=(2, 5))
ACCURACY = jax.jit(predictor.region_accuracy, static_argnums=(3,))

N_REGIONS = 5
REGION_TARGETS = np.array([0.1, 0.3, 0.5, 0.7, 0.9], np.float32)  # hand-set region -> value map
PER_REGION = 12  # 60 samples in all
CAPACITY = 64  # 4 rows stay unused, so the mask matters


def make_dataset(regions, targets, capacity):
    """A Dataset with the given rows filled and the rest zero (region 0, target 0)."""
    regions = np.asarray(regions, np.int32)
    targets = np.asarray(targets, np.float32)
    n = len(regions)
    r = np.zeros(capacity, np.int32)
    t = np.zeros(capacity, np.float32)
    r[:n], t[:n] = regions, targets
    return predictor.Dataset(region=jnp.asarray(r), target=jnp.asarray(t), count=jnp.int32(n))


def region_map_dataset():
    regions = np.tile(np.arange(N_REGIONS), PER_REGION)
    return make_dataset(regions, REGION_TARGETS[regions], CAPACITY)


@functools.lru_cache(maxsize=None)
def fitted(kind="bce", fit_key=1, dropout=0.3):
    """The predictor fitted on the region map: 1000 full-batch Adam steps at lr 1e-2."""
    state = predictor.init(jax.random.PRNGKey(0), N_REGIONS, 1e-2)
    new, losses = FIT(jax.random.PRNGKey(fit_key), state, region_map_dataset(), N_REGIONS, 1000, dropout, kind)
    return state, new, np.asarray(losses)


# --- reward predictor (Table 2) --------------------------------------------------------------


@pytest.mark.parametrize(
    "kind, dropout, atol",
    [
        # Dropout 0.3 (Table 2) makes the fit noisy and biases the no-dropout predictions a
        # little; the mean over 6 dropout streams stays within 0.06 of the map.
        ("bce", 0.3, 0.06),
        # Without dropout both optima are the map itself: tight tolerances.
        ("bce", 0.0, 0.01),
        ("mse", 0.0, 0.01),
        # MSE with dropout pushes the extremes outward (measured for 0.1 / 0.9: 0.04-0.10 /
        # 0.94-0.97 averaged over seeds, with per-sample and with per-region dropout masks).
        ("mse", 0.3, 0.08),
    ],
)
def test_predictor_fits_region_map(kind, dropout, atol):
    fit_keys = (1,) if dropout == 0.0 else (1, 2, 3, 4, 5, 6)
    preds = []
    for k in fit_keys:
        _, state, losses = fitted(kind, fit_key=k, dropout=dropout)
        preds.append(np.asarray(PREDICT(state.params, jnp.arange(N_REGIONS), N_REGIONS)))
        assert np.all(np.isfinite(losses))
        assert losses[-100:].mean() < losses[:10].mean()
    # The hand-set map is representable (one-hot inputs), so the fit should recover it.
    np.testing.assert_allclose(np.mean(preds, axis=0), REGION_TARGETS, atol=atol)
    if dropout == 0.0:
        # The analytic minimum: MSE 0; BCE the mean binary entropy of the targets,
        # (2 H(0.1) + 2 H(0.3) + H(0.5)) / 5 = (2*0.32508 + 2*0.61086 + 0.69315) / 5 = 0.51300.
        h = -(REGION_TARGETS * np.log(REGION_TARGETS) + (1 - REGION_TARGETS) * np.log(1 - REGION_TARGETS))
        floor = 0.0 if kind == "mse" else 0.51300
        assert h.mean() == pytest.approx(0.51300, abs=1e-4)  # the hand number above
        assert losses[-1] == pytest.approx(floor, abs=1e-3)


def test_predictor_shapes_and_range():
    state = predictor.init(jax.random.PRNGKey(3), N_REGIONS, 1e-2)
    regions = jnp.array([[0, 1, 2], [4, 3, 0]])
    pred = np.asarray(PREDICT(state.params, regions, N_REGIONS))
    assert pred.shape == (2, 3)  # predict keeps the regions' shape
    assert np.all((pred > 0) & (pred < 1))  # sigmoid output
    # Table 2's layers: Dense(3) sigmoid, Dense(32), Dense(16), Dense(8), Dense(1).
    kernels = [p["kernel"].shape for p in state.params["params"].values()]
    assert set(kernels) == {(N_REGIONS, 3), (3, 32), (32, 16), (16, 8), (8, 1)}
    # The learning rate is traced state (inject_hyperparams).
    assert float(state.opt_state.hyperparams["learning_rate"]) == pytest.approx(1e-2)


def test_predictor_fit_is_deterministic_and_uses_dropout_key():
    _, s1, l1 = fitted("bce", fit_key=1)
    # Same key, same everything: a fresh call of the same compiled function.
    state0 = predictor.init(jax.random.PRNGKey(0), N_REGIONS, 1e-2)
    s2, l2 = FIT(jax.random.PRNGKey(1), state0, region_map_dataset(), N_REGIONS, 1000, 0.3, "bce")
    np.testing.assert_array_equal(l1, np.asarray(l2))
    for a, b in zip(jax.tree_util.tree_leaves(s1.params), jax.tree_util.tree_leaves(s2.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # Another dropout key: other masks, so other training losses.
    _, _, l3 = fitted("bce", fit_key=2)
    assert not np.allclose(l1, l3)


def test_fit_steps_matches_fit_and_allows_zero_steps():
    fit_steps = jax.jit(predictor.fit_steps, static_argnums=(3, 6))  # n_steps traced
    state0, fitted_state, _ = fitted("mse", dropout=0.0)
    data = region_map_dataset()
    # 0 steps: the state comes back unchanged.
    same = fit_steps(jax.random.PRNGKey(1), state0, data, N_REGIONS, 0, 0.0, "mse")
    for a, b in zip(jax.tree_util.tree_leaves(same.params), jax.tree_util.tree_leaves(state0.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # Without dropout the keys do not matter, so 1000 steps equal fit's 1000 Adam steps.
    new = fit_steps(jax.random.PRNGKey(1), state0, data, N_REGIONS, 1000, 0.0, "mse")
    p_new = np.asarray(PREDICT(new.params, jnp.arange(N_REGIONS), N_REGIONS))
    p_fit = np.asarray(PREDICT(fitted_state.params, jnp.arange(N_REGIONS), N_REGIONS))
    np.testing.assert_allclose(p_new, p_fit, atol=1e-4)
    np.testing.assert_allclose(p_new, REGION_TARGETS, atol=0.01)  # the map, as for fit


def test_loss_ignores_unused_rows_and_matches_hand_formula():
    state = predictor.init(jax.random.PRNGKey(4), N_REGIONS, 1e-2)
    data = make_dataset([1, 3], [0.25, 0.75], 6)
    p = np.asarray(PREDICT(state.params, jnp.array([1, 3]), N_REGIONS)).astype(np.float64)
    y = np.array([0.25, 0.75])
    # No dropout (rate 0, any key): BCE = -mean(y log p + (1-y) log(1-p)) over the 2 filled rows.
    bce = -np.mean(y * np.log(p) + (1 - y) * np.log(1 - p))
    mse = np.mean((p - y) ** 2)
    got_bce = float(LOSS(state.params, data, N_REGIONS, jax.random.PRNGKey(0), 0.0, "bce"))
    got_mse = float(LOSS(state.params, data, N_REGIONS, jax.random.PRNGKey(0), 0.0, "mse"))
    assert got_bce == pytest.approx(bce, rel=1e-5)
    assert got_mse == pytest.approx(mse, rel=1e-5)
    # An empty set has loss 0 (no division by zero).
    empty = predictor.empty_dataset(6)
    assert float(LOSS(state.params, empty, N_REGIONS, jax.random.PRNGKey(0), 0.3, "bce")) == 0.0


# --- dataset ---------------------------------------------------------------------------------


def test_dataset_add_sample_fills_in_order_and_caps():
    data = predictor.empty_dataset(3)
    assert int(data.count) == 0
    np.testing.assert_array_equal(np.asarray(data.mask), [False, False, False])
    add = jax.jit(predictor.add_sample)
    data = add(data, 2, 0.5)
    data = add(data, 0, 0.25)
    assert int(data.count) == 2
    np.testing.assert_array_equal(np.asarray(data.mask), [True, True, False])
    np.testing.assert_array_equal(np.asarray(data.region), [2, 0, 0])
    np.testing.assert_allclose(np.asarray(data.target), [0.5, 0.25, 0.0])
    data = add(data, 4, 0.75)
    data = add(data, 1, 1.0)  # the set is full: this sample is dropped, not wrapped
    assert int(data.count) == 3
    np.testing.assert_array_equal(np.asarray(data.mask), [True, True, True])
    np.testing.assert_array_equal(np.asarray(data.region), [2, 0, 4])
    np.testing.assert_allclose(np.asarray(data.target), [0.5, 0.25, 0.75])


# --- relative error and region accuracy (SPEC 5, Eq. 11) -------------------------------------


def test_relative_error_hand_values():
    pred = jnp.array([0.5, 0.1, -0.3, 0.2])
    actual = jnp.array([0.4, 0.0, -0.6, 0.2])
    # |0.5-0.4|/0.4 = 0.25; |0.1-0|/1e-6 = 1e5 (the floor); |-0.3+0.6|/0.6 = 0.5; exact: 0.
    np.testing.assert_allclose(np.asarray(predictor.relative_error(pred, actual)), [0.25, 1e5, 0.5, 0.0], rtol=1e-5)


def test_region_accuracy_matches_hand_computation():
    state = predictor.init(jax.random.PRNGKey(5), N_REGIONS, 1e-2)
    # Rows beyond count are (region 0, target 0): counted, their relative error would be
    # p / 1e-6 ~ 5e5, so region 0's accuracy also checks the mask.
    regions = [0, 2, 0, 2, 2, 1]
    targets = [0.2, 0.6, 0.4, 0.9, 0.3, 0.5]
    data = make_dataset(regions, targets, 10)
    p = np.asarray(PREDICT(state.params, jnp.arange(N_REGIONS), N_REGIONS)).astype(np.float64)
    for g in range(N_REGIONS):
        rows = [i for i, r in enumerate(regions) if r == g]
        if rows:
            expected = 1.0 - np.mean([abs(p[g] - targets[i]) / max(abs(targets[i]), 1e-6) for i in rows])
        else:
            expected = 0.0  # a region with no sample
        got = float(ACCURACY(state.params, data, g, N_REGIONS))
        assert got == pytest.approx(expected, abs=1e-5), g
    assert float(ACCURACY(state.params, predictor.empty_dataset(10), 0, N_REGIONS)) == 0.0


def test_intrinsic_reward_positive_when_region_learned():
    # Eq. 11's gain: region 2's earlier samples all at 0.7, the new sample too. Training on the
    # consistent sample moves the prediction (about 0.5 at init) toward 0.7: accuracy rises.
    earlier = make_dataset([2, 2, 2, 0, 4], [0.7, 0.7, 0.7, 0.2, 0.9], CAPACITY)  # CAPACITY: reuses FIT's compile
    data = predictor.add_sample(earlier, 2, 0.7)
    state = predictor.init(jax.random.PRNGKey(6), N_REGIONS, 1e-2)
    before = float(ACCURACY(state.params, earlier, 2, N_REGIONS))
    new, _ = FIT(jax.random.PRNGKey(7), state, data, N_REGIONS, 1000, 0.3, "bce")
    after = float(ACCURACY(new.params, earlier, 2, N_REGIONS))
    assert after - before > 0.05
    assert after > 0.9  # the fit recovers 0.7 to within 7% (relative)


def test_intrinsic_reward_negative_when_sample_contradicts():
    # First the predictor learns region 1 -> 0.2 from two samples. Then a new sample says 0.9:
    # training on all three pulls the prediction toward their mean (0.2+0.2+0.9)/3 = 0.43,
    # so the relative error on the earlier 0.2 samples grows: accuracy falls (negative gain).
    earlier = make_dataset([1, 1, 3], [0.2, 0.2, 0.6], CAPACITY)
    state = predictor.init(jax.random.PRNGKey(8), N_REGIONS, 1e-2)
    state, _ = FIT(jax.random.PRNGKey(9), state, earlier, N_REGIONS, 1000, 0.3, "bce")
    before = float(ACCURACY(state.params, earlier, 1, N_REGIONS))
    data = predictor.add_sample(earlier, 1, 0.9)
    new, _ = FIT(jax.random.PRNGKey(10), state, data, N_REGIONS, 1000, 0.3, "bce")
    after = float(ACCURACY(new.params, earlier, 1, N_REGIONS))
    assert before > 0.8  # learned 0.2 well first
    assert after - before < -0.3
    p1 = float(PREDICT(new.params, jnp.int32(1), N_REGIONS))
    assert 0.3 < p1 < 0.6  # near the hand mean 0.43


# --- uniform preference (RM-MORL) ------------------------------------------------------------


def test_uniform_preference_is_uniform_on_simplex():
    keys = jax.random.split(jax.random.PRNGKey(0), 20000)
    w3 = np.asarray(jax.jit(jax.vmap(lambda k: uniform_preference(k, 3)))(keys))
    assert w3.shape == (20000, 3) and w3.dtype == np.float32
    assert np.all(w3 >= 0)
    np.testing.assert_allclose(w3.sum(axis=1), 1.0, atol=1e-5)
    # Dirichlet(1,1,1): mean 1/3 per entry (std of a mean: sqrt(1/18/20000) = 0.0017).
    np.testing.assert_allclose(w3.mean(axis=0), [1 / 3] * 3, atol=0.01)
    # Its marginal is Beta(1, 2): P(w1 < 0.25) = 1 - 0.75^2 = 0.4375.
    assert np.mean(w3[:, 0] < 0.25) == pytest.approx(0.4375, abs=0.02)
    w2 = np.asarray(jax.jit(jax.vmap(lambda k: uniform_preference(k, 2)))(keys))
    # M = 2: w1 ~ Uniform(0, 1), so P(w1 < q) = q (std of a fraction <= 0.0035).
    for q in (0.1, 0.25, 0.5, 0.9):
        assert np.mean(w2[:, 0] < q) == pytest.approx(q, abs=0.02)
    np.testing.assert_allclose(w2.mean(axis=0), [0.5, 0.5], atol=0.01)
