"""GPI over a coverage set and GPI-LS's weight selection (``baselines.gpi``; Barreto et al. 2017,
Theorem 1; Alegre et al. 2023, section 4.1), the RANDOM remainder of the OLS loop, and the batch
of rollouts they run (``sql.make_rollouts``).

Expected values are hand-computed (worked in the comments) or, for the loop, the discounted DST
front of SPEC 9 through test_ols's value iteration (written there from SPEC 2, independent of
immorl_jax.envs).
"""

import immorl_jax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from immorl_jax.baselines import coverage_set, gpi, ols
from immorl_jax.learners import sql
from test_ols import CONVEX, as_set, discounted_ccs, dst_value_iteration, make_cs


def test_gpi_table_by_hand():
    # One state, two actions, two tables. At w = (0.5, 0.5): action 0 scores 0.5 (table 0's
    # (1, 0)) against 0 (table 1's (0, 0)); action 1 scores 0 against 1 (table 1's (0, 2)). So
    # GPI's table is [(1, 0), (0, 2)] and its greedy action is 1, which neither table alone
    # would pick with a higher value: table 0's best is action 0 at 0.5.
    q = jnp.array([[[[1.0, 0.0], [0.0, 0.0]]], [[[0.0, 0.0], [0.0, 2.0]]]])  # (K=2, S=1, A=2, M=2)
    table = gpi.gpi_table(q, jnp.array([True, True]), jnp.array([0.5, 0.5]))
    np.testing.assert_array_equal(np.asarray(table), [[[1.0, 0.0], [0.0, 2.0]]])
    # An empty slot takes no part: with table 1 masked out GPI is table 0.
    np.testing.assert_array_equal(np.asarray(gpi.gpi_table(q, jnp.array([True, False]), jnp.array([0.5, 0.5]))),
                                  np.asarray(q[0]))
    np.testing.assert_array_equal(np.asarray(gpi.gpi_table(q, jnp.array([False, False]), jnp.array([0.5, 0.5]))), 0.0)


def test_gpi_table_picks_the_best_member_at_every_state_and_action():
    rng = np.random.default_rng(0)
    q = jnp.asarray(rng.normal(size=(4, 5, 3, 2)).astype(np.float32))
    mask = jnp.array([True, False, True, True])
    w = jnp.array([0.3, 0.7])
    table = np.asarray(gpi.gpi_table(q, mask, w))
    scal = np.einsum("ksam,m->ksa", np.asarray(q), np.asarray(w))
    scal[~np.asarray(mask)] = -np.inf
    # w . GPI's entry is the max over the filled tables (Barreto et al. 2017, Eq. 10)
    np.testing.assert_allclose(table @ np.asarray(w), scal.max(axis=0), rtol=1e-6)
    assert np.all(np.isin(table[..., 0], np.asarray(q)[np.asarray(mask), ..., 0]))


def test_distinct_drops_repeated_corners():
    w = jnp.array([[1.0, 0.0], [0.5, 0.5], [1.0, 0.0], [0.5, 0.5 + 1e-7], [0.0, 1.0]])
    valid = jnp.array([True, True, True, True, False])
    assert np.asarray(gpi.distinct(w, valid)).tolist() == [True, True, False, False, False]


def test_gpi_ls_priority_by_hand():
    # Set {(4, 0), (0, 4)}: V_S = 4 at the one-hot weights, 2 at (0.5, 0.5). GPI measured
    # (4, 0), (0, 4) and (3, 3) at those corners. At (0.5, 0.5) the best measured GPI value is
    # 0.5 * 3 + 0.5 * 3 = 3, one above the set's 2; at (1, 0) it is 4 (from (4, 0)): no gain.
    cs = make_cs([[4, 0], [0, 4]], capacity=4)
    found = gpi.Corners(weight=jnp.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [0.0, 0.0]]),
                        valid=jnp.array([True, True, True, False]),
                        value=jnp.array([[4.0, 0.0], [0.0, 4.0], [3.0, 3.0], [99.0, 99.0]]), steps=jnp.ones(4, jnp.int32))
    got = np.asarray(gpi.priority(found, cs))
    np.testing.assert_allclose(got[:3], [0.0, 0.0, 1.0])
    assert got[3] == -np.inf  # not a corner (and its value takes no part above)


