"""Tests of RFPB (paper section 4.1, Table 1, Eq. 4 and 5, Algorithm 2; SPEC section 4).

Every expected value comes from the paper's Table 1, the SPEC, or a hand calculation written in
the comment beside it, never from running the code.
"""

import functools
import itertools
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from immorl_jax import rfpb
from immorl_jax.rfpb import HIGH as H
from immorl_jax.rfpb import LOW as L
from immorl_jax.rfpb import MEDIUM as MED

SETS = rfpb.FuzzySets()
CFG2 = rfpb.RFPB(n_objectives=2)
# Hand-derived label boundaries for Table 1: low/medium lines cross where 0.35 - w = w - 0.28,
# w = 0.315; medium/high where (0.65 - w)/0.2 = (w - 0.57)/0.18, w = 0.231/0.38 = 0.60789...
CROSS_LM, CROSS_MH = 0.315, 0.231 / 0.38


# --- membership (Table 1) ------------------------------------------------------------------


@pytest.mark.parametrize(
    "w, expected",
    [
        (0.0, (1.0, 0.0, 0.0)),  # low is a left shoulder
        (0.1, (1.0, 0.0, 0.0)),
        (0.18, (1.0, 0.0, 0.0)),
        (0.3, ((0.35 - 0.3) / 0.17, (0.3 - 0.28) / 0.17, 0.0)),
        (0.45, (0.0, 1.0, 0.0)),  # medium's peak b
        (0.5, (0.0, (0.65 - 0.5) / 0.2, 0.0)),
        (0.6, (0.0, (0.65 - 0.6) / 0.2, (0.6 - 0.57) / 0.18)),
        (0.8, (0.0, 0.0, 1.0)),  # high is a right shoulder
        (1.0, (0.0, 0.0, 1.0)),
    ],
)
def test_memberships_by_hand(w, expected):
    np.testing.assert_allclose(SETS.memberships([w])[0], expected, atol=1e-12)


def test_labels_by_hand_and_first_max_on_ties():
    # Labels from the hand-derived crossings 0.315 and 0.6079.
    np.testing.assert_array_equal(SETS.labels([0.1, 0.31, 0.32, 0.6, 0.61, 0.9]), [L, L, MED, MED, H, H])
    # Custom sets where low and medium tie exactly at w = 0.5 (both (0.25)/0.5 = 0.5): first max.
    tie = rfpb.FuzzySets(((0.0, 0.25, 0.75), (0.25, 0.75, 1.0), (0.8, 0.9, 1.0)))
    np.testing.assert_allclose(tie.memberships([0.5])[0], (0.5, 0.5, 0.0))
    assert tie.labels([0.5])[0] == L


def test_bad_fuzzy_sets_rejected():
    with pytest.raises(ValueError, match="a < b < c"):
        rfpb.FuzzySets(((0.0, 0.4, 0.35), (0.28, 0.45, 0.65), (0.57, 0.75, 1.0)))


# --- regions (SPEC 4, paper section 4.1) ---------------------------------------------------


def test_region_counts_from_spec_and_hand():
    assert len(rfpb.regions(2)) == 5  # SPEC 4
    assert len(rfpb.regions(3)) == 16  # SPEC 4
    # M=4 by hand: with L=[0,.315], M=(.315,.608], H=(.608,1] the legal multisets are LLLL (1
    # order), LLLM (4), LLLH (4), LLMM (6), LLMH (12), LMMM (4): 31.
    assert len(rfpb.regions(4)) == 31


def test_two_objective_regions_by_hand():
    # Lexicographic order of (label w1, label w2) with L=0 < M=1 < H=2.
    expected = [(L, H), (MED, MED), (MED, H), (H, L), (H, MED)]
    np.testing.assert_array_equal(rfpb.regions(2), expected)


def test_three_objective_exclusions_by_hand():
    table = {tuple(r) for r in rfpb.regions(3)}
    # LLL: at most 3 * 0.315 < 1; LHH, MMH, HHH: at least 0.315 + 0.315 + 0.608 > 1.
    for bad in [(L, L, L), (L, H, H), (MED, MED, H), (H, H, H)]:
        assert bad not in table
    for good in [(MED, MED, MED), (L, MED, H), (L, L, H), (L, MED, MED)]:
        assert good in table


def test_custom_sets_exact_single_point_region():
    # Hand-worked: low <= 0.5 (tie at 0.5 goes to low), medium (0.5, 6/7], high (6/7, 1]. For
    # M=2, (L, L) is reached only at w = (0.5, 0.5) exactly; (M, M) never (w1 > 0.5 forces
    # w2 < 0.5, i.e. low).
    tie = rfpb.FuzzySets(((0.0, 0.25, 0.75), (0.25, 0.75, 1.0), (0.8, 0.9, 1.0)))
    table = rfpb.regions(2, tie)
    np.testing.assert_array_equal(table, [(L, L), (L, MED), (L, H), (MED, L), (H, L)])
    assert int(rfpb.region_of(jnp.array([0.5, 0.5]), table, tie)) == 0


