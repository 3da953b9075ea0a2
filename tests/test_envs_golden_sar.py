"""Golden trajectories of Search and Rescue on SPEC section 2's canonical map, worked out by hand
(test_envs_golden.py holds DST's and RG's, and the helpers: coordinates are (row, col), row 0 at
the top; scripts are strings of U/D/L/R). Every expected value below was derived by reading
SPEC section 2's map (``spec_maps.SAR_MAP``) and its rules; none was produced by running our
code. Each test says where its numbers come from.
"""

from __future__ import annotations

import itertools
from collections import deque

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from spec_maps import SAR_MAP
from test_envs_golden import assert_steps, path_cells, rollout

# Victims in row-major order of the map (sar.py documents its slots in that order; the
# rescued mask of the observation follows the slots).
SAR_VICTIMS = [(0, 8), (4, 5), (6, 1), (8, 8)]

SAR_TO_VICTIM_2 = "DDDDRRDDL"  # (1,0)(2,0)(3,0)(4,0)(4,1)(4,2)(5,2)(6,2)(6,1): 9 steps, no fire
SAR_TO_VICTIM_2_CELLS = [(1, 0), (2, 0), (3, 0), (4, 0), (4, 1), (4, 2), (5, 2), (6, 2), (6, 1)]
ALL_LATE = [0.999] * 4  # death = 20 + floor(0.999 * 41) = 20 + 40 = 60 for every victim


@pytest.fixture(scope="module")
def sar():
    return immorl_jax.make("sar")


def test_sar_reset_death_times_from_uniforms(sar):
    # Brief/SPEC: death = death_min + floor(u * (death_max - death_min + 1)) with 20..60:
    # u = 0 -> 20; 0.5 -> 20 + floor(20.5) = 40; 0.999 -> 20 + floor(40.959) = 60;
    # 0.025 -> 20 + floor(1.025) = 21.
    env, params = sar
    obs, state = env.reset_from_uniforms(jnp.asarray([0.0, 0.5, 0.999, 0.025]), params)
    np.testing.assert_array_equal(state.death, [20, 40, 60, 21])
    np.testing.assert_array_equal(obs, [0, 0, 0, 0, 0, 0])


def test_sar_obstacle_blocks(sar):
    # Hand: right, right reach (0,2); right aims at obstacle (0,3): stay. Down (1,2); right aims
    # at obstacle (1,3): stay. Every step [0, 0, -1].
    env, params = sar
    _, steps, _ = rollout(env, params, "RRRDR", reset_u=ALL_LATE)
    assert_steps(steps, [(0, 1), (0, 2), (0, 2), (1, 2), (1, 2)], [[0, 0, -1]] * 5)


def test_sar_fire_costs(sar):
    # Hand: down (1,0), down (2,0), right into fire (2,1): [0,-5,-1]; down into fire (3,1):
    # [0,-5,-1] again (fire to fire is entering fire); right to (3,2): [0,0,-1].
    env, params = sar
    _, steps, _ = rollout(env, params, "DDRDR", reset_u=ALL_LATE)
    assert_steps(
        steps,
        [(1, 0), (2, 0), (2, 1), (3, 1), (3, 2)],
        [[0, 0, -1], [0, 0, -1], [0, -5, -1], [0, -5, -1], [0, 0, -1]],
    )


def test_sar_rescue_once_only(sar):
    # Hand: the 9-step fire-free path to victim (6,1) (slot 2): +3 on arrival, mask bit 2 set;
    # right (6,2) and back left onto (6,1): nothing more (already rescued).
    env, params = sar
    _, steps, _ = rollout(env, params, SAR_TO_VICTIM_2 + "RL", reset_u=ALL_LATE)
    cells = SAR_TO_VICTIM_2_CELLS + [(6, 2), (6, 1)]
    rewards = [[0, 0, -1]] * 8 + [[3, 0, -1]] + [[0, 0, -1]] * 2
    extra = [(0, 0, 0, 0)] * 8 + [(0, 0, 1, 0)] * 3
    assert_steps(steps, cells, rewards, extra=extra)