def exact_rollouts(values):
    """A stand-in for ``sql.make_rollouts``: the "GPI policy" at each weight is the w-optimal
    DST policy (test_ols's value iteration), its value as one episode's return."""
    def rollouts(keys, params, w, q, hp):
        vi = lambda ws: np.stack([dst_value_iteration(x, values) for x in ws])  # noqa: E731
        v = jax.pure_callback(vi, jax.ShapeDtypeStruct(w.shape, jnp.float32), w)
        return q, sql.EpisodeStats(vector_return=v[:, None, :], scalar_return=jnp.sum(v * w, -1)[:, None],
                                   length=jnp.ones((w.shape[0], 1), jnp.int32),
                                   finished=jnp.ones((w.shape[0], 1), bool))
    return rollouts


def test_gpi_ls_with_an_exact_gpi_finds_the_dst_convex_coverage_set():
    # With the w-optimal value as "GPI's" at every corner, GPI-LS's priority is the true gain
    # V*(w) - V_S(w) (Alegre et al. 2023, Eq. 5), so GPI-LS stops where no corner gains and
    # holds the convex coverage set, as OLS does (test_ols).
    def solve(key, it, w, cs, carry, refine):
        value = jax.pure_callback(lambda w_: dst_value_iteration(w_, CONVEX), jax.ShapeDtypeStruct((2,), jnp.float32),
                                  w)
        return jnp.zeros((1, 1, 2)), value, carry, jnp.int32(0)

    cs0 = coverage_set.empty(12, (1, 1, 2), 2)  # stand-in vector tables: one state, one action
    choose = gpi.gpi_ls_select(exact_rollouts(CONVEX), 24)
    state, _, rec = jax.jit(lambda k: ols.ols(k, solve, cs0, 30, 1e-3, jnp.int32(0), choose=choose))(jax.random.key(0))
    found = np.asarray(state.cs.value)[np.asarray(state.cs.mask)]
    assert as_set(found, 3) == as_set(discounted_ccs(CONVEX), 3)
    active = np.asarray(rec.active)
    assert active[:2].all() and not active.all()  # the extrema, then until no corner gains
    # every active call after the extrema measured its corners (one GPI policy at each)
    assert (np.asarray(rec.evaluated)[2:][active[2:]] >= 1).all() and (np.asarray(rec.evaluated)[:2] == 0).all()


def test_the_random_remainder_spends_the_budget_at_weights_of_the_simplex():
    # The concave canonical DST front has 2 supported points: OLS's queue empties after the
    # extrema and their one corner (test_ols). With RANDOM the other 5 calls solve uniform
    # random weights, each a solved weight of its own, and the set keeps the same two points.
    def solve(key, it, w, cs, carry, refine):
        value = jax.pure_callback(lambda w_: dst_value_iteration(w_, (1, 2, 3, 5, 8, 16, 24, 50, 74, 124)),
                                  jax.ShapeDtypeStruct((2,), jnp.float32), w)
        return jnp.zeros((1,)), value, carry, jnp.int32(0)

    cs0 = coverage_set.empty(6, (1,), 2)
    state, _, rec = jax.jit(lambda k: ols.ols(k, solve, cs0, 8, 1e-3, jnp.int32(0), remainder=ols.RANDOM))(
        jax.random.key(3))
    rand = np.asarray(rec.random)
    assert rand.tolist() == [False] * 3 + [True] * 5
    assert np.asarray(rec.active).tolist() == [True] * 3 + [False] * 5
    w = np.asarray(rec.weight)[rand]
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-6)
    assert (w >= 0).all() and len({tuple(x) for x in w.round(6)}) == 5  # five different draws
    assert np.asarray(state.solved_mask).all()
    assert int(np.asarray(state.cs.mask).sum()) == 2
    with pytest.raises(ValueError, match="ols_remainder"):
        ols.ols(jax.random.key(0), solve, cs0, 8, 1e-3, jnp.int32(0), remainder="again")


