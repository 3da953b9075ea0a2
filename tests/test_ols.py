"""OLS in JAX (Roijers et al. 2014; SPEC 6): corners, the optimistic improvement bound, the pop
order, the acceptance rule, and the whole loop with an exact solver on DST.

Expected values are hand-computed (worked in the comments), come from the numpy
``corner_weights`` (itself checked by hand in test_ols_corners.py), or, for DST, from the
discounted front of SPEC 9 and a value iteration written here on Vamplew's map.
"""

import immorl_jax  # noqa: F401
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from immorl_jax.baselines import coverage_set, ols


def as_set(w, digits=4):
    return {tuple(np.round(np.asarray(r, np.float64), digits) + 0.0) for r in np.asarray(w)}


def make_cs(values, capacity=6):
    values = np.asarray(values, np.float32)
    n, m = values.shape
    v = np.zeros((capacity, m), np.float32)
    v[:n] = values
    return coverage_set.CoverageSet(
        q=jnp.arange(capacity, dtype=jnp.float32)[:, None],  # slot i's "table" is [i]
        value=jnp.asarray(v), weight=jnp.zeros((capacity, m)), mask=jnp.arange(capacity) < n,
    )


def jax_corners(values, capacity=6):
    cs = make_cs(values, capacity)
    w, valid = ols.corners(cs.value, cs.mask)
    return as_set(np.asarray(w)[np.asarray(valid)])


def test_corners_by_hand_in_two_and_three_objectives():
    # max(4 w1, 4 w2, 3): 4 w1 = 3 at w1 = 0.75, 4 (1 - w1) = 3 at w1 = 0.25.
    assert jax_corners([[4, 0], [0, 4], [3, 3]]) == {(0, 1), (0.25, 0.75), (0.75, 0.25), (1, 0)}
    third = round(1 / 3, 4)
    want = {(1, 0, 0), (0, 1, 0), (0, 0, 1), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5), (third, third, third)}
    assert jax_corners(np.eye(3)) == want
    assert jax_corners(np.vstack([np.eye(3), [0.5, 0.5, 0.5]])) == want - {(third, third, third)}


@pytest.mark.parametrize("m", [2, 3])
def test_corners_match_the_numpy_helper_on_random_sets(m):
    rng = np.random.default_rng(m)
    for n in range(1, 6):
        values = rng.uniform(-5, 5, (n, m)).round(2)
        assert jax_corners(values) == as_set(ols.corner_weights(values))


def test_improvement_bound_by_hand():
    # Solved e1, e2 (set value 4 at both) and (0.5, 0.5) (set value 2.8, from (3, 2.6)).
    # The LP  max c.v  s.t. v1 <= 4, v2 <= 4, 0.5 v1 + 0.5 v2 <= 2.8  has vertices
    # (4, 1.6) and (1.6, 4). At c = (0.25, 0.75): max(1 + 1.2, 0.4 + 3) = 3.4.
    solved = jnp.array([[1, 0], [0, 1], [0.5, 0.5], [0, 0]], jnp.float32)
    b = jnp.array([4, 4, 2.8, 0], jnp.float32)
    mask = jnp.array([True, True, True, False])
    got = ols.improvement_bound(jnp.array([[0.25, 0.75], [1.0, 0.0]]), solved, b, mask)
    np.testing.assert_allclose(got, [3.4, 4.0], rtol=1e-5)
    # With only the extrema solved, the bound at (0.5, 0.5) is 0.5 * 4 + 0.5 * 4.
    got = ols.improvement_bound(jnp.array([[0.5, 0.5]]), solved, b, jnp.array([True, True, False, False]))
    np.testing.assert_allclose(got, [4.0], rtol=1e-6)


def state_of(values, solved):
    solved = np.asarray(solved, np.float32)
    n_iter = 8
    sw = np.zeros((n_iter, solved.shape[1]), np.float32)
    sw[: len(solved)] = solved
    return ols.OLSState(cs=make_cs(values), solved_w=jnp.asarray(sw),
                        solved_mask=jnp.arange(n_iter) < len(solved), done=jnp.asarray(False))


def test_the_extrema_come_first_with_infinite_priority():
    st = state_of([[4, 0]], [[1, 0]])
    w, prio, go = ols.select(st, jnp.int32(1), 0.0)
    np.testing.assert_array_equal(w, [0, 1])
    assert np.isinf(prio) and bool(go)


