"""The IM-MORL / RM-MORL training run (paper section 4, Algorithm 2, Eq. 11; SPEC 5).

Each distinct static config costs ~10-20 s of compilation on a 2-core CPU, so the tests share a
few module-scoped runs: the default IM-MORL config on DST (the full 2,500 episodes) and a short
RM-MORL config.
"""

import dataclasses

import immorl_jax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from immorl_jax import experiments, metrics
from immorl_jax.experiments import program, training
from immorl_jax.rfpb import bank as rfpb_bank

N_SEEDS = 15  # the paper's run count: vmapped seeds must all differ
SHORT_RM = dict(method="rm-morl", n_episodes=300, episodes_per_proposal=25, warmup_proposals=4, layout="canonical")


@pytest.fixture(scope="module")
def dst():
    return immorl_jax.make("dst")


@pytest.fixture(scope="module")
def im_run(dst):
    env, params = dst
    cfg = experiments.IMMORLConfig(layout="canonical")  # the default: 2,500 episodes, 100 proposals, 20 warm-up
    keys = jax.random.split(jax.random.key(0), N_SEEDS)
    state, rec = training.run_seeds(keys, env, params, cfg)
    return cfg, keys, state, jax.tree_util.tree_map(np.asarray, rec)


@pytest.fixture(scope="module")
def rm_run(dst):
    env, params = dst
    cfg = experiments.IMMORLConfig(**SHORT_RM)
    keys = jax.random.split(jax.random.key(0), N_SEEDS)
    state, rec = training.run_seeds(keys, env, params, cfg)
    return cfg, keys, state, jax.tree_util.tree_map(np.asarray, rec)


def test_full_run_records_have_the_right_shapes_and_no_nan(im_run):
    cfg, _, _, rec = im_run
    p = cfg.n_proposals
    assert rec.preference.shape == (N_SEEDS, p, 2) and rec.error.shape == (N_SEEDS, p)
    for f in dataclasses.fields(rec):
        x = getattr(rec, f.name)
        if x.dtype.kind == "f":
            assert np.all(np.isfinite(x)), f.name
    assert np.all(np.abs(rec.preference.sum(-1) - 1.0) < 1e-5) and np.all(rec.preference >= 0)
    assert np.all((rec.target >= 0) & (rec.target <= 1))
    # The first warmup_proposals proposals, and only those, are the warm-up.
    assert np.array_equal(rec.warmup[0], np.arange(p) < cfg.warmup_proposals)
    # No intrinsic reward before the explorer is on.
    assert np.all(rec.intrinsic_reward[:, : cfg.warmup_proposals] == 0)


def test_vmapped_seeds_differ_and_a_seed_reproduces(dst, im_run):
    env, params = dst
    cfg, keys, _, rec = im_run
    for i in range(1, N_SEEDS):
        assert not np.array_equal(rec.preference[0], rec.preference[i])
        assert not np.array_equal(rec.scalar_return[0], rec.scalar_return[i])
    _, again = training.run_seeds(keys, env, params, cfg)
    for f in dataclasses.fields(rec):
        assert np.array_equal(getattr(rec, f.name), np.asarray(getattr(again, f.name))), f.name


def test_the_training_program_compiles_once_per_config(dst, im_run):
    env, params = dst
    cfg, _, _, _ = im_run
    fn = training.program(env, cfg)
    before = fn.compilations
    # New keys and new traced numbers (learning rates, epsilon, noise) reuse the program.
    other = cfg.replace(alpha=0.2, epsilon=0.05, predictor_lr=3e-3, ou_sigma=0.1, tau=0.01)
    training.run_seeds(jax.random.split(jax.random.key(7), N_SEEDS), env, params, other)
    assert training.program(env, other) is fn
    assert fn.compilations == before == 1


def test_error_records_follow_the_spec_formula(im_run):
    _, _, _, rec = im_run
    # SPEC 5: |prediction - actual| / max(|actual|, 1e-6) x 100, from the record's own fields.
    want = np.abs(rec.prediction - rec.target) / np.maximum(np.abs(rec.target), 1e-6) * 100
    np.testing.assert_allclose(rec.error, want, rtol=1e-5, atol=1e-4)
    per_run = metrics.prediction_error(rec.error, rec.warmup)
    np.testing.assert_allclose(per_run, rec.error[:, 20:].mean(axis=1), rtol=1e-6)