def test_a_batch_of_rollouts_equals_one_rollout_per_agent_under_vmap():
    # make_rollouts' vmap rule folds the seeds into its agents: each agent's numbers must be
    # those of make_rollout on its own (same key, layout, weight and table), bit for bit.
    env, params = immorl_jax.make("dst")
    seeds, n = 3, 4
    keys = jax.random.split(jax.random.key(5), seeds * n).reshape(seeds, n)
    w = jax.random.dirichlet(jax.random.key(1), jnp.ones(2), (seeds, n))
    q = jax.random.normal(jax.random.key(2), (seeds, n, env.n_states, env.n_actions, 2))
    hp = sql.SQLHyperparams(alpha=0.1, epsilon=0.2, gamma=0.99)
    many = sql.make_rollouts(env, 3)
    one = sql.make_rollout(env, 3)
    q_many, s_many = jax.jit(jax.vmap(lambda k, w_, q_: many(k, params, w_, q_, hp)))(keys, w, q)
    q_one, s_one = jax.jit(jax.vmap(jax.vmap(lambda k, w_, q_: one(k, params, w_, q_, hp))))(keys, w, q)
    np.testing.assert_array_equal(np.asarray(q_many), np.asarray(q_one))
    np.testing.assert_array_equal(np.asarray(s_many.vector_return), np.asarray(s_one.vector_return))
    np.testing.assert_array_equal(np.asarray(s_many.length), np.asarray(s_one.length))
    # and unbatched, one seed's agents
    q0, s0 = jax.jit(lambda k, w_, q_: many(k, params, w_, q_, hp))(keys[0], w[0], q[0])
    np.testing.assert_array_equal(np.asarray(s0.vector_return), np.asarray(s_one.vector_return[0]))


# ------------------------------------------------------------ the two methods, in the suite's grid
PEERS = ("mpmoql-ols", "gpi-ls")


@pytest.mark.parametrize("env_name", ["dst", "rg", "sar"])
@pytest.mark.parametrize("method", PEERS)
def test_the_peers_spend_their_whole_budget_and_count_their_rollouts(env_name, method):
    from immorl_jax import methods
    from immorl_jax.experiments import config as C
    from test_experiment2 import SMALL, grid_conditions

    env, _ = immorl_jax.make(env_name)
    m = env.n_objectives
    calls = SMALL["n_episodes"] // SMALL["episodes_per_weight"]  # 200 / 50 = 4
    run = C.preset("default", method=method, **SMALL).static
    for condition, out in grid_conditions(env_name, method, key=7).items():
        active, rand, evaluated = (np.asarray(getattr(out.train, f)) for f in ("active", "random", "evaluated"))
        assert active.shape == (3, calls)
        assert active[:, :m].all()  # the one-hot weights first
        assert (active ^ rand).all(), condition  # every call trains: a corner, or a random weight
        if method == "gpi-ls":  # after the extrema it measured GPI at a corner at least (a one-hot one)
            assert (evaluated[:, m:] >= 1).all() and (evaluated[:, :m] == 0).all()
        else:
            assert (evaluated == 0).all()
        used = methods.get(method).experience(run, out.train)
        # 4 calls x 50 episodes: the whole budget; 2 greedy rollouts per trained policy and per
        # measured corner
        assert used["learning"].tolist() == [SMALL["n_episodes"]] * 3
        assert used["evaluation"].tolist() == ((calls + evaluated.sum(axis=1)) * SMALL["eval_episodes"]).tolist()
        assert np.isfinite(np.asarray(out.test.zero_shot)).all() and np.isfinite(np.asarray(out.test.adapted)).all()