def test_the_corner_with_the_largest_bound_is_popped():
    # Set {(4,0), (0,4), (3,2.6)}; solved e1, e2, (0.5,0.5). Corners: c1 = (7/22, 15/22)
    # where 4 w2 = 3 w1 + 2.6 w2, and c2 = (13/18, 5/18) where 4 w1 = 3 w1 + 2.6 w2.
    # Bounds (vertices (4,1.6), (1.6,4)): c1 -> 3.23636, V_S(c1) = 4 * 15/22 = 2.72727,
    # gap 0.50909; c2 -> 3.33333, V_S(c2) = 4 * 13/18 = 2.88889, gap 0.44444. c1 first.
    st = state_of([[4, 0], [0, 4], [3, 2.6]], [[1, 0], [0, 1], [0.5, 0.5]])
    w, prio, go = ols.select(st, jnp.int32(3), 0.0)
    np.testing.assert_allclose(w, [7 / 22, 15 / 22], atol=1e-5)
    np.testing.assert_allclose(prio, 3.236364 - 2.727273, atol=1e-4)
    assert bool(go)
    # Once c1 is solved (and changed nothing), c2 comes next.
    st2 = state_of([[4, 0], [0, 4], [3, 2.6]], [[1, 0], [0, 1], [0.5, 0.5], [7 / 22, 15 / 22]])
    w, prio, _ = ols.select(st2, jnp.int32(4), 0.0)
    np.testing.assert_allclose(w, [13 / 18, 5 / 18], atol=1e-5)
    # The queue is empty when no gap exceeds epsilon.
    assert not bool(ols.select(st, jnp.int32(3), 0.6)[2])


def test_a_policy_joins_only_when_it_improves_by_more_than_epsilon():
    cs = make_cs([[4, 0], [0, 4], [2.5, 2.5]])
    w = jnp.array([0.5, 0.5])
    new, added, full, gain = ols.add(cs, w, jnp.array([9.0]), jnp.array([3.0, 3.0]), 0.4)
    np.testing.assert_allclose(gain, 0.5)
    assert bool(added) and not bool(full)
    # (2.5, 2.5) is on the surface at no corner of {(4,0), (0,4), (3,3)}: pruned.
    assert as_set(np.asarray(new.value)[np.asarray(new.mask)]) == {(4, 0), (0, 4), (3, 3)}
    assert float(new.q[np.asarray(new.value)[:, 0].tolist().index(3.0)][0]) == 9.0
    _, added, _, _ = ols.add(cs, w, jnp.array([9.0]), jnp.array([3.0, 3.0]), 0.5)
    assert not bool(added)  # a gain of exactly epsilon is not enough


def test_a_pareto_dominated_vector_leaves_the_set():
    # (0, 0, -49) improves w = (0, 0, 1) from -50 to -49. It ties with (0, 0, -53) at
    # w = (0, 1, 0), a corner where both score 0, but dominates it: (0, 0, -53) goes.
    cs = make_cs([[3, 0, -50], [0, 0, -53]])
    new, added, _, _ = ols.add(cs, jnp.array([0.0, 0.0, 1.0]), jnp.array([1.0]), jnp.array([0.0, 0.0, -49.0]), 0.0)
    assert bool(added)
    assert as_set(np.asarray(new.value)[np.asarray(new.mask)]) == {(3, 0, -50), (0, 0, -49)}


def test_the_linear_support_rule_adds_as_morl_baselines_add_solution():
    # morl-baselines' LinearSupport.add_solution, by hand, over the solved weights (1, 0) and
    # (0, 1), where A = (1, 0) and B = (0, 1) are the set's best, and the newcomer's weight:
    solved_w, solved = jnp.array([[1.0, 0.0], [0.0, 1.0]]), jnp.array([True, True])
    cs = make_cs([[1, 0], [0, 1]])

    def add(value, w):
        new, added, full, _ = ols.add_linear_support(cs, jnp.array(w), jnp.array([9.0]), jnp.array(value),
                                                     solved_w, solved)
        mask = np.asarray(new.mask)
        return bool(added), as_set(np.asarray(new.value)[mask]), sorted(np.asarray(new.q)[mask, 0].tolist())

    # a tie with B at (0, 1): it joins, and B, best nowhere the newcomer is below it, leaves
    # (OLS's own rule keeps B: no gain above epsilon)
    assert add([0.0, 1.0], [0.0, 1.0]) == (True, {(1, 0), (0, 1)}, [0.0, 9.0])
    assert not bool(ols.add(cs, jnp.array([0.0, 1.0]), jnp.array([9.0]), jnp.array([0.0, 1.0]), 0.0)[1])
    # (0.4, 0.4) scores 0.4 at every one of (1, 0), (0, 1), (0.5, 0.5), below 1, 1, 0.5: refused
    assert add([0.4, 0.4], [0.5, 0.5]) == (False, {(1, 0), (0, 1)}, [0.0, 1.0])
    # (0.6, 0.6) beats 0.5 at (0.5, 0.5); A and B stay, each strictly above it where best
    assert add([0.6, 0.6], [0.5, 0.5]) == (True, {(1, 0), (0, 1), (0.6, 0.6)}, [0.0, 1.0, 9.0])
    # (1, 1) ties A at (1, 0) and B at (0, 1): both leave
    assert add([1.0, 1.0], [0.5, 0.5]) == (True, {(1, 1)}, [9.0])


def test_an_unknown_add_rule_is_refused_naming_the_field_and_the_rules():
    with pytest.raises(ValueError, match="add_rule") as err:
        ols.ols(jax.random.PRNGKey(0), None, make_cs([[1, 0]]), 1, 0.01, None, add_rule="roijers")
    assert all(rule in str(err.value) for rule in ols.ADD_RULES)