def test_bootstrap_sources_follow_algorithm_2(im_run):
    # Replays Algorithm 2's branches from the records alone: a visited region bootstraps from
    # itself; else from an explored adjacent region (the better by beta if both); else zeros.
    _, _, _, rec = im_run
    cfg = rfpb_bank.RFPB(2)
    adj = cfg.adjacency_array
    for s in range(N_SEEDS):
        best_beta = {}
        for p in range(rec.region.shape[1]):
            g, src = int(rec.region[s, p]), int(rec.source[s, p])
            a0, a1 = (int(x) for x in adj[g])
            if g in best_beta:
                assert src == g
            elif a0 in best_beta and a1 in best_beta:
                assert src == (a0 if best_beta[a0] >= best_beta[a1] else a1)
            elif a0 in best_beta or a1 in best_beta:
                assert src == (a0 if a0 in best_beta else a1)
            else:
                assert src == -1
            beta = float(rec.beta[s, p])
            if g not in best_beta or beta > best_beta[g]:  # commit: strictly higher beta
                best_beta[g] = beta


def test_final_bank_holds_the_most_robust_policy_of_each_visited_region(im_run):
    _, _, state, rec = im_run
    for s in range(N_SEEDS):
        visited = set(rec.region[s].tolist())
        occupied = set(np.flatnonzero(np.asarray(state.bank.occupied[s])).tolist())
        assert occupied == visited
        for g in visited:
            betas = rec.beta[s][rec.region[s] == g]
            assert np.isclose(float(state.bank.beta[s, g]), betas.max(), rtol=1e-6)


def test_im_explorer_learns_and_rm_explorer_stays_idle(im_run, rm_run):
    _, _, im_state, im_rec = im_run
    _, _, rm_state, rm_rec = rm_run
    assert np.all(np.asarray(im_state.replay.size) == 100 - 20)  # one transition per explorer proposal
    assert np.all(np.asarray(rm_state.replay.size) == 0)
    # RM-MORL's proposals after the warm-up are uniform: mean weight ~0.5 (hand: Dirichlet(1,1)).
    w = rm_rec.preference[..., 0][~rm_rec.warmup]
    assert abs(w.mean() - 0.5) < 0.1
    assert np.any(rm_rec.intrinsic_reward != 0)  # Eq. 11 is still measured for RM-MORL


def test_im_and_rm_share_warmup_proposals_for_the_same_keys(im_run, rm_run):
    # Paired comparison (experiment1): same keys -> same layouts and the same warm-up draws.
    _, _, _, im_rec = im_run
    _, _, _, rm_rec = rm_run
    np.testing.assert_array_equal(im_rec.preference[:, :4], rm_rec.preference[:, :4])


def test_results_do_not_depend_on_the_device_count(dst, rm_run):
    env, params = dst
    cfg, keys, _, rec = rm_run
    _, one = training.run_seeds(keys, env, params, cfg, devices=1)
    np.testing.assert_array_equal(rec.region, np.asarray(one.region))
    np.testing.assert_allclose(rec.scalar_return, np.asarray(one.scalar_return), rtol=1e-6)
    # a tolerance, not equality: an error in percent near 0.05 % may move by ~1e-5 of a percent
    # with float32 rounding
    np.testing.assert_allclose(rec.error, np.asarray(one.error), rtol=1e-5, atol=1e-4)


def test_single_seed_run_matches_its_row_of_the_batch(dst, rm_run):
    env, params = dst
    cfg, keys, _, rec = rm_run
    _, one = training.run(keys[1], env, params, cfg)
    np.testing.assert_array_equal(rec.region[1], np.asarray(one.region))
    np.testing.assert_allclose(rec.scalar_return[1], np.asarray(one.scalar_return), rtol=1e-5)


def test_bad_inputs_name_the_field(dst):
    env, params = dst
    keys = jax.random.split(jax.random.key(0), 2)
    with pytest.raises(ValueError, match="layout"):
        training.run_seeds(keys, env, params, experiments.IMMORLConfig(layout="random"))
    with pytest.raises(ValueError, match="keys"):
        training.run_seeds(jnp.arange(2), env, params, experiments.IMMORLConfig(layout="canonical"))
    with pytest.raises(ValueError, match="config"):
        training.run_seeds(keys, env, params, {"n_episodes": 100})


