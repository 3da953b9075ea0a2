"""Experiment 2's protocol (SPEC 7): every method's train + test program, the shared test
preferences and layouts, the non-stationary moves, compile-once, the metrics, bad input.

Small budgets keep it fast; the protocol's structure (who meets which preference, when objects
move) does not depend on the budget. Expected counts are worked out by hand from the config in
each test.
"""

import contextlib
import fcntl
import functools
import math
import os
import tempfile

import immorl_jax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from immorl_jax import host
from immorl_jax.envs.layouts import relocate
from immorl_jax.experiments import config as C
from immorl_jax.experiments import exp2, jobs, program, protocol
from immorl_jax.learners import nonstationary

SMALL = dict(
    n_episodes=200, episodes_per_proposal=25, warmup_proposals=2, predictor_fit_steps=20,
    predictor_steps_per_sample=2, explorer_updates_per_proposal=2, explorer_batch_size=4,
    episodes_per_weight=50, tlo_preferences=4, test_preferences=3, test_episodes_per_preference=100,
    eval_episodes=2,
    # The mechanics below hold under any of these choices; these are test_pinned_grid's (the
    # defaults before SPEC 3, 4 and 7 changed them), so the tests below are of the code paths
    # the pinned numbers come from.
    layout="canonical", q_init="zeros", robustness_returns="raw", test_preference_draw="per-run",
)
METHODS = ("ols", "tlo", "im-morl")
N_SEEDS = 3


def both_conditions(env_name: str, method: str, key: int, seeds: int = N_SEEDS, **changes):
    """``{condition: MethodRun}`` (numpy) of ``method`` under SMALL with ``changes``: both
    conditions as one call of the method's own program on one device, as ``jobs.run`` makes a
    group run alone. It compiles that program: for a change of the program (a static field) or
    a test of its tracing; any other test reads the shared program's runs (``grid_conditions``)."""
    group = [jobs.Job(env_name, C.preset("default", method=method, condition=c, **{**SMALL, **changes}),
                      seeds=seeds, key=key) for c in C.CONDITIONS]
    (task,) = jobs.tasks(group, devices=1)
    out, _ = jobs.run_task(task)
    return {c: jax.tree_util.tree_map(lambda x, i=i: x[seeds * i:seeds * (i + 1)], out)
            for i, c in enumerate(C.CONDITIONS)}


def bundled_conditions(env_name: str, methods, key: int, seeds: int = N_SEEDS, **changes):
    """``{(method, condition): MethodRun}`` (numpy) of ``methods`` under SMALL (with ``changes``),
    as ``jobs.run`` runs them on one device: bundles (``program.bundle_program``) of up to
    ``jobs.BUNDLE`` tasks, one task per method with both conditions, in order, so a test that
    uses it shares the programs of a ``jobs.run`` of the same jobs (test_pinned_grid's)."""
    tasks = []
    for method in methods:
        group = [jobs.Job(env_name, C.preset("default", method=method, condition=c, **{**SMALL, **changes}),
                          seeds=seeds, key=key) for c in C.CONDITIONS]
        (task,) = jobs.tasks(group, devices=1)
        tasks.append(task)
    outs = [out for start in range(0, len(tasks), jobs.BUNDLE)
            for out, _ in jobs.run_bundle(tasks[start:start + jobs.BUNDLE])]
    return {(method, c): jax.tree_util.tree_map(lambda x, i=i: x[seeds * i:seeds * (i + 1)], out)
            for method, out in zip(methods, outs) for i, c in enumerate(C.CONDITIONS)}


# The suite's shared programs of each env: every method under SMALL in both conditions, 3 seeds,
# as bundles of jobs.BUNDLE = 5 tasks (5 + 2), the programs test_pinned_grid's jobs.run compiles. Its
# keys and traced numbers (a learning rate, a traced choice) are inputs, not part of it, so a
# test of any method under SMALL, any key, reads its runs from here (``grid_conditions``) and
# compiles nothing of its own: the program is in the session's compile cache (conftest) once
# one process has compiled it.
GRID_METHODS = ("ols", "tlo", "im-morl", "rm-morl", "null", "mpmoql-ols", "gpi-ls")