@pytest.mark.parametrize("method", PEERS)
def test_the_zero_shot_policy_is_gpi_over_the_set(method):
    # DST is deterministic on a fixed layout: the recorded zero-shot value of each test
    # preference is one greedy rollout of GPI's table over the held set (Barreto et al. 2017),
    # computed here from the held tables.
    from test_experiment2 import grid_conditions

    env, params = immorl_jax.make("dst", layout="canonical")
    out = grid_conditions("dst", method, key=7)["stationary"]
    held, test = out.held, out.test
    for seed in range(3):
        for t in range(np.shape(test.preference)[1]):
            w = jnp.asarray(test.preference[seed, t])
            table = gpi.gpi_table(jnp.asarray(held.q[seed]), jnp.asarray(held.mask[seed]), w)
            layout = params.replace(obj_pos=jnp.asarray(test.layout[seed, t]))
            _, stats = sql.rollout(jax.random.key(0), env, layout, w, table, sql.greedy_hyperparams(), 1)
            assert float(stats.scalar_return[0]) == pytest.approx(float(test.zero_shot[seed, t]), abs=1e-4), (seed, t)


# ------------------------------------------------------------ GPI over IM-MORL's region bank
def test_im_morl_can_start_a_test_preference_from_gpi_over_its_bank():
    # bank_start="gpi": the start table is GPI over the occupied regions' vector tables; the
    # default ("region") is Algorithm 2's bootstrap, the region's own policy
    from immorl_jax import methods
    from immorl_jax.experiments import config as C
    from immorl_jax.experiments import program
    from immorl_jax.methods import immorl
    from immorl_jax.rfpb import bank as rfpb_bank

    env, params = immorl_jax.make("dst")
    rng = np.random.default_rng(1)
    n_regions = immorl.bank_config(2, C.preset("default", method="im-morl").static.own).n_regions
    bank = rfpb_bank.RegionBank(
        q=jnp.asarray(rng.normal(size=(n_regions, env.n_states, env.n_actions, 2)).astype(np.float32)),
        beta=jnp.ones(n_regions), occupied=jnp.arange(n_regions) % 2 == 0)
    m = methods.get("im-morl")
    w = jnp.array([0.3, 0.7])
    def run_of(**changes):  # the RunStatic a compiled run hands the method (its traced choices filled in)
        cfg = C.preset("default", method="im-morl", q_kind="vector", **changes)
        return cfg.static.traced(program.traced_numbers(cfg).choices)

    gpi_run, region_run = run_of(bank_start="gpi"), run_of()
    q_gpi, s_gpi = m.start(env, gpi_run, params, bank, w)
    q_region, s_region = m.start(env, region_run, params, bank, w)
    np.testing.assert_array_equal(np.asarray(q_gpi), np.asarray(gpi.gpi_table(bank.q, bank.occupied, w)))
    assert int(s_gpi) == int(s_region) >= 0  # the region Algorithm 2 starts from, either way
    np.testing.assert_array_equal(np.asarray(q_region), np.asarray(bank.q[int(s_region)]))
    # an empty bank: a fresh table, as Algorithm 2's
    empty = bank.replace(occupied=jnp.zeros(n_regions, bool))
    np.testing.assert_array_equal(np.asarray(m.start(env, gpi_run, params, empty, w)[0]),
                                  np.asarray(m.start(env, region_run, params, empty, w)[0]))


def test_gpi_over_the_bank_needs_vector_tables_and_the_bootstrap():
    from immorl_jax.experiments import config as C

    with pytest.raises(ValueError, match="bank_start='gpi' needs q_kind='vector'"):
        C.preset("default", method="im-morl", bank_start="gpi")  # the default tables are scalar
    with pytest.raises(ValueError, match="bootstrap=True"):
        C.preset("default", method="rm-morl", q_kind="vector", bank_start="gpi", bootstrap=False)
    with pytest.raises(ValueError, match="bank_start"):
        C.preset("default", method="im-morl", bank_start="nearest")