def test_centroids_are_b_values():
    np.testing.assert_allclose(rfpb.centroids(rfpb.regions(2))[0], (0.18, 0.75))  # (L, H), Table 1


def test_adjacency_two_objectives_by_hand():
    # Regions 0 (L,H) c=(.18,.75); 1 (M,M) (.45,.45); 2 (M,H) (.45,.75); 3 (H,L) (.75,.18);
    # 4 (H,M) (.75,.45). Squared distances: from 0: 1 .1629, 2 .0729, 3 .6498, 4 .4149;
    # from 1: 0 .1629, 2 .09, 3 .1629, 4 .09; from 2: 0 .0729, 1 .09, 3 .4149, 4 .18;
    # from 3: 0 .6498, 1 .1629, 2 .4149, 4 .0729; from 4: 0 .4149, 1 .09, 2 .18, 3 .0729.
    np.testing.assert_array_equal(rfpb.adjacent(rfpb.regions(2)), [(2, 1), (2, 4), (0, 1), (4, 1), (3, 1)])


def _grid(m, n=97):
    """Every point of the simplex with coordinates in multiples of 1/n (n prime: no point lands
    exactly on the crossings 63/200 and 231/380, so float32 and float64 labels agree)."""
    pts = [c + (n - sum(c),) for c in itertools.product(range(n + 1), repeat=m - 1) if sum(c) <= n]
    return np.asarray(pts, np.float64) / n


@pytest.mark.parametrize("m", [2, 3, 4])
def test_dense_grid_maps_into_table_and_region_of_agrees(m):
    table = rfpb.regions(m)
    w = _grid(m, 97 if m < 4 else 31)
    labs = SETS.labels(w)  # (N, M) numpy, float64
    rows = {tuple(r): i for i, r in enumerate(table.tolist())}
    idx = np.asarray([rows[tuple(l)] for l in labs.tolist()])  # KeyError = label outside table
    got = jax.jit(jax.vmap(lambda x: rfpb.region_of(x, table)))(jnp.asarray(w, jnp.float32))
    np.testing.assert_array_equal(np.asarray(got), idx)
    if m < 4:  # a fine grid reaches every region: the table lists no spurious tuple
        assert set(idx.tolist()) == set(range(len(table)))


_TABLES = {m: rfpb.regions(m) for m in (2, 3, 4)}
_REGION_OF = {m: jax.jit(functools.partial(rfpb.region_of, region_table=_TABLES[m])) for m in (2, 3, 4)}
_BOUNDS = [float(iv[k]) for ivs in rfpb.label_intervals(SETS) for iv in ivs for k in (0, 1)]


@settings(max_examples=300, deadline=None)
@given(st.integers(2, 4).flatmap(lambda m: st.lists(st.floats(0.0, 1.0), min_size=m, max_size=m)))
def test_any_simplex_point_has_a_legal_region(raw):
    x = np.asarray(raw, np.float64)
    if x.sum() <= 1e-3:
        x = np.full_like(x, 1.0)
    w = x / x.sum()
    m = len(w)
    labs = tuple(SETS.labels(w).tolist())
    assert labs in {tuple(r) for r in _TABLES[m].tolist()}
    g = int(_REGION_OF[m](jnp.asarray(w, jnp.float32)))
    assert 0 <= g < len(_TABLES[m])
    near_boundary = min(abs(wi - b) for wi in w for b in _BOUNDS if 0 < b < 1) < 1e-5
    if not near_boundary:  # float32 and float64 can only disagree right at a crossing
        assert tuple(_TABLES[m][g].tolist()) == labs


# --- robustness (Eq. 4) ---------------------------------------------------------------------

ALL3 = jnp.array([True, True, True])


def test_robustness_by_hand():
    r = jnp.array([1.0, 2.0, 3.0])
    std = math.sqrt(2.0 / 3.0)  # population std of 1, 2, 3
    np.testing.assert_allclose(rfpb.robustness(r, ALL3, "mean/std"), 2.0 / std, rtol=1e-6)
    np.testing.assert_allclose(rfpb.robustness(r, ALL3, "mean-std"), 2.0 - std, rtol=1e-6)
    np.testing.assert_allclose(rfpb.robustness(r, ALL3, "mean"), 2.0, rtol=1e-6)


def test_robustness_zero_std_floor():
    # SPEC 4: std floored at 1e-6, so constant returns 5 give 5 / 1e-6.
    np.testing.assert_allclose(rfpb.robustness(jnp.full((3,), 5.0), ALL3), 5.0e6, rtol=1e-5)


