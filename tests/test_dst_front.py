"""Deep Sea Treasure's Pareto fronts, found by exhaustive search through OUR env's step.

A breadth-first search from the reset state steps the env itself (``step_from_uniforms``,
vmapped over the frontier and the four actions) and records, for every treasure, the fewest
steps to reach it and the (undiscounted and discounted) vector return along that path, built
from the rewards the env pays. Expected values come from SPEC section 2 (steps and values) and
section 9 (the discounted formula), and from MO-Gymnasium's own ``pareto_front``; none from
running our code.

Why shortest paths give the front: every step costs -1 on the time objective and a treasure
ends the episode, so a longer path to the same treasure is dominated, and an episode that never
finds a treasure returns (-max_steps, 0), dominated by treasure 1 at (-1, 1).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax

# SPEC section 2.
FRONT_STEPS = [1, 3, 5, 7, 8, 9, 13, 14, 17, 19]
CONCAVE = [1, 2, 3, 5, 8, 16, 24, 50, 74, 124]
CONVEX = [0.7, 8.2, 11.5, 14.0, 15.1, 16.1, 19.6, 20.3, 22.4, 23.7]
# Hand count of water cells (not rock, not treasure): column c holds DEPTHS[c] water cells
# above its treasure, 1+2+3+4+4+4+7+7+9+10 = 51; the 11th column adds 11.
WATER_CELLS = {10: 51, 11: 62}


_STEP = {}


def search(env, params, gamma):
    """BFS over the env's states. Returns ({treasure cell: (steps, undiscounted return,
    discounted return)}, number of non-terminal cells reached)."""
    if env not in _STEP:  # one compile per env (envs are hashable frozen dataclasses)
        _STEP[env] = jax.jit(jax.vmap(env.step_from_uniforms, in_axes=(None, 0, 0, None)))
    step = _STEP[env]
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    state = jax.tree_util.tree_map(np.asarray, state)
    # per non-terminal cell: (state, undiscounted return, discounted return)
    seen = {tuple(np.asarray(obs)): None}
    frontier = [(state, np.zeros(2), np.zeros(2))]
    treasures = {}
    pad = 4 * env.n_cells
    u = jnp.zeros((1,))
    depth = 0
    while frontier:
        depth += 1
        assert depth <= env.n_cells, "BFS did not converge"
        items = [(f, a) for f in frontier for a in range(4)]
        n = len(items)
        states = [f[0] for f, _ in items] + [frontier[0][0]] * (pad - n)
        acts = [a for _, a in items] + [0] * (pad - n)
        stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *states)
        obs, new, rew, term, trunc = step(u, stacked, jnp.asarray(acts, jnp.int32), params)
        obs, rew, term, trunc = map(np.asarray, (obs, rew, term, trunc))
        new = jax.tree_util.tree_map(np.asarray, new)
        assert not trunc[:n].any()
        frontier = []
        for i, ((_, ret, dret), _) in enumerate(items):
            ret_i = ret + rew[i].astype(np.float64)
            dret_i = dret + gamma ** (depth - 1) * rew[i].astype(np.float64)
            cell = tuple(obs[i])
            if term[i]:
                if cell not in treasures:  # BFS: the first arrival is a shortest one
                    treasures[cell] = (depth, ret_i, dret_i)
            elif cell not in seen:
                seen[cell] = None
                frontier.append((jax.tree_util.tree_map(lambda x: x[i], new), ret_i, dret_i))
    return treasures, len(seen)


def non_dominated(points):
    """Points (maximise every coordinate) that no other point dominates."""
    pts = [tuple(p) for p in points]
    keep = []
    for p in pts:
        dominated = any(
            all(q_k >= p_k for q_k, p_k in zip(q, p)) and any(q_k > p_k for q_k, p_k in zip(q, p))
            for q in pts
        )
        if not dominated:
            keep.append(p)
    return sorted(set(keep))


CASES = [
    ("concave", 10, CONCAVE),
    ("concave", 11, CONCAVE),
    ("convex", 10, CONVEX),
    ("convex", 11, CONVEX),
]


@pytest.fixture(scope="module", params=CASES, ids=[f"{v}-{c}cols" for v, c, _ in CASES])
def searched(request):
    values, columns, expected_values = request.param
    env, params = immorl_jax.make("dst", values=values, columns=columns)
    gammas = (0.99, 0.95)
    results = {g: search(env, params, g) for g in gammas}
    return columns, expected_values, results


def test_search_reaches_every_cell_and_treasure(searched):
    columns, _, results = searched
    treasures, n_water = results[0.99]
    assert n_water == WATER_CELLS[columns]
    assert len(treasures) == 10


def test_undiscounted_front_matches_spec(searched):
    # SPEC section 2: front (value, -steps), steps 1,3,5,7,8,9,13,14,17,19 with the values.
    _, expected_values, results = searched
    treasures, _ = results[0.99]
    # Each shortest path's undiscounted return is [time, treasure] = [-steps, value].
    for steps, ret, _ in treasures.values():
        assert ret[0] == -steps
    points = [(float(np.float32(ret[1])), float(ret[0])) for _, ret, _ in treasures.values()]
    front = non_dominated(points)
    expected = sorted((float(np.float32(v)), -float(n)) for v, n in zip(expected_values, FRONT_STEPS))
    assert front == expected


@pytest.mark.parametrize("gamma", [0.99, 0.95])
def test_discounted_front_matches_spec_formula(searched, gamma):
    # SPEC section 9: discounted front (v * g^(n-1), -(1 - g^n) / (1 - g)).
    _, expected_values, results = searched
    treasures, _ = results[gamma]
    got = sorted((dret[1], dret[0]) for _, _, dret in treasures.values())
    want = sorted(
        (v * gamma ** (n - 1), -(1 - gamma**n) / (1 - gamma))
        for v, n in zip(expected_values, FRONT_STEPS)
    )
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-6)
    # The discounted front is the non-dominated subset of these points.
    np.testing.assert_allclose(non_dominated(got), non_dominated(want), rtol=1e-6)
    if gamma == 0.99:
        # Hand: with g = 0.99 v * g^(n-1) still grows treasure by treasure for both value sets
        # (concave 1, 1.96, 2.88, ...; convex 0.7, 8.04, 11.05, 13.18, 14.08, 14.86, 17.37,
        # 17.81, 19.07, 19.76), so all ten stay Pareto-optimal. With g = 0.95 the convex set
        # loses some (e.g. 19.6 * 0.95^12 = 10.53 < 16.1 * 0.95^8 = 10.68).
        assert len(non_dominated(got)) == 10


def test_treasure_cells_and_steps(searched):
    # SPEC: treasure i sits at depth {1,2,3,4,4,4,7,7,9,10}[i] of column i; its shortest path
    # takes (column + depth) steps, the SPEC's step list.
    _, expected_values, results = searched
    treasures, _ = results[0.99]
    depths = [1, 2, 3, 4, 4, 4, 7, 7, 9, 10]
    for col, (depth, n, v) in enumerate(zip(depths, FRONT_STEPS, expected_values)):
        steps, ret, _ = treasures[(depth, col)]
        assert steps == n
        assert ret[1] == pytest.approx(v, rel=1e-6)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("gamma", [0.99, 0.9])
def test_fronts_match_mogymnasium(gamma):
    # MO-Gymnasium's DST (SPEC section 9 reference): its CONCAVE_FRONT / CONVEX_FRONT and its
    # `pareto_front(gamma)` are [treasure, time]; ours (11-column map) must equal them.
    pytest.importorskip("mo_gymnasium")
    from mo_gymnasium.envs.deep_sea_treasure import deep_sea_treasure as mg

    for values, map_, front in (
        ("concave", mg.CONCAVE_MAP, mg.CONCAVE_FRONT),
        ("convex", mg.DEFAULT_MAP, mg.CONVEX_FRONT),
    ):
        env, params = immorl_jax.make("dst", values=values, columns=11)
        treasures, _ = search(env, params, gamma)
        ours = sorted((ret[1], ret[0]) for _, ret, _ in treasures.values())
        np.testing.assert_allclose(ours, sorted(map(tuple, front)), rtol=1e-6)
        ref = mg.DeepSeaTreasure(dst_map=map_).pareto_front(gamma)
        ours_d = sorted((dret[1], dret[0]) for _, _, dret in treasures.values())
        np.testing.assert_allclose(ours_d, sorted(map(tuple, ref)), rtol=1e-6)