def test_a_sweep_over_a_traced_number_reuses_the_program(dst, im_run):
    # program() takes per-seed numbers: changing seed 0's epsilon changes seed 0's run only.
    env, params = dst
    cfg, keys, _, rec = im_run
    fn = training.program(env, cfg)
    lead = lambda x: jnp.broadcast_to(x, (N_SEEDS,) + jnp.shape(x))  # noqa: E731
    numbers = jax.tree_util.tree_map(lead, program.traced_numbers(cfg))
    numbers = numbers.replace(epsilon=numbers.epsilon.at[0].set(0.3))
    _, swept = fn(keys, jax.tree_util.tree_map(lead, params), numbers)
    assert fn.compilations == 1
    assert not np.array_equal(np.asarray(swept.scalar_return[0]), rec.scalar_return[0])
    np.testing.assert_array_equal(np.asarray(swept.scalar_return[1:]), rec.scalar_return[1:])


# --- the explorer end to end, against arithmetic written here (issue: tests that check the science)

DST_LO, DST_HI = np.array([-100.0, 0.0]), np.array([-1.0, 124.0])  # SPEC 2: time [-100, -1], treasure [0, 124]
N_WARM = 20  # the default config's warm-up proposals


def test_targets_are_the_returns_scaled_by_the_preference_bounds(im_run):
    # SPEC 5: target = clip((R - w . lo) / (w . hi - w . lo), 0, 1), DST's bounds by hand.
    _, _, _, rec = im_run
    lo, hi = rec.preference @ DST_LO, rec.preference @ DST_HI
    want = np.clip((rec.scalar_return.astype(np.float64) - lo) / (hi - lo), 0.0, 1.0)
    np.testing.assert_allclose(rec.target, want, rtol=1e-5, atol=1e-6)
    assert 0.05 < np.std(rec.target) and rec.target.min() < 0.5 < rec.target.max()  # spread, not one band


def _accuracy(prediction: float, targets: np.ndarray) -> float:
    # Eq. 11's rho (SPEC 5): 1 - mean relative error of the region's prediction on its samples.
    return 1.0 - float(np.mean(np.abs(prediction - targets) / np.maximum(np.abs(targets), 1e-6)))


def test_intrinsic_rewards_follow_eq_11_from_the_records(im_run):
    # The predictor sees only the one-hot region, so its output for region g is one number: the
    # recorded prediction at proposal p (made before training on p's sample) is rho's "before";
    # when proposal p + 1 explores the same region, its recorded prediction is the output after
    # training on p's sample, rho's "after". Eq. 11 on the region's earlier samples:
    #   r_int[p] = rho(pred[p + 1]) - rho(pred[p]).
    _, _, _, rec = im_run
    checked, biggest = 0, 0.0
    for s in range(N_SEEDS):
        for p in range(N_WARM, rec.region.shape[1] - 1):
            g = rec.region[s, p]
            earlier = rec.target[s, :p][rec.region[s, :p] == g]
            if rec.region[s, p + 1] != g or earlier.size == 0:
                continue
            want = _accuracy(rec.prediction[s, p + 1], earlier) - _accuracy(rec.prediction[s, p], earlier)
            np.testing.assert_allclose(rec.intrinsic_reward[s, p], want, atol=2e-5, err_msg=f"seed {s}, proposal {p}")
            checked += 1
            biggest = max(biggest, abs(want))
    assert checked >= 100 and biggest > 1e-3  # enough cases, and rewards that a sign flip would show
    assert np.all(rec.intrinsic_reward[:, :N_WARM] == 0.0)  # none during the warm-up


def test_im_proposals_after_the_warmup_are_not_uniform(im_run):
    # For 2 objectives the uniform simplex's marginal w_0 is Uniform(0, 1). IM-MORL's warm-up is
    # uniform; DDPG's proposals after it are not (a Kolmogorov-Smirnov test on 15 x 80 draws).
    from scipy import stats

    _, _, _, rec = im_run
    warm, explored = rec.preference[:, :N_WARM, 0].ravel(), rec.preference[:, N_WARM:, 0].ravel()
    assert stats.kstest(warm, "uniform").pvalue > 0.01
    assert stats.kstest(explored, "uniform").pvalue < 1e-6


def test_rm_proposals_are_uniform_on_the_simplex(rm_run):
    # RM-MORL's proposals, every one of them, against Uniform(0, 1) (w_0's marginal for M = 2):
    # the whole distribution, not only its mean (a pile at 0.5 has the right mean).
    from scipy import stats

    _, _, _, rec = rm_run
    w0 = rec.preference[..., 0].ravel()
    assert w0.size == N_SEEDS * 12
    assert stats.kstest(w0, "uniform").pvalue > 0.01
    np.testing.assert_allclose(rec.preference.sum(-1), 1.0, rtol=1e-6)