def test_robustness_ignores_masked_entries():
    r = jnp.array([1.0, 2.0, 3.0, 100.0])
    mask = jnp.array([True, True, True, False])
    np.testing.assert_allclose(rfpb.robustness(r, mask), 2.0 / math.sqrt(2.0 / 3.0), rtol=1e-6)


def test_unknown_metric_lists_allowed():
    with pytest.raises(ValueError, match="mean/std.*mean-std.*mean"):
        rfpb.robustness(jnp.ones(3), ALL3, "median")
    with pytest.raises(ValueError, match="robustness.*mean/std"):
        rfpb.RFPB(n_objectives=2, robustness="sharpe")


# --- bootstrap and commit (Algorithm 2) ----------------------------------------------------

S, A = 4, 4
# A preference in each M=2 region (labels by the crossings 0.315 / 0.6079 above).
W = {0: [0.1, 0.9], 1: [0.5, 0.5], 2: [0.35, 0.65], 3: [0.9, 0.1], 4: [0.65, 0.35]}


def _bank(betas):
    """M=2 bank with region k's table filled with k + 1 and ``betas`` {region: beta} occupied."""
    bank = rfpb.empty_bank(CFG2.n_regions, (S, A))
    q = jnp.arange(1.0, CFG2.n_regions + 1)[:, None, None] * jnp.ones((S, A))
    occ = np.zeros(CFG2.n_regions, bool)
    beta = np.zeros(CFG2.n_regions, np.float32)
    for k, b in betas.items():
        occ[k], beta[k] = True, b
    return bank.replace(q=q, beta=jnp.asarray(beta), occupied=jnp.asarray(occ))


def test_preferences_land_in_their_regions():
    for g, w in W.items():
        assert int(CFG2.region_of(jnp.array(w))) == g


@pytest.mark.parametrize(
    "betas, expected",
    [
        ({1: 0.1}, 1),  # own region occupied (line 3)
        ({1: 0.1, 2: 9.0, 4: 9.0}, 1),  # own region wins over more robust neighbours
        ({2: 1.0, 4: 3.0}, 4),  # both adjacent (2, 4) occupied: higher beta (line 5)
        ({2: 3.0, 4: 1.0}, 2),
        ({2: 2.0, 4: 2.0}, 2),  # beta tie: the first adjacent region
        ({4: -5.0}, 4),  # exactly one adjacent occupied (line 9)
        ({2: -5.0}, 2),
        ({3: 99.0}, -1),  # only a non-adjacent region: arbitrary (zero) Q (line 7)
        ({}, -1),
    ],
)
def test_bootstrap_branches(betas, expected):
    q, source = rfpb.bootstrap(CFG2, _bank(betas), jnp.array(W[1]))  # region 1, adjacent (2, 4)
    assert int(source) == expected
    np.testing.assert_array_equal(q, np.full((S, A), expected + 1.0 if expected >= 0 else 0.0))


def test_commit_branches():
    bank = rfpb.empty_bank(CFG2.n_regions, (S, A))
    w = jnp.array(W[0])
    bank = rfpb.commit(CFG2, bank, w, jnp.full((S, A), 7.0), 2.0)  # empty region: stored
    np.testing.assert_array_equal(bank.occupied, [True, False, False, False, False])
    assert float(bank.beta[0]) == 2.0 and float(bank.q[0, 0, 0]) == 7.0
    assert float(jnp.abs(bank.q[1:]).sum()) == 0.0  # other regions untouched
    kept = rfpb.commit(CFG2, bank, w, jnp.full((S, A), 8.0), 2.0)  # equal beta: incumbent stays
    assert float(kept.q[0, 0, 0]) == 7.0 and float(kept.beta[0]) == 2.0
    kept = rfpb.commit(CFG2, bank, w, jnp.full((S, A), 8.0), 1.0)  # worse: incumbent stays
    assert float(kept.q[0, 0, 0]) == 7.0 and float(kept.beta[0]) == 2.0
    better = rfpb.commit(CFG2, bank, w, jnp.full((S, A), 9.0), 2.5)  # strictly better: replaced
    assert float(better.q[0, 0, 0]) == 9.0 and float(better.beta[0]) == 2.5


def test_vector_q_tables():
    cfg = rfpb.RFPB(n_objectives=3)
    bank = rfpb.empty_bank(cfg.n_regions, (S, A, 3))
    w = jnp.array([0.2, 0.3, 0.5])
    bank = rfpb.commit(cfg, bank, w, jnp.ones((S, A, 3)), 1.0)
    q, source = rfpb.bootstrap(cfg, bank, w)
    assert q.shape == (S, A, 3) and int(source) == int(cfg.region_of(w))
    np.testing.assert_array_equal(q, 1.0)