@pytest.mark.parametrize(
    "u_victim,rescued",
    # Arrival on step 20 (11 bumps + 9 steps). u = 0 -> death 20: dead at step 20 (SPEC: the
    # victim dies at xi steps; sar.py: rescued iff t < xi), so 0 reward. u = 0.025 -> death 21:
    # still alive at step 20, rescued (+3).
    [(0.0, False), (0.025, True)],
)
def test_sar_victim_death(sar, u_victim, rescued):
    env, params = sar
    reset_u = [0.999, 0.999, u_victim, 0.999]
    _, steps, _ = rollout(env, params, "U" * 11 + SAR_TO_VICTIM_2, reset_u=reset_u)
    last = steps[-1]
    np.testing.assert_array_equal(last.obs, [6, 1, 0, 0, int(rescued), 0])
    np.testing.assert_array_equal(last.reward, [3 if rescued else 0, 0, -1])
    assert not last.terminated  # three victims are still alive (deaths at 60)
    assert all(not s.terminated for s in steps)


def test_sar_all_dead_terminates(sar):
    # SPEC: the episode ends when every victim is rescued or dead. All deaths at 20 (u = 0);
    # bumping up at (0,0): steps 1..19 go on, step 20 terminates (not truncated).
    env, params = sar
    _, steps, _ = rollout(env, params, "U" * 21, reset_u=[0.0] * 4)
    assert_steps(
        steps,
        [(0, 0)] * 21,
        [[0, 0, -1]] * 20 + [[0, 0, 0]],
        terminated=[False] * 19 + [True] * 2,
    )


def test_sar_rescued_or_dead_terminates(sar):
    # Victim (6,1) lives to 60, the others die at 20. Hand: rescue it on step 9, then bump up
    # at (6,1): up is (5,1), an obstacle, so the agent stays. Steps 10..19 go on; step 20
    # ends the episode (one rescued, three dead).
    env, params = sar
    _, steps, _ = rollout(env, params, SAR_TO_VICTIM_2 + "U" * 11, reset_u=[0.0, 0.0, 0.999, 0.0])
    cells = SAR_TO_VICTIM_2_CELLS + [(6, 1)] * 11
    rewards = [[0, 0, -1]] * 8 + [[3, 0, -1]] + [[0, 0, -1]] * 11
    assert_steps(steps, cells, rewards, terminated=[False] * 19 + [True])


def test_sar_full_tour_rescues_all_in_30_steps(sar):
    # Hand, a 30-step tour (SPEC: visiting all four takes at least 30 steps), deaths at 60:
    #  (6,1) by DDDDRRDDL (9 steps, no fire, rescue on step 9);
    #  (4,5) by R U U R R R: (6,2)(5,2)(4,2)(4,3)(4,4)F(4,5): fire on step 14, rescue step 15;
    #  (8,8) by R D D R R D D: (4,6)(5,6)(6,6)(6,7)(6,8)(7,8)F(8,8): fire 21, rescue 22;
    #  (0,8) by U x8: (7,8)F(6,8)(5,8)(4,8)(3,8)(2,8)(1,8)(0,8): fire 23, rescue 30, which
    #  rescues the last victim and ends the episode. Totals [12, -15, -30].
    env, params = sar
    script = SAR_TO_VICTIM_2 + "RUURRR" + "RDDRRDD" + "UUUUUUUU"
    assert len(script) == 30
    cells = path_cells((0, 0), script)
    assert cells[-1] == (0, 8)
    rewards = np.tile(np.float32([0, 0, -1]), (30, 1))
    for step in (14, 21, 23):
        rewards[step - 1, 1] = -5
    for step in (9, 15, 22, 30):
        rewards[step - 1, 0] = 3
    mask = np.zeros((30, 4), int)
    mask[8:, 2] = 1
    mask[14:, 1] = 1
    mask[21:, 3] = 1
    mask[29:, 0] = 1
    _, steps, _ = rollout(env, params, script, reset_u=ALL_LATE)
    assert_steps(steps, cells, rewards, terminated=[False] * 29 + [True], extra=mask)
    np.testing.assert_array_equal(sum(s.reward for s in steps), [12, -15, -30])


# --------------------------------------------------------------- SAR distance claims (SPEC)
def _bfs(grid, src, avoid_fire):
    """Our own BFS on the ASCII map: steps from src to every cell (-1: unreachable)."""
    dist = -np.ones(grid.shape, int)
    dist[src] = 0
    queue = deque([src])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            nr, nc = r + dr, c + dc
            if not (0 <= nr < grid.shape[0] and 0 <= nc < grid.shape[1]) or dist[nr, nc] >= 0:
                continue
            if grid[nr, nc] == "O" or (avoid_fire and grid[nr, nc] == "F"):
                continue
            dist[nr, nc] = dist[r, c] + 1
            queue.append((nr, nc))
    return dist


SAR_GRID = np.array([list(row) for row in SAR_MAP])
# SPEC section 2: (victim, steps through fire, steps avoiding fire; None = impossible).
SAR_CLAIMS = [((0, 8), 12, 14), ((4, 5), 9, 13), ((8, 8), 16, None), ((6, 1), 9, 9)]