@contextlib.contextmanager
def grid_lock(env_name: str):
    """Held while a process runs ``env_name``'s shared program: the two pytest-xdist workers
    would otherwise both compile it at once (each ~40 s) when their files meet it together;
    the one that waits then loads it from the session's compile cache (conftest)."""
    folder = os.environ.get("IMMORL_JAX_CACHE_DIR", tempfile.gettempdir())
    with open(os.path.join(folder, f"grid-{env_name}.lock"), "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@functools.lru_cache(maxsize=None)
def _grid(env_name: str, key: int, changes: tuple) -> dict:
    for m in GRID_METHODS:
        base = C.preset("default", method=m, **SMALL)
        if C.preset("default", method=m, **{**SMALL, **dict(changes)}).static != base.static:
            raise ValueError(f"{dict(changes)} changes {m}'s program, not only its inputs: use both_conditions")
    with grid_lock(env_name):
        return bundled_conditions(env_name, GRID_METHODS, key, **dict(changes))


def grid_conditions(env_name: str, method: str, key: int, **changes) -> dict:
    """``{condition: MethodRun}`` (numpy copies) of ``method`` under SMALL, 3 seeds: its rows of
    the shared program (``GRID_METHODS``), run once per (env, key, changes) in a process.
    ``changes`` may set what the program takes as inputs (traced numbers and choices) only."""
    runs = _grid(env_name, key, tuple(sorted(changes.items())))
    return {c: jax.tree_util.tree_map(np.copy, runs[method, c]) for c in C.CONDITIONS}


@pytest.fixture(scope="module")
def dst_runs():
    """Every method x condition on DST, 3 seeds: the shared program's runs (``GRID_METHODS``),
    counting how often each method is traced into it."""
    env, params = immorl_jax.make("dst")
    keys = jax.random.split(jax.random.key(7), N_SEEDS)
    traces = {m: 0 for m in GRID_METHODS}
    real = program.run_method

    def counting(key, env_, params_, numbers, static):
        traces[static.method] += 1
        return real(key, env_, params_, numbers, static)

    from immorl_jax import program_cache

    with pytest.MonkeyPatch.context() as mp, program_cache.retracing():  # traced here, not read from disk
        mp.setattr(program, "run_method", counting)
        program.clear_cache()
        with grid_lock("dst"):
            out = bundled_conditions("dst", GRID_METHODS, key=7)
    program.clear_cache()  # later calls trace the real function again
    return env, params, keys, out, traces


def test_one_compilation_per_method_serves_both_conditions(dst_runs):
    *_, traces = dst_runs
    assert traces == {m: 1 for m in GRID_METHODS}


def test_every_method_meets_the_same_test_preferences(dst_runs):
    env, _, keys, out, _ = dst_runs
    with host.rng_mode():  # the random streams every compiled program uses
        want = np.stack([np.asarray(protocol.test_preferences(k, SMALL["test_preferences"], 2)) for k in keys])
    np.testing.assert_allclose(want.sum(-1), 1.0, rtol=1e-6)
    assert not np.allclose(want[0], want[1])  # runs differ
    for run in out.values():
        np.testing.assert_array_equal(run.test.preference, want)


def test_non_stationary_runs_move_a_quarter_of_the_objects_every_100_episodes(dst_runs):
    # DST has 10 treasures: ceil(0.25 * 10) = 3 move. Training is episodes 0-199, the test
    # phase 200-499 (3 preferences x 100). Moves come before episodes 100, 200, 300, 400:
    # one in training (IM-MORL's proposal 4 = episodes 100-124; OLS's call 2 = 100-149;
    # TLO's preference 2 = 100-149), one before each test preference.
    _, _, _, out, _ = dst_runs
    n_move = math.ceil(0.25 * 10)
    for m in METHODS:
        moving, still = out[m, "non-stationary"], out[m, "stationary"]
        np.testing.assert_array_equal(moving.test.moved, np.full((N_SEEDS, 3), n_move))
        np.testing.assert_array_equal(still.test.moved, 0)
        train_moved = moving.train.moved if m != "ols" else moving.train.info
        expected = np.zeros(train_moved.shape[1], int)
        expected[4 if m == "im-morl" else 2] = n_move
        np.testing.assert_array_equal(train_moved, np.broadcast_to(expected, train_moved.shape))
        still_moved = still.train.moved if m != "ols" else still.train.info
        np.testing.assert_array_equal(still_moved, 0)


def test_the_moves_counted_from_the_layouts_themselves():
    # Independent of the `moved` counter: compare object positions before and after each
    # possible move point of a 500-episode clock.
    env, params = immorl_jax.make("sar")
    # SAR's objects: 4 victims, 10 fires, 10 obstacles = 24; ceil(0.25 * 24) = 6 move.
    assert params.obj_pos.shape[0] == 24
    cfg = C.IMMORLConfig()
    move = jax.jit(lambda clk, p, e: nonstationary.move_if_due(env, clk, p, e)[0])
    with host.rng_mode():  # the random streams every compiled program uses
        for flag, per_move in ((1.0, 6), (0.0, 0)):
            clk = nonstationary.clock(jax.random.key(3), flag, cfg)
            p = params
            for e in range(0, 500, 50):
                new = move(clk, p, jnp.int32(e))
                changed = int(np.sum(np.any(np.asarray(new.obj_pos) != np.asarray(p.obj_pos), axis=1)))
                assert changed == (per_move if e % 100 == 0 and e > 0 else 0), (flag, e)
                p = new
        # The move is the layouts module's relocate, drawn from the run's move stream.
        clk = nonstationary.clock(jax.random.key(3), 1.0, cfg)
        direct = relocate(env, jax.random.fold_in(clk.move_key, 1), params, 0.25)
        np.testing.assert_array_equal(move(clk, params, jnp.int32(100)).obj_pos, direct.obj_pos)


def test_baselines_start_each_test_preference_from_their_best_policy(dst_runs):
    _, _, _, out, _ = dst_runs
    for m in ("ols", "tlo"):
        for cond in C.CONDITIONS:
            run = out[m, cond]
            scores = np.einsum("skm,stm->stk", run.held.value, run.test.preference)
            scores = np.where(run.held.mask[:, None, :], scores, -np.inf)
            np.testing.assert_array_equal(run.test.source, scores.argmax(-1))


def test_im_morl_bootstraps_test_preferences_from_its_bank(dst_runs):
    _, _, _, out, _ = dst_runs
    run = out["im-morl", "stationary"]
    assert np.all(run.test.source >= 0)  # the bank is never empty after training
    assert np.all(run.held.occupied.sum(-1) >= 1)


def test_ols_starts_with_the_extrema_and_tlo_keeps_every_policy(dst_runs):
    _, _, _, out, _ = dst_runs
    ols_rec = out["ols", "stationary"].train
    np.testing.assert_array_equal(ols_rec.weight[:, 0], np.broadcast_to([1.0, 0.0], (N_SEEDS, 2)))
    np.testing.assert_array_equal(ols_rec.weight[:, 1], np.broadcast_to([0.0, 1.0], (N_SEEDS, 2)))
    assert np.all(ols_rec.added[:, 0])  # the first policy always improves an empty set
    tlo_run = out["tlo", "stationary"]
    assert tlo_run.held.mask.shape == (N_SEEDS, SMALL["tlo_preferences"]) and tlo_run.held.mask.all()


def test_seeds_differ_and_every_metric_is_finite(dst_runs):
    env, params, _, out, _ = dst_runs
    for (m, cond), run in out.items():
        r = run.test.scalar_return
        assert r.shape == (N_SEEDS, 3, 100)
        assert not all(np.array_equal(r[0], r[i]) for i in range(1, N_SEEDS)), (m, cond)
        scores = protocol.score(run.test, env.objective_bounds(params), 2)
        for name in protocol.METRICS:
            assert scores[name].shape == (N_SEEDS,) and np.all(np.isfinite(scores[name])), (m, cond, name)
        assert np.all((scores["hypervolume"] >= 0) & (scores["hypervolume"] <= 1))
        # sum of medians recomputed by hand from the raw returns
        np.testing.assert_allclose(scores["sum_of_medians"], [sum(np.median(x) for x in s) for s in r])


def test_experiment2_returns_the_documented_structure(dst_runs):
    # Every method, so the bundle is the shared program's (GRID_METHODS; one condition's 3 rows
    # a task pad to its 8, program.ROW_MULTIPLE); the checks below are of the paper's three.
    with grid_lock("dst"):
        res = exp2.experiment2("dst", "non-stationary", seeds=N_SEEDS, key=7, methods=GRID_METHODS, **SMALL)
    ours = lambda pairs: {p for p in pairs if set(p.split(" vs ")) <= set(METHODS)}  # noqa: E731
    for m in METHODS:
        for name in protocol.METRICS:
            assert len(res[m][name]) == N_SEEDS and all(isinstance(x, float) for x in res[m][name])
            assert res[m]["mean"][name] == pytest.approx(np.mean(res[m][name]))
        assert np.shape(res[m]["per_preference_median"]) == (N_SEEDS, 3)
    # the same program as the fixture's (cached): the same numbers
    _, _, _, out, _ = dst_runs
    np.testing.assert_array_equal(res["ols"]["records"]["test"]["vector_return"],
                                  out["ols", "non-stationary"].test.vector_return)
    np.testing.assert_array_equal(res["ols"]["per_preference_median"],
                                  np.median(out["ols", "non-stationary"].test.scalar_return, axis=-1))
    assert res["ols"]["result"]["metrics"]["sum_of_medians"] == res["ols"]["sum_of_medians"]  # one schema
    assert all(2 <= c <= 4 for c in res["ols"]["solver_calls"])  # 200 / 50 calls, the 2 extrema first
    # Welch only beside the paper's numbers (Tables 5-8); the paired tests on every metric
    assert set(res["p_values"]) == {"sum_of_medians", "hypervolume"}
    for ps in res["p_values"].values():
        assert len(ps) == 21 and ours(ps) == {"ols vs tlo", "ols vs im-morl", "tlo vs im-morl"}  # 7 choose 2
        assert all(0.0 <= p <= 1.0 for p in ps.values())
    assert set(res["paired_tests"]) >= set(protocol.METRICS)
    for name, pairs in res["paired_tests"].items():
        if name in protocol.METRICS:  # every method's (prediction_error: IM-MORL's and RM-MORL's)
            assert ours(pairs) == {"im-morl vs ols", "im-morl vs tlo", "ols vs tlo"}, name
        for t in pairs.values():
            lo, hi = t["ci95"]
            assert lo <= t["mean_difference"] <= hi and 0 <= t["p_t"] <= 1 and 0 <= t["p_wilcoxon"] <= 1
    # the oracle's sums per run, on the runs' fixed or per-run preferences
    assert len(res["oracle"]["zero_shot"]) == N_SEEDS and len(res["oracle"]["adaptation"]) == N_SEEDS
    assert res["paper"]["sum_of_medians"] == {"ols": 314.2, "tlo": 295.6, "im-morl": 444.8}  # SPEC 8, Table 7
    assert "Table 7" in exp2.format_tables([res]) and "Table 8" in exp2.format_tables([res])


def test_ols_on_three_objectives():
    run = grid_conditions("sar", "ols", key=0)["stationary"]
    np.testing.assert_array_equal(run.train.weight[0, :3], np.eye(3))
    assert np.all(run.held.mask.sum(-1) >= 1)
    assert np.all(np.isfinite(run.test.vector_return))


@pytest.mark.parametrize("field, value", [
    ("ols_epsilon", -0.1), ("epsilon", -0.1), ("condition", "dynamic"), ("method", "nsga2"),
    ("relocate_fraction", 0.0), ("relocate_every", 0), ("test_preferences", 0),
    ("episodes_per_weight", 300), ("tlo_preferences", 3), ("q_init", "pessimistic"),
    ("ols_warm_start", "yes"), ("coverage_set_size", 0),
])
def test_bad_config_names_the_field(field, value):
    method = {"episodes_per_weight": "ols", "tlo_preferences": "tlo"}.get(field, "im-morl")
    kwargs = {"method": method, field: value}
    with pytest.raises(ValueError, match=field):
        C.IMMORLConfig(**kwargs)


def test_a_coverage_set_smaller_than_the_objectives_is_refused():
    env, params = immorl_jax.make("sar")
    cfg = C.IMMORLConfig(method="ols", coverage_set_size=2, layout="canonical")
    with pytest.raises(ValueError, match="coverage_set_size"):
        program.run_seeds(jax.random.split(jax.random.key(0), 2), env, params, cfg)


@pytest.mark.parametrize("kwargs, field", [
    (dict(condition="dynamic"), "condition"), (dict(methods=("ols", "moead")), "method"),
    (dict(seeds=1), "seeds"), (dict(ols_epsilon=-1.0), "ols_epsilon"), (dict(bogus=1), "bogus"),
])
def test_experiment2_bad_input_names_the_field(kwargs, field):
    args = {"condition": "stationary", **kwargs}
    with pytest.raises(ValueError, match=field):
        exp2.experiment2("dst", args.pop("condition"), **args)


def test_training_run_refuses_the_baselines():
    env, params = immorl_jax.make("dst")
    with pytest.raises(ValueError, match="method"):
        immorl_jax.experiments.run(jax.random.key(0), env, params, C.IMMORLConfig(method="ols", layout="canonical"))


@pytest.mark.slow
@pytest.mark.parametrize("condition", C.CONDITIONS)
def test_full_size_experiment2_on_rg(condition):
    # The paper's budget: 15 runs x (2,500 training + 10 x 250 test episodes).
    res = exp2.experiment2("rg", condition, seeds=15, key=0)
    for m in METHODS:
        for name in protocol.METRICS:
            assert len(res[m][name]) == 15 and np.all(np.isfinite(res[m][name]))
        assert np.shape(res[m]["per_preference_median"]) == (15, 10)
        assert np.all((np.asarray(res[m]["hypervolume"]) >= 0) & (np.asarray(res[m]["hypervolume"]) <= 1))
    assert all(2 <= c <= 10 for c in res["ols"]["solver_calls"])  # at least the two extrema


@pytest.mark.parametrize("method", ["ols", "im-morl"])
def test_one_seed_run_equals_its_row_of_the_batch(dst_runs, method):
    # The seed loop the benchmark times (program.run) computes what the batch computes.
    env, params, keys, out, _ = dst_runs
    cfg = C.preset("default", method=method, condition="non-stationary", **SMALL)
    one = jax.tree_util.tree_map(np.asarray, program.run(keys[1], env, params, cfg))
    batch = out[method, "non-stationary"]
    np.testing.assert_array_equal(one.test.preference, batch.test.preference[1])
    np.testing.assert_allclose(one.test.scalar_return, batch.test.scalar_return[1], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(one.test.moved, batch.test.moved[1])


# --- the metrics' inputs cross-checked (issue: tests that check the science)

DST_LO, DST_HI = np.array([-100.0, 0.0]), np.array([-1.0, 124.0])  # SPEC 2, by hand


def test_scalar_returns_are_w_dot_the_vector_returns(dst_runs):
    # The sum of medians uses the scalar returns, the hypervolume the mean vector returns: per
    # test preference, the mean scalar return must be w . (mean vector return).
    *_, out, _ = dst_runs
    for (m, cond), run in out.items():
        mean_scalar = run.test.scalar_return.astype(np.float64).mean(axis=-1)
        w_dot_v = np.einsum("stm,stm->st", run.test.preference, run.test.vector_return)
        np.testing.assert_allclose(mean_scalar, w_dot_v, rtol=1e-5, atol=1e-4, err_msg=f"{m} {cond}")


def test_hypervolume_and_expected_utility_recomputed_by_hand(dst_runs):
    import moocore

    env, params, _, out, _ = dst_runs
    grid = np.array([[i / 10, 1 - i / 10] for i in range(11)])  # simplex_grid(2, 10), by hand
    for (m, cond), run in out.items():
        scores = protocol.score(run.test, env.objective_bounds(params), 2)
        for s, pts in enumerate(run.test.vector_return.astype(np.float64)):
            scaled = np.clip((pts - DST_LO) / (DST_HI - DST_LO), 0.0, 1.0)
            keep = np.all(scaled > 0, axis=1)
            hv = float(moocore.hypervolume(scaled[keep], ref=[0.0, 0.0], maximise=True)) if keep.any() else 0.0
            assert scores["hypervolume"][s] == pytest.approx(hv, rel=1e-12, abs=1e-15), (m, cond, s)
            eu = np.mean([max(w @ p for p in pts) for w in grid])
            assert scores["expected_utility"][s] == pytest.approx(eu, rel=1e-12), (m, cond, s)


# A bank that training leaves sparse (2 proposals) and 10 test preferences, so the test phase
# meets every branch of Algorithm 2's bootstrap.
SPARSE = dict(SMALL, n_episodes=50, episodes_per_proposal=25, warmup_proposals=1, test_preferences=10,
              test_episodes_per_preference=20)


def test_im_morl_test_phase_bootstraps_replay_algorithm_2():
    # Replays Algorithm 2 over the test phase from the bank training left (the training alone,
    # same keys and config) and the test records: a test preference starts from its region's
    # policy, else the better (by beta) of its two neighbours', else a fresh table; after it the
    # policy is committed if its region is empty or its beta (mean / population std of its
    # episode returns, std floored at 1e-6) is higher.
    from immorl_jax.experiments import training
    from immorl_jax.rfpb import bank as rfpb_bank

    env, params = immorl_jax.make("dst")
    keys = jax.random.split(jax.random.key(11), 15)
    rfpb = rfpb_bank.RFPB(2)
    adj = np.asarray(rfpb.adjacency_array)
    branches = {"own": 0, "better neighbour": 0, "one neighbour": 0, "fresh": 0}
    for cond in C.CONDITIONS:
        cfg = C.preset("default", method="im-morl", condition=cond, **SPARSE)
        state, _ = training.run_seeds(keys, env, params, cfg)
        run = jax.tree_util.tree_map(np.asarray, program.run_seeds(keys, env, params, cfg))
        for s in range(len(keys)):
            occupied = np.asarray(state.bank.occupied[s]).copy()
            beta = np.asarray(state.bank.beta[s], np.float64).copy()
            for t in range(SPARSE["test_preferences"]):
                g = int(rfpb.region_of(run.test.preference[s, t]))
                a0, a1 = (int(x) for x in adj[g])
                if occupied[g]:
                    want, branch = g, "own"
                elif occupied[a0] and occupied[a1]:
                    want, branch = (a0 if beta[a0] >= beta[a1] else a1), "better neighbour"
                elif occupied[a0] or occupied[a1]:
                    want, branch = (a0 if occupied[a0] else a1), "one neighbour"
                else:
                    want, branch = -1, "fresh"
                assert run.test.source[s, t] == want, (cond, s, t, branch)
                branches[branch] += 1
                r = run.test.scalar_return[s, t].astype(np.float64)
                b = r.mean() / max(r.std(), 1e-6)
                if not occupied[g] or b > beta[g]:
                    occupied[g], beta[g] = True, b
            np.testing.assert_array_equal(occupied, run.held.occupied[s])
            np.testing.assert_allclose(beta[occupied], run.held.beta[s][occupied], rtol=1e-4)
    assert all(n > 0 for n in branches.values()), branches  # every branch met, so each is checked