def test_compiles_once_and_batches():
    # (the name must not contain "vmap.": chex reads "<test>.<locals>.boot" as a vmapped fn)
    chex.clear_trace_counter()

    @functools.partial(jax.jit, static_argnums=0)
    @chex.assert_max_traces(n=1)
    def boot(cfg, bank, w):
        return rfpb.bootstrap(cfg, bank, w)

    @functools.partial(jax.jit, static_argnums=0)
    @chex.assert_max_traces(n=1)
    def com(cfg, bank, w, q, beta):
        return rfpb.commit(cfg, bank, w, q, beta)

    banks = [_bank({}), _bank({2: 1.0, 4: 3.0}), _bank({1: 0.5})]
    for bank, w in zip(banks, [W[1], W[3], W[1]]):
        boot(CFG2, bank, jnp.array(w))
        com(CFG2, bank, jnp.array(w), jnp.ones((S, A)), jnp.float32(1.0))
    # vmap over a batch of banks and preferences matches the one-at-a-time results.
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *banks)
    ws = jnp.array([W[1], W[1], W[1]])
    q, source = jax.vmap(lambda b, w: rfpb.bootstrap(CFG2, b, w))(stacked, ws)
    np.testing.assert_array_equal(source, [-1, 4, 1])  # none; both adjacent (beta 3 > 1); own
    np.testing.assert_array_equal(q[:, 0, 0], [0.0, 5.0, 2.0])
    betas = jnp.array([1.0, 1.0, 0.25])
    out = jax.vmap(lambda b, w, be: rfpb.commit(CFG2, b, w, jnp.full((S, A), 9.0), be))(stacked, ws, betas)
    # region 1: stored in the empty banks 0 and 1; bank 2 holds beta 0.5 > 0.25 and keeps it.
    np.testing.assert_array_equal(out.q[:, 1, 0, 0], [9.0, 9.0, 2.0])
    np.testing.assert_array_equal(out.occupied[:, 1], [True, True, True])


def test_bad_preferences_rejected():
    bank = rfpb.empty_bank(CFG2.n_regions, (S, A))
    with pytest.raises(ValueError, match="w must sum to 1"):
        rfpb.bootstrap(CFG2, bank, jnp.array([0.5, 0.6]))
    with pytest.raises(ValueError, match="w must have 2 entries"):
        rfpb.bootstrap(CFG2, bank, jnp.array([1.0]))
    with pytest.raises(ValueError, match="w_prev must sum to 1"):
        rfpb.commit(CFG2, bank, jnp.array([0.2, 0.2]), jnp.zeros((S, A)), 1.0)
    with pytest.raises(ValueError, match="w_prev must have 2 entries"):
        rfpb.commit(CFG2, bank, jnp.array([0.2, 0.3, 0.5]), jnp.zeros((S, A)), 1.0)
    with pytest.raises(ValueError, match="n_objectives"):
        rfpb.RFPB(n_objectives=1)


def test_scaled_beta_and_replacements_by_hand():
    # SPEC 4: returns scaled to [0, 1] by the preference's bounds, then mean / std with the
    # scaled floor. Returns 10 and 30 within bounds (0, 40): scaled 0.25, 0.75; mean 0.5,
    # population std 0.25, beta 2. A constant return: std 0 -> the floor, beta = mean / 0.05.
    scaled = rfpb.scale_returns(jnp.array([10.0, 30.0]), (0.0, 40.0))
    np.testing.assert_allclose(scaled, [0.25, 0.75])
    both = jnp.ones(2, bool)
    np.testing.assert_allclose(rfpb.robustness(scaled, both, "mean/std", rfpb.SCALED_STD_FLOOR), 2.0, rtol=1e-6)
    flat = rfpb.scale_returns(jnp.array([20.0, 20.0]), (0.0, 40.0))
    np.testing.assert_allclose(rfpb.robustness(flat, both, "mean/std", rfpb.SCALED_STD_FLOOR), 0.5 / 0.05, rtol=1e-6)
    # out of bounds clips; the raw Eq. 4's negative mean stays negative, scaled it cannot
    np.testing.assert_allclose(rfpb.scale_returns(jnp.array([-5.0, 45.0]), (0.0, 40.0)), [0.0, 1.0])
    # replaces: an empty region is filled, not replaced; an occupied one is replaced only by a
    # strictly higher beta
    bank = rfpb.empty_bank(CFG2.n_regions, (S, A))
    w = jnp.array([0.5, 0.5])
    assert not bool(rfpb.replaces(CFG2, bank, w, 1.0))
    bank = rfpb.commit(CFG2, bank, w, jnp.zeros((S, A)), 1.0)
    assert bool(rfpb.replaces(CFG2, bank, w, 2.0))
    assert not bool(rfpb.replaces(CFG2, bank, w, 1.0)) and not bool(rfpb.replaces(CFG2, bank, w, 0.5))