def test_sar_map_counts():
    # SPEC: 4 victims, 10 fires, 10 obstacles, start at (0,0).
    assert (SAR_GRID == "H").sum() == 4
    assert (SAR_GRID == "F").sum() == 10
    assert (SAR_GRID == "O").sum() == 10
    assert SAR_GRID[0, 0] == "S"
    assert sorted(map(tuple, np.argwhere(SAR_GRID == "H"))) == SAR_VICTIMS


@pytest.mark.parametrize("victim,through_fire,around_fire", SAR_CLAIMS)
def test_sar_spec_distance_claims_on_map(victim, through_fire, around_fire):
    # SPEC: (0,8) 12 through fire / 14 around; (4,5) 9 / 13; (8,8) only through fire;
    # (6,1) 9 either way. For (8,8) the SPEC gives no number through fire; we only require it
    # to be reachable (our BFS finds 16, noted here, not asserted as a SPEC value).
    d_any = _bfs(SAR_GRID, (0, 0), avoid_fire=False)[victim]
    d_safe = _bfs(SAR_GRID, (0, 0), avoid_fire=True)[victim]
    if victim == (8, 8):
        assert d_any > 0
        assert d_safe == -1, "SPEC: (8,8) is reachable only through fire"
    else:
        assert d_any == through_fire
        assert d_safe == around_fire


def test_sar_spec_tour_at_least_30():
    # SPEC: visiting all four victims takes at least 30 steps. Shortest tour over all orders,
    # from pairwise BFS distances (fire allowed); the hand tour above shows 30 is attainable.
    nodes = [(0, 0)] + SAR_VICTIMS
    dist = {a: _bfs(SAR_GRID, a, avoid_fire=False) for a in nodes}
    best = min(
        sum(dist[a][b] for a, b in zip((nodes[0],) + order, order))
        for order in itertools.permutations(SAR_VICTIMS)
    )
    assert best >= 30
    assert best == 30  # the hand tour in test_sar_full_tour_rescues_all_in_30_steps


def _env_distances(env, params, avoid_fire):
    """BFS driven by OUR env's step function: fewest steps from the start to every cell,
    optionally refusing transitions that pay a fire penalty. Deaths at 60 so nothing ends."""
    step = jax.jit(jax.vmap(env.step_from_uniforms, in_axes=(None, 0, 0, None)))
    obs, state = env.reset_from_uniforms(jnp.full((4,), 0.999), params)
    state = jax.tree_util.tree_map(np.asarray, state)
    dist = {tuple(np.asarray(obs)[:2]): 0}
    frontier = [state]
    depth = 0
    pad = 81
    u = jnp.zeros((1,))
    while frontier:
        depth += 1
        batch = [s for s in frontier for _ in range(4)]
        acts = [a for _ in frontier for a in range(4)]
        n = len(batch)
        batch += [batch[0]] * (4 * pad - n)
        acts += [0] * (4 * pad - n)
        stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *batch)
        obs, new, rew, term, _ = step(u, stacked, jnp.asarray(acts, jnp.int32), params)
        obs, rew, term = np.asarray(obs), np.asarray(rew), np.asarray(term)
        new = jax.tree_util.tree_map(np.asarray, new)
        assert not term[:n].any()
        frontier = []
        for i in range(n):
            cell = tuple(obs[i, :2])
            if avoid_fire and rew[i, 1] < 0:
                continue
            if cell not in dist:
                dist[cell] = depth
                frontier.append(jax.tree_util.tree_map(lambda x: x[i], new))
    return dist


def test_sar_env_dynamics_realise_the_distance_claims(sar):
    # The same SPEC claims, now through the env's own transitions: the env must agree with the
    # map (obstacles block, fire is paid on entry).
    env, params = sar
    d_any = _env_distances(env, params, avoid_fire=False)
    d_safe = _env_distances(env, params, avoid_fire=True)
    for victim, through, around in SAR_CLAIMS:
        if victim == (8, 8):
            assert victim in d_any and victim not in d_safe
        else:
            assert d_any[victim] == through, victim
            assert d_safe[victim] == around, victim
    # And every cell's distance equals our map BFS (obstacles unreachable).
    ref = _bfs(SAR_GRID, (0, 0), avoid_fire=False)
    for r in range(9):
        for c in range(9):
            assert d_any.get((r, c), -1) == ref[r, c], (r, c)


# ================================================================== tabular state index
