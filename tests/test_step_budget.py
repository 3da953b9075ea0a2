"""The budget in environment steps and the epsilon schedule (issue 40; SPEC 7's step budget;
morl-baselines' ``total_timesteps``, ``initial_epsilon``, ``epsilon_decay_steps``).

Expected values: episode lengths counted by hand on DST's canonical map, morl-baselines'
``linearly_decaying_value`` written out from its definition, and the budget's arithmetic.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax.experiments import IMMORLConfig, experiment2
from immorl_jax.learners import budget, sql

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def _three_step_policy(env):
    """A DST table whose greedy path from (0, 0) is right, down, down: the treasure of column 1
    at depth 2, three steps (Vamplew's map: column 1's treasure sits at row 2)."""
    q = np.zeros((env.n_states, 4), np.float32)
    cell = lambda r, c: r * env.cols + c  # noqa: E731  (DSTEnv.state_index)
    q[cell(0, 0), RIGHT] = 1.0
    q[cell(0, 1), DOWN] = 1.0
    q[cell(1, 1), DOWN] = 1.0
    return jnp.asarray(q)


def test_a_step_cap_cuts_the_third_episode_after_its_first_step():
    # Greedy (epsilon 0), no learning (alpha 0): every episode is right, down, down = 3 steps.
    # A cap of 7 steps: episodes of 3 and 3 finish, the third is cut after 1 step.
    env, params = immorl_jax.make("dst")
    hp = sql.SQLHyperparams(alpha=0.0, epsilon=0.0, step_cap=7)
    _, stats = sql.train(jax.random.key(0), env, params, jnp.array([0.5, 0.5]), 10, hp=hp,
                         q_init=_three_step_policy(env))
    assert np.asarray(stats.length).tolist() == [3, 3, 1] + [0] * 7
    assert np.asarray(stats.finished).tolist() == [True, True] + [False] * 8
    # the two finished episodes found column 1's treasure in 3 steps: 2 on the concave map
    # (MO-Gymnasium's deep-sea-treasure-concave-v0: 1, 2, 3, 5, 8, 16, 24, 50, 74, 124)
    np.testing.assert_allclose(np.asarray(stats.vector_return[:2]), [[-3.0, 2.0], [-3.0, 2.0]], rtol=1e-6)
    # without a cap the same table runs its 10 episodes, every one finished
    _, free = sql.train(jax.random.key(0), env, params, jnp.array([0.5, 0.5]), 10,
                        hp=sql.SQLHyperparams(alpha=0.0, epsilon=0.0), q_init=_three_step_policy(env))
    assert np.asarray(free.length).tolist() == [3] * 10 and bool(np.all(free.finished))


def _linearly_decaying_value(initial_value, decay_period, step, warmup_steps, final_value):
    # morl-baselines' morl_baselines.common.utils.linearly_decaying_value, from its definition
    steps_left = decay_period + warmup_steps - step
    bonus = (initial_value - final_value) * steps_left / decay_period
    value = final_value + bonus
    return np.clip(value, min(initial_value, final_value), max(initial_value, final_value))


@pytest.mark.parametrize("offset,steps", [(0, 0), (0, 1), (100, 150), (0, 499), (300, 200), (9000, 1)])
def test_the_schedule_is_morl_baselines_formula(offset, steps):
    hp = sql.as_float32(sql.SQLHyperparams(epsilon=0.05, initial_epsilon=1.0, epsilon_decay_steps=500.0,
                                           step_offset=offset))
    want = _linearly_decaying_value(1.0, 500, offset + steps, 0, 0.05)
    np.testing.assert_allclose(float(sql.epsilon_at(hp, jnp.int32(steps))), want, rtol=1e-6)
    # by hand: halfway through the decay epsilon is halfway between its ends
    half = sql.as_float32(sql.SQLHyperparams(epsilon=0.0, initial_epsilon=1.0, epsilon_decay_steps=500.0))
    assert float(sql.epsilon_at(half, jnp.int32(250))) == pytest.approx(0.5)


def test_no_schedule_is_a_constant_epsilon_and_a_flat_schedule_changes_nothing():
    env, params = immorl_jax.make("dst")
    w, key = jnp.array([0.3, 0.7]), jax.random.key(3)
    plain = sql.train(key, env, params, w, 40, hp=sql.SQLHyperparams(epsilon=0.3))
    # a "schedule" from 0.3 to 0.3 is epsilon 0.3 at every step: the same draws, the same run
    flat = sql.train(key, env, params, w, 40, hp=sql.SQLHyperparams(epsilon=0.3, initial_epsilon=0.3,
                                                                    epsilon_decay_steps=100.0))
    for a, b in zip(jax.tree_util.tree_leaves(plain), jax.tree_util.tree_leaves(flat)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # decaying from 1: more exploration early, so another run
    decayed = sql.train(key, env, params, w, 40, hp=sql.SQLHyperparams(epsilon=0.3, initial_epsilon=1.0,
                                                                       epsilon_decay_steps=1000.0))
    assert not np.array_equal(np.asarray(plain[1].length), np.asarray(decayed[1].length))


def test_a_budget_splits_evenly_over_segments_with_the_remainder_first():
    # N = 103 over K = 4 segments: 26, 26, 26, 25 steps, starting at steps 0, 26, 52, 78
    class Run:
        step_bucket = budget.bucket(103)

    class Numbers:
        alpha, epsilon, gamma, initial_epsilon, epsilon_decay_steps, step_budget = 0.1, 0.1, 0.99, 1.0, 0.0, 103.0

    assert Run.step_bucket == 128
    plan = budget.plan(Run, Numbers, 4, 25)
    assert plan.capped and plan.rows == 32  # ceil(128 / 4) rows hold any of the caps
    caps = [int(plan.hp_of(k).step_cap) for k in range(4)]
    offsets = [int(plan.hp_of(k).step_offset) for k in range(4)]
    assert caps == [26, 26, 26, 25] and sum(caps) == 103
    assert offsets == [0, 26, 52, 78]
    assert budget.bucket(None) == 0 and budget.bucket(1) == 1 and budget.bucket(128) == 128


@pytest.mark.parametrize("fields,match", [
    (dict(step_budget=0), "step_budget must be None"),
    (dict(step_budget=-5), "step_budget must be None"),
    (dict(step_budget=2.5), "step_budget must be None"),
    (dict(step_budget=2**25), "step_budget must be None"),
    (dict(step_budget=1000, epsilon_decay_steps=-1), "epsilon_decay_steps must be None"),
    (dict(step_budget=1000, epsilon_decay_steps=0), "epsilon_decay_steps must be None"),
    (dict(initial_epsilon=1.5), "initial_epsilon must lie in"),
    (dict(initial_epsilon=float("nan")), "initial_epsilon must be finite"),
    (dict(epsilon_decay_steps=500), "epsilon_decay_steps .* needs a step_budget"),
    (dict(step_budget=1000, condition="non-stationary"), "step_budget .* needs condition='stationary'"),
    (dict(step_budget=50), "step_budget \\(50\\) must be at least the 100 proposals"),
    (dict(step_budget=5000, warmup_budget="outside"), "step_budget needs warmup_budget='inside'"),
])
def test_bad_budget_values_are_refused_naming_the_field(fields, match):
    with pytest.raises(ValueError, match=match):
        IMMORLConfig(method="im-morl", **fields)


def test_a_step_budget_makes_ols_spend_it_unless_told_otherwise():
    # OLS's whole_budget field: "stop" (the paper's OLS) under the episode budget, "refine"
    # (the budget spent) under a step budget, unless given; replace follows the budget for a
    # value that was the old budget's default, and keeps a value given against it.
    ols = IMMORLConfig(method="ols")
    assert ols.ols_remainder == "stop"
    assert IMMORLConfig(method="ols", step_budget=5000).ols_remainder == "refine"
    given = IMMORLConfig(method="ols", step_budget=5000, ols_remainder="stop")
    assert given.ols_remainder == "stop"
    assert ols.replace(step_budget=5000).ols_remainder == "refine"
    assert ols.replace(step_budget=5000).replace(step_budget=None).ols_remainder == "stop"
    assert given.replace(step_budget=None).ols_remainder == "stop"
    assert given.replace(step_budget=6000).ols_remainder == "stop"
    assert IMMORLConfig(method="im-morl", step_budget=5000).replace(method="ols").ols_remainder == "refine"
    # the field hashes with its value: the episode budget's configs keep their hashes
    assert ols == IMMORLConfig(method="ols", ols_remainder="stop")


def test_the_coverage_set_methods_refuse_a_budget_below_their_calls():
    with pytest.raises(ValueError, match="must be at least the 10 solver calls of method='ols'"):
        IMMORLConfig(method="ols", step_budget=9)
    with pytest.raises(ValueError, match="must be at least the 10 preferences of method='tlo'"):
        IMMORLConfig(method="tlo", step_budget=9)


SMALL = dict(n_episodes=200, episodes_per_proposal=25, warmup_proposals=2, predictor_fit_steps=20,
             predictor_steps_per_sample=2, explorer_updates_per_proposal=2, explorer_batch_size=4,
             episodes_per_weight=50, tlo_preferences=4, test_preferences=2, test_episodes_per_preference=20,
             eval_episodes=2)


def test_every_learning_method_uses_exactly_its_step_budget():
    # 3 seeds of every learning method on DST at N = 3000 steps, each at its defaults: the
    # learning steps of every seed are N (OLS's ols_remainder is "refine" under a step budget,
    # which spends the calls its queue leaves; with "stop" given it ends when the queue
    # empties, below N: the last assertion)
    n = 3000
    methods = ("im-morl", "rm-morl", "ols", "tlo", "mpmoql-ols", "gpi-ls")
    out = experiment2("dst", "stationary", seeds=3, methods=methods, step_budget=n, **SMALL)
    for m in methods:
        steps = out[m]["result"]["env_steps"]["learning"]
        assert steps == [n, n, n], (m, steps)
        # each segment's episodes are counted as they finished: far fewer than N, more than 0
        episodes = out[m]["result"]["episodes"]["learning"]
        assert all(0 < e < n for e in episodes), (m, episodes)
    stopped = experiment2("dst", "stationary", seeds=3, methods=("ols",), step_budget=n, ols_remainder="stop",
                          **SMALL)
    calls = np.asarray(stopped["ols"]["solver_calls"])
    # 4 calls of 750 steps each; OLS's own rule stops after `calls` of them
    assert stopped["ols"]["result"]["env_steps"]["learning"] == (calls * (n // 4)).tolist()


def test_another_budget_in_the_same_bucket_needs_no_new_trace():
    # 3000 and 4000 steps share the bucket 4096: the second run is a call of the first's
    # program (the budget is a traced number), 5000 (bucket 8192) is a program of its own
    from immorl_jax import program_cache
    from immorl_jax.experiments import program

    traces = []
    real = program.run_method

    def counting(key, env_, params_, numbers, static):
        traces.append(static.step_bucket)
        return real(key, env_, params_, numbers, static)

    with pytest.MonkeyPatch.context() as mp, program_cache.retracing():
        mp.setattr(program, "run_method", counting)
        program.clear_cache()
        runs = [experiment2("dst", "stationary", seeds=2, methods=("im-morl",), step_budget=n, **SMALL)
                for n in (3000, 4000, 5000)]
    program.clear_cache()
    assert traces == [4096, 8192]
    assert [r["im-morl"]["result"]["env_steps"]["learning"] for r in runs] == [[3000] * 2, [4000] * 2, [5000] * 2]


def test_a_method_that_does_not_take_a_step_budget_is_refused_one():
    from immorl_jax import methods

    # every built-in method says it does; one from outside that does not say so is refused
    assert all(m.takes_step_budget for m in methods.all_methods() if m.__module__.startswith("immorl_jax."))

    class Outside(methods.Method):
        name, label = "outside-episodes-only", "Outside"

        def train(self, key, env, clk, params, run, numbers):
            raise NotImplementedError

        def start(self, env, run, params, held, w):
            raise NotImplementedError

    methods.register(Outside())
    try:
        IMMORLConfig(method="outside-episodes-only")  # the episode budget is fine
        with pytest.raises(ValueError, match="step_budget .* is not taken by method='outside-episodes-only'"):
            IMMORLConfig(method="outside-episodes-only", step_budget=5000)
    finally:
        methods.unregister("outside-episodes-only")


def test_the_equal_experience_jobs_give_every_method_one_budget_per_env():
    from immorl_jax import methods
    from immorl_jax.experiments import reproduce

    js = reproduce.equal_experience_jobs(quick=True, seeds=3, key=5)
    learners = reproduce.equal_steps_methods()
    assert set(learners) == {"im-morl", "rm-morl", "ols", "tlo", "mpmoql-ols", "gpi-ls"}  # not null
    peers = [m for m in learners if methods.get(m).role == methods.PEER]
    budgets = {"dst": 7_360, "rg": 20_700, "sar": 11_580}  # a tenth of each env's equal_steps
    assert len(js) == len(budgets) * (len(learners) + len(peers))
    for j in js:
        c = j.config
        assert c.condition == "stationary" and j.seeds == 3 and j.key == 5
        assert c.step_budget == budgets[j.env]
        assert c.ols_remainder == "refine" or c.method != "ols"  # OLS spends the whole budget
        decayed = j.label == reproduce.DECAYED_LABEL
        assert decayed == (c.epsilon_decay_steps is not None)
        if decayed:
            assert c.method in peers and (c.initial_epsilon, c.epsilon, c.epsilon_decay_steps) == (1.0, 0.1, c.step_budget)
    # only the methods and envs asked for; an override applies, a budget of its own is refused
    few = reproduce.equal_experience_jobs(envs=["dst", "rg"], methods=["im-morl", "null", "gpi-ls"], alpha=0.2)
    assert [(j.env, j.config.method, j.label) for j in few] == [
        (e, m, lab) for e in ("dst", "rg") for m, lab in (("im-morl", reproduce.EQUAL_STEPS_LABEL),
                                                         ("gpi-ls", reproduce.EQUAL_STEPS_LABEL),
                                                         ("gpi-ls", reproduce.DECAYED_LABEL))]
    assert all(j.config.alpha == 0.2 and j.config.step_budget == 10 * budgets[j.env] for j in few)
    with pytest.raises(ValueError, match="step_budget"):
        reproduce.equal_experience_jobs(step_budget=1000)


def test_the_equal_experience_table_pairs_every_row_with_im_morl():
    from immorl_jax.experiments import jobs, reproduce
    from immorl_jax.report import equal_steps

    small = {k: v for k, v in SMALL.items()}
    js = reproduce.equal_experience_jobs(quick=True, seeds=3, envs=["dst"], methods=["im-morl", "gpi-ls"], **small)
    results = jobs.run(js, progress=False)
    for r, j in zip(results, js):
        r["label"] = j.label  # as the report's loader sets it
    table = equal_steps.equal_steps_table(results).splitlines()
    assert len(table) == 2 + 3  # head, rule, IM-MORL, GPI-LS at 0.1, GPI-LS decayed
    im, flat, decayed = (row.split(" | ") for row in table[2:])
    n = f"{reproduce.equal_steps_budget('dst', quick=True):,}"
    assert im[1:5] == ["IM-MORL", "epsilon 0.1", n, n] and im[7] == "–"  # no verdict against itself
    assert 0 < int(im[5].replace(",", "")) < int(n.replace(",", ""))  # episodes: fewer than the steps
    assert flat[1:5] == ["GPI-LS", "epsilon 0.1", n, n] and decayed[1:5] == ["GPI-LS", "epsilon 1 -> 0.1", n, n]
    assert flat[7].split(" (")[0] in ("better", "worse", "equivalent", "inconclusive")
    assert equal_steps.equal_steps_table([dict(r, label="") for r in results]) is None  # the grid's runs: none