def test_a_full_set_refuses_a_newcomer():
    cs = make_cs([[4, 0], [0, 4]], capacity=2)
    new, added, full, _ = ols.add(cs, jnp.array([0.5, 0.5]), jnp.array([9.0]), jnp.array([3.0, 3.0]), 0.0)
    assert bool(full) and not bool(added)
    assert as_set(np.asarray(new.value)[np.asarray(new.mask)]) == {(4, 0), (0, 4)}


# ----------------------------------------------------------- the loop with an exact solver
GAMMA = 0.99
DEPTHS = (1, 2, 3, 4, 4, 4, 7, 7, 9, 10)  # SPEC 2, Vamplew's map: treasure i at depth DEPTHS[i] of column i
CONCAVE = (1, 2, 3, 5, 8, 16, 24, 50, 74, 124)  # the canonical map (SPEC 2)
CONVEX = (0.7, 8.2, 11.5, 14.0, 15.1, 16.1, 19.6, 20.3, 22.4, 23.7)  # SPEC 2's convex-value variant
ROWS, COLS = 11, 10


def dst_value_iteration(w, values):
    """The discounted value vector [time, treasure] from (0, 0) of the w-optimal DST policy.

    Written here from SPEC 2's description of the map, independent of immorl_jax.envs.
    """
    w = np.asarray(w, np.float64)
    rock = np.zeros((ROWS, COLS), bool)
    for c, d in enumerate(DEPTHS):
        rock[d + 1:, c] = True
    cells = [(r, c) for r in range(ROWS) for c in range(COLS) if not rock[r, c]]
    idx = {cell: i for i, cell in enumerate(cells)}

    def step(r, c, a):
        dr, dc = ((-1, 0), (1, 0), (0, -1), (0, 1))[a]
        nr, nc = r + dr, c + dc
        if not (0 <= nr < ROWS and 0 <= nc < COLS) or rock[nr, nc]:
            nr, nc = r, c
        treasure = values[nc] if nr == DEPTHS[nc] else 0
        return (nr, nc), np.array([-1.0, treasure]), treasure > 0

    trans = {(cell, a): step(*cell, a) for cell in cells for a in range(4)}
    v = np.zeros(len(cells))
    for _ in range(2000):
        new = np.array([max(w @ trans[cell, a][1] + (0 if trans[cell, a][2] else GAMMA * v[idx[trans[cell, a][0]]])
                            for a in range(4)) for cell in cells])
        if np.max(np.abs(new - v)) < 1e-10:
            break
        v = new
    policy = {cell: int(np.argmax([w @ trans[cell, a][1] + (0 if trans[cell, a][2] else GAMMA * v[idx[trans[cell, a][0]]])
                                   for a in range(4)])) for cell in cells}
    # Follow the deterministic greedy policy from the start, discounting the vector rewards.
    cell, value, disc = (0, 0), np.zeros(2), 1.0
    for _ in range(200):
        cell, r, done = trans[cell, policy[cell]]
        value += disc * r
        disc *= GAMMA
        if done:
            break
    return value.astype(np.float32)


def discounted_ccs(values):
    """SPEC 9's discounted front (time, treasure) and its convex coverage set (dense weight scan)."""
    steps = (1, 3, 5, 7, 8, 9, 13, 14, 17, 19)
    front = np.array([(-(1 - GAMMA ** n) / (1 - GAMMA), v * GAMMA ** (n - 1)) for n, v in zip(steps, values)])
    t = np.linspace(0, 1, 200001)
    weights = np.stack([t, 1 - t], axis=1)
    winners = np.unique(np.argmax(weights @ front.T, axis=1))
    return front[winners]


@pytest.mark.parametrize("values, n_ccs", [(CONCAVE, 2), (CONVEX, None)], ids=["canonical", "convex"])
def test_ols_with_value_iteration_finds_the_dst_convex_coverage_set(values, n_ccs):
    def solve(key, it, w, cs, carry, refine):
        vi = lambda w_: dst_value_iteration(w_, values)  # noqa: E731
        value = jax.pure_callback(vi, jax.ShapeDtypeStruct((2,), jnp.float32), w)
        return jnp.zeros((1,)), value, carry, jnp.int32(0)

    cs0 = coverage_set.empty(12, (1,), 2)
    state, _, rec = jax.jit(lambda k: ols.ols(k, solve, cs0, 30, 1e-3, jnp.int32(0)))(jax.random.key(0))
    found = np.asarray(state.cs.value)[np.asarray(state.cs.mask)]
    want = discounted_ccs(values)
    # The concave canonical front's CCS is its two ends (nearest and farthest treasure); on
    # the convex variant most of the front is supported, so OLS has corners to find.
    assert len(want) == n_ccs if n_ccs else len(want) >= 6
    assert as_set(found, 3) == as_set(want, 3)
    assert bool(state.done)  # the queue emptied before the 30 calls ran out
