"""Golden trajectories on the canonical maps of SPEC section 2, worked out by hand.

Every expected observation, reward and flag below was derived by reading the maps in
``shared/SPEC.md`` section 2 (and, for Resource Gathering's attack rule, MO-Gymnasium's
``random() < 0.1``); none was produced by running our code. Each test says where its numbers
come from.

Coordinates are (row, col), row 0 at the top. Actions: 0 up, 1 down, 2 left, 3 right; the
scripts below are strings of U/D/L/R.

DST map (SPEC: 11 rows x 10 cols, start (0,0), treasure i at depth DEPTHS[i] of column i,
rock below each treasure)::

    col:   0  1  2  3  4  5  6  7  8  9
    row 0  S  .  .  .  .  .  .  .  .  .
    row 1  1  .  .  .  .  .  .  .  .  .
    row 2  #  2  .  .  .  .  .  .  .  .
    row 3  #  #  3  .  .  .  .  .  .  .
    row 4  #  #  #  5  8 16  .  .  .  .
    row 5  #  #  #  #  #  #  .  .  .  .
    row 6  #  #  #  #  #  #  .  .  .  .
    row 7  #  #  #  #  #  # 24 50  .  .
    row 8  #  #  #  #  #  #  #  #  .  .
    row 9  #  #  #  #  #  #  #  # 74  .
    row 10 #  #  #  #  #  #  #  #  # 124

RG map (SPEC: home H (4,2) = start, gold G (0,2), gem M (1,4), enemies E (1,2), (0,3))::

    . . G E .
    . . E . M
    . . . . .
    . . . . .
    . . H . .

Search and Rescue's golden trajectories are in test_envs_golden_sar.py.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax

U, D, L, R = 0, 1, 2, 3
CODE = {"U": U, "D": D, "L": L, "R": R}



class Step(NamedTuple):
    obs: np.ndarray
    reward: np.ndarray
    terminated: bool
    truncated: bool


_JITTED = {}


def _fns(env):
    """Jitted ``reset_from_uniforms`` / ``step_from_uniforms`` (one compile per env)."""
    if env not in _JITTED:
        _JITTED[env] = (jax.jit(env.reset_from_uniforms), jax.jit(env.step_from_uniforms))
    return _JITTED[env]


def rollout(env, params, script, us=None, reset_u=None, state=None):
    """Runs ``script`` (a U/D/L/R string) and returns (obs0, [Step, ...], final state).

    ``us``: per-step attack uniform (RG); defaults to 0.0 everywhere, the value that attacks
    whenever the agent is on an enemy cell, so any script without expected attacks also shows
    that non-enemy cells never attack. ``reset_u``: the reset uniforms (SAR death times).
    """
    reset_fn, step_fn = _fns(env)
    n_reset = max(env.n_reset_uniforms, 1)
    n_step = max(env.n_step_uniforms, 1)
    if state is None:
        ru = np.zeros(n_reset, np.float32) if reset_u is None else np.asarray(reset_u, np.float32)
        obs0, state = reset_fn(jnp.asarray(ru), params)
        obs0 = np.asarray(obs0)
    else:
        obs0 = None
    if us is None:
        us = [0.0] * len(script)
    assert len(us) == len(script)
    steps = []
    for ch, u in zip(script, us):
        obs, state, r, te, tr = step_fn(
            jnp.full((n_step,), u, jnp.float32), state, jnp.int32(CODE[ch]), params
        )
        steps.append(Step(np.asarray(obs), np.asarray(r), bool(te), bool(tr)))
    return obs0, steps, state


def assert_steps(steps, positions, rewards, terminated=None, truncated=None, extra=None):
    """Checks a trajectory step by step against hand-derived expectations."""
    assert len(steps) == len(positions) == len(rewards)
    n = len(steps)
    terminated = [False] * n if terminated is None else terminated
    truncated = [False] * n if truncated is None else truncated
    for i, s in enumerate(steps):
        where = f"step {i + 1}"
        np.testing.assert_array_equal(s.obs[:2], positions[i], err_msg=where)
        if extra is not None:
            np.testing.assert_array_equal(s.obs[2:], extra[i], err_msg=where)
        np.testing.assert_array_equal(s.reward, np.asarray(rewards[i], np.float32), err_msg=where)
        assert s.reward.dtype == np.float32, where
        assert s.terminated == terminated[i], where
        assert s.truncated == truncated[i], where


def path_cells(start, script, blocked=()):
    """Hand-walk helper: the cells visited by a script, given the cells that block."""
    moves = {"U": (-1, 0), "D": (1, 0), "L": (0, -1), "R": (0, 1)}
    r, c = start
    out = []
    for ch in script:
        nr, nc = r + moves[ch][0], c + moves[ch][1]
        if (nr, nc) not in blocked:
            r, c = nr, nc
        out.append((r, c))
    return out


# =============================================================================== DST
# (column, depth, value): SPEC section 2, depths {1,2,3,4,4,4,7,7,9,10}, concave values.
DST_TREASURES = [
    (0, 1, 1.0), (1, 2, 2.0), (2, 3, 3.0), (3, 4, 5.0), (4, 4, 8.0),
    (5, 4, 16.0), (6, 7, 24.0), (7, 7, 50.0), (8, 9, 74.0), (9, 10, 124.0),
]


@pytest.fixture(scope="module")
def dst():
    return immorl_jax.make("dst")


def test_dst_reset_and_edges_at_start(dst):
    # Hand: start (0,0); up and left leave the grid, so the agent stays and pays -1 time.
    env, params = dst
    obs0, steps, _ = rollout(env, params, "ULUL")
    np.testing.assert_array_equal(obs0, [0, 0])
    assert_steps(steps, [(0, 0)] * 4, [[-1, 0]] * 4)


def test_dst_right_edge(dst):
    # Hand: row 0 is open water; 9 moves right reach (0,9), the last column of the 10-wide
    # map; a 10th move right leaves the agent at (0,9) and still costs -1.
    env, params = dst
    _, steps, _ = rollout(env, params, "R" * 10)
    assert_steps(steps, [(0, c) for c in range(1, 10)] + [(0, 9)], [[-1, 0]] * 10)


def test_dst_columns_11_right_and_bottom_edge():
    # Hand (SPEC: MO-Gymnasium's map adds an empty 11th column): 10 moves right reach (0,10),
    # an 11th stays; 10 moves down reach (10,10), an 11th stays (bottom edge). No treasure.
    env, params = immorl_jax.make("dst", columns=11)
    script = "R" * 11 + "D" * 11
    _, steps, _ = rollout(env, params, script)
    cells = [(0, c) for c in range(1, 11)] + [(0, 10)] + [(r, 10) for r in range(1, 11)] + [(10, 10)]
    assert_steps(steps, cells, [[-1, 0]] * len(script))


def test_dst_rock_blocks_and_costs_time(dst):
    # Hand: 6 right + 5 down reach (5,6) (column 6 is water down to row 6). Moving left aims at
    # (5,5), rock below treasure 16: the agent stays and pays -1. Then 2 more right + 3 down
    # reach (8,8); left aims at (8,7), rock below treasure 50: stays. Down then enters (9,8),
    # treasure 74, on step 6+5+1+2+3+1+1 = 19.
    env, params = dst
    script = "RRRRRR" + "DDDDD" + "L" + "RR" + "DDD" + "L" + "D"
    cells = (
        [(0, c) for c in range(1, 7)] + [(r, 6) for r in range(1, 6)] + [(5, 6)]
        + [(5, 7), (5, 8)] + [(6, 8), (7, 8), (8, 8)] + [(8, 8)] + [(9, 8)]
    )
    rewards = [[-1, 0]] * 18 + [[-1, 74]]
    term = [False] * 18 + [True]
    _, steps, _ = rollout(env, params, script)
    assert_steps(steps, cells, rewards, terminated=term)


@pytest.mark.parametrize("col,depth,value", DST_TREASURES)
def test_dst_each_treasure_by_shortest_path(dst, col, depth, value):
    # Hand: go right along row 0 (open water) to column `col`, then straight down; the column
    # is water above its treasure, so the treasure is reached after col + depth steps (SPEC's
    # front steps 1,3,5,7,8,9,13,14,17,19), paying [-1, 0] each step and [-1, value] on arrival,
    # which ends the episode. Covers treasure 1 (one step down), 124 (19 steps) and the rest.
    env, params = dst
    script = "R" * col + "D" * depth
    cells = [(0, c) for c in range(1, col + 1)] + [(r, col) for r in range(1, depth + 1)]
    n = col + depth
    rewards = [[-1, 0]] * (n - 1) + [[-1, value]]
    term = [False] * (n - 1) + [True]
    _, steps, _ = rollout(env, params, script)
    assert_steps(steps, cells, rewards, terminated=term)
    assert [1, 3, 5, 7, 8, 9, 13, 14, 17, 19][col] == n  # SPEC's step list, column by column


def test_dst_treasure_entered_sideways(dst):
    # Hand: 8 right to (0,8), 7 down to (7,8) (column 8 is water to row 8), left enters (7,7),
    # treasure 50, on step 16: a treasure ends the episode whichever side it is entered from.
    env, params = dst
    script = "R" * 8 + "D" * 7 + "L"
    cells = [(0, c) for c in range(1, 9)] + [(r, 8) for r in range(1, 8)] + [(7, 7)]
    _, steps, _ = rollout(env, params, script)
    assert_steps(steps, cells, [[-1, 0]] * 15 + [[-1, 50]], terminated=[False] * 15 + [True])


def test_dst_convex_values_layout():
    # SPEC: the convex variant keeps the map and changes the values; treasure 5 (column 4,
    # depth 4) is worth 15.1 there. Path as in the shortest-path test: 4 right, 4 down.
    env, params = immorl_jax.make("dst", values="convex")
    _, steps, _ = rollout(env, params, "RRRRDDDD")
    assert steps[-1].terminated
    np.testing.assert_allclose(steps[-1].reward, [-1.0, 15.1], rtol=1e-6)
    assert not any(s.terminated for s in steps[:-1])


def test_dst_public_step_with_keys(dst):
    # The key API (reset/step) gives the same hand-derived result: down from (0,0) is
    # treasure 1 at (1,0): reward [-1, 1], terminated, not truncated.
    env, params = dst
    key = jax.random.PRNGKey(0)
    obs, state = jax.jit(env.reset)(key, params)  # jitted: eager dispatch costs seconds
    np.testing.assert_array_equal(obs, [0, 0])
    obs, state, r, te, tr = jax.jit(env.step)(jax.random.PRNGKey(1), state, D, params)
    np.testing.assert_array_equal(obs, [1, 0])
    np.testing.assert_array_equal(r, [-1.0, 1.0])
    assert bool(te) and not bool(tr)


def test_dst_step_after_termination_is_noop(dst):
    # Base API (SPEC/ base.py): stepping an ended episode leaves the state, pays zero and keeps
    # the flags. Hand: D reaches treasure 1; the next steps stay at (1,0) with reward [0,0].
    env, params = dst
    _, steps, state = rollout(env, params, "DRRUD")
    assert_steps(
        steps, [(1, 0)] * 5, [[-1, 1]] + [[0, 0]] * 4, terminated=[True] * 5
    )
    assert int(state.t) == 1  # the ended episode's step counter does not move


@pytest.mark.parametrize("name", ["dst", "rg", "sar"])
def test_truncation_at_max_steps_then_noop(name):
    # SPEC: episodes are truncated at max_steps. Hand scripts that end nowhere special:
    # DST: up at (0,0) stays; RG: down at home (4,2) stays (paper semantics: home without cargo
    # goes on); SAR: up at (0,0) stays (deaths set to 60 so no victim dies before step 5).
    # Step 5 is truncated (not terminated); steps 6-7 are no-ops with zero reward.
    env, params = immorl_jax.make(name, max_steps=5)
    ch = {"dst": "U", "rg": "D", "sar": "U"}[name]
    start = {"dst": (0, 0), "rg": (4, 2), "sar": (0, 0)}[name]
    step_r = {"dst": [-1, 0], "rg": [0, 0], "sar": [0, 0, -1]}[name]
    zero = [0] * len(step_r)
    _, steps, _ = rollout(env, params, ch * 7, reset_u=[0.999] * max(env.n_reset_uniforms, 1))
    assert_steps(
        steps,
        [start] * 7,
        [step_r] * 5 + [zero] * 2,
        truncated=[False] * 4 + [True] * 3,
    )


@pytest.mark.parametrize("name", ["dst", "rg", "sar"])
@pytest.mark.parametrize("bad", [4, -1, 17])
def test_out_of_range_action_raises(name, bad):
    # base.py / SPEC: a concrete out-of-range action raises a ValueError naming the action.
    env, params = immorl_jax.make(name)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    with pytest.raises(ValueError, match="action"):
        env.step(jax.random.PRNGKey(1), state, bad, params)
    with pytest.raises(ValueError, match="action"):
        env.step(jax.random.PRNGKey(1), state, jnp.asarray(bad), params)


def test_non_integer_action_raises(dst):
    env, params = dst
    _, state = env.reset(jax.random.PRNGKey(0), params)
    with pytest.raises(ValueError, match="action"):
        env.step(jax.random.PRNGKey(1), state, 1.5, params)


# ================================================================================ RG
GOLD_OUT = "UULUUR"  # (3,2) (2,2) (2,1) (1,1) (0,1) (0,2)=gold, no enemy cell on the way
GOLD_OUT_CELLS = [(3, 2), (2, 2), (2, 1), (1, 1), (0, 1), (0, 2)]
GOLD_BACK = "LDDRDD"  # (0,1) (1,1) (2,1) (2,2) (3,2) (4,2)=home
GOLD_BACK_CELLS = [(0, 1), (1, 1), (2, 1), (2, 2), (3, 2), (4, 2)]
GEM_OUT = "RUURU"  # (4,3) (3,3) (2,3) (2,4) (1,4)=gem
GEM_OUT_CELLS = [(4, 3), (3, 3), (2, 3), (2, 4), (1, 4)]
GEM_BACK = "DDDLL"  # (2,4) (3,4) (4,4) (4,3) (4,2)=home
GEM_BACK_CELLS = [(2, 4), (3, 4), (4, 4), (4, 3), (4, 2)]


@pytest.fixture(scope="module")
def rg():
    return immorl_jax.make("rg")


@pytest.fixture(scope="module")
def rg_mogym():
    return immorl_jax.make("rg", attack_ends_episode=True)


@pytest.mark.parametrize("mogym", [False, True])
def test_rg_gold_round_trip(rg, rg_mogym, mogym):
    # Hand: the 12-step enemy-free gold trip (MO-Gymnasium's pareto_front calls it "gold,
    # dodging all E's in 12 steps"). Gold is picked up on (0,2) (obs has_gold=1, no reward);
    # entering home with it pays resources 1 and ends the episode, in both semantics.
    # u = 0.0 on every step: no cell on the path is an enemy, so no attack may happen.
    env, params = rg_mogym if mogym else rg
    obs0, steps, _ = rollout(env, params, GOLD_OUT + GOLD_BACK)
    np.testing.assert_array_equal(obs0, [4, 2, 0, 0])
    assert_steps(
        steps,
        GOLD_OUT_CELLS + GOLD_BACK_CELLS,
        [[0, 0]] * 11 + [[1, 0]],
        terminated=[False] * 11 + [True],
        extra=[(0, 0)] * 5 + [(1, 0)] * 7,
    )


@pytest.mark.parametrize("mogym", [False, True])
def test_rg_gem_round_trip(rg, rg_mogym, mogym):
    # Hand: gem at (1,4) in 5 steps and home in 5 more (MO-Gymnasium: "diamond in 10 steps").
    env, params = rg_mogym if mogym else rg
    _, steps, _ = rollout(env, params, GEM_OUT + GEM_BACK)
    assert_steps(
        steps,
        GEM_OUT_CELLS + GEM_BACK_CELLS,
        [[0, 0]] * 9 + [[1, 0]],
        terminated=[False] * 9 + [True],
        extra=[(0, 0)] * 4 + [(0, 1)] * 6,
    )


@pytest.mark.parametrize("mogym", [False, True])
def test_rg_both_resources_through_enemy_without_attack(rg, rg_mogym, mogym):
    # Hand: gold (6 steps), right onto enemy (0,3) with u = 0.5 (>= 0.1: no attack, MO-Gym's
    # `random() < 0.1`), right (0,4), down to the gem (1,4), then home by (2,4) (3,4) (4,4)
    # (4,3) (4,2): 14 steps, resources 2 on arrival, enemy 0.
    env, params = rg_mogym if mogym else rg
    script = GOLD_OUT + "RRD" + "DDDLL"
    us = [0.0] * 6 + [0.5] + [0.0] * 7
    cells = GOLD_OUT_CELLS + [(0, 3), (0, 4), (1, 4)] + [(2, 4), (3, 4), (4, 4), (4, 3), (4, 2)]
    extra = [(0, 0)] * 5 + [(1, 0)] * 3 + [(1, 1)] * 6
    _, steps, _ = rollout(env, params, script, us=us)
    assert_steps(
        steps, cells, [[0, 0]] * 13 + [[2, 0]], terminated=[False] * 13 + [True], extra=extra
    )


def test_rg_attack_paper_semantics(rg):
    # SPEC (paper semantics): an attack pays enemy -1, empties the bag, puts the agent home,
    # and the episode goes on. Hand: fetch the gem (5 steps, u = 0), left to (1,3) (u = 0: not
    # an enemy cell, no attack), left onto enemy (1,2) with u = 0.0 < 0.1: attacked, back at
    # (4,2) without the gem. Then down at home (bump, no cargo): no reward, goes on; up/down
    # re-enters home without cargo: goes on. Finally the gold trip ends it with resources 1.
    env, params = rg
    script = GEM_OUT + "LL" + "D" + "UD" + GOLD_OUT + GOLD_BACK
    cells = GEM_OUT_CELLS + [(1, 3), (4, 2)] + [(4, 2)] + [(3, 2), (4, 2)] + GOLD_OUT_CELLS + GOLD_BACK_CELLS
    rewards = [[0, 0]] * 6 + [[0, -1]] + [[0, 0]] * 3 + [[0, 0]] * 11 + [[1, 0]]
    extra = [(0, 0)] * 4 + [(0, 1)] * 2 + [(0, 0)] * 4 + [(0, 0)] * 5 + [(1, 0)] * 7
    term = [False] * 21 + [True]
    _, steps, _ = rollout(env, params, script)
    assert_steps(steps, cells, rewards, terminated=term, extra=extra)


def test_rg_attack_loses_both_resources_at_second_enemy(rg):
    # Hand: gold (6 steps), right onto enemy (0,3) u = 0.5 (no attack), right (0,4), down to
    # the gem (1,4): carrying both; up (0,4), left onto enemy (0,3) with u = 0.0: attacked,
    # home (4,2) with nothing, enemy -1, not terminated.
    env, params = rg
    script = GOLD_OUT + "RRD" + "UL"
    us = [0.0] * 6 + [0.5, 0.0, 0.0] + [0.0, 0.0]
    _, steps, _ = rollout(env, params, script, us=us)
    last = steps[-1]
    np.testing.assert_array_equal(last.obs, [4, 2, 0, 0])
    np.testing.assert_array_equal(last.reward, [0, -1])
    assert not last.terminated and not last.truncated
    np.testing.assert_array_equal(steps[-2].obs, [0, 4, 1, 1])


@pytest.mark.parametrize(
    "u,attacked",
    # MO-Gymnasium's rule `np_random.random() < 0.1`: 0.0 and 0.0999 attack, 0.1 and 0.5 don't.
    [(0.0, True), (0.0999, True), (0.1, False), (0.5, False), (0.99, False)],
)
def test_rg_attack_threshold(rg, u, attacked):
    env, params = rg
    # Hand: up, up reaches (2,2); up again enters enemy (1,2) with the given u.
    _, steps, _ = rollout(env, params, "UUU", us=[0.0, 0.0, u])
    last = steps[-1]
    if attacked:
        np.testing.assert_array_equal(last.obs, [4, 2, 0, 0])
        np.testing.assert_array_equal(last.reward, [0, -1])
    else:
        np.testing.assert_array_equal(last.obs, [1, 2, 0, 0])
        np.testing.assert_array_equal(last.reward, [0, 0])
    assert not last.terminated


def test_rg_attack_prob_override():
    # SPEC: attack_prob is a params field. With 0.5, u = 0.3 attacks and u = 0.6 does not.
    env, params = immorl_jax.make("rg", attack_prob=0.5)
    _, steps, _ = rollout(env, params, "UUU", us=[0.0, 0.0, 0.3])
    np.testing.assert_array_equal(steps[-1].reward, [0, -1])
    _, steps, _ = rollout(env, params, "UUU", us=[0.0, 0.0, 0.6])
    np.testing.assert_array_equal(steps[-1].reward, [0, 0])


def test_rg_attack_mogym_semantics_terminates(rg_mogym):
    # SPEC: attack_ends_episode gives MO-Gymnasium's semantics: the attack ends the episode
    # where it happened (MO-Gym sets done=True and does not move the agent), enemy -1.
    # Hand: up x3 from home reaches enemy (1,2) on step 3; u = 0.0 there. Later steps: no-op.
    env, params = rg_mogym
    _, steps, _ = rollout(env, params, "UUUUL")
    assert_steps(
        steps,
        [(3, 2), (2, 2), (1, 2), (1, 2), (1, 2)],
        [[0, 0], [0, 0], [0, -1], [0, 0], [0, 0]],
        terminated=[False, False, True, True, True],
    )


def test_rg_mogym_attack_while_carrying_pays_no_resources(rg_mogym):
    # MO-Gym: on an attack only reward[enemy] = -1 is set; the bag is not delivered.
    # Hand: the gold trip, then right onto enemy (0,3) with u = 0.0.
    env, params = rg_mogym
    _, steps, _ = rollout(env, params, GOLD_OUT + "R")
    last = steps[-1]
    np.testing.assert_array_equal(last.obs, [0, 3, 1, 0])
    np.testing.assert_array_equal(last.reward, [0, -1])
    assert last.terminated


def test_rg_home_without_cargo(rg, rg_mogym):
    # SPEC: paper semantics end the episode only when entering home while carrying something;
    # MO-Gymnasium's ends it on reaching home whatever is carried (its `cell == "H"` branch,
    # which also fires when a move off the grid leaves the agent at home).
    env, params = rg
    _, steps, _ = rollout(env, params, "DUDLR")
    assert_steps(steps, [(4, 2), (3, 2), (4, 2), (4, 1), (4, 2)], [[0, 0]] * 5)

    env, params = rg_mogym
    _, steps, _ = rollout(env, params, "D")
    assert_steps(steps, [(4, 2)], [[0, 0]], terminated=[True])
    _, steps, _ = rollout(env, params, "UD")
    assert_steps(steps, [(3, 2), (4, 2)], [[0, 0], [0, 0]], terminated=[False, True])


def test_rg_revisiting_gold_changes_nothing(rg):
    # Hand: pick the gold, step left and back onto (0,2): still has_gold 1, no reward.
    env, params = rg
    _, steps, _ = rollout(env, params, GOLD_OUT + "LR")
    np.testing.assert_array_equal(steps[-1].obs, [0, 2, 1, 0])
    np.testing.assert_array_equal(steps[-1].reward, [0, 0])



@pytest.mark.parametrize("name,kw", [("dst", {}), ("dst", {"columns": 11}), ("rg", {}), ("sar", {})])
def test_state_index_is_a_bijection(name, kw):
    # SPEC: each env gives the tabular index of an observation and the number of states.
    # Hand counts: DST 11 x 10 = 110 (121 with 11 columns) cells; RG 25 cells x 4 bag states;
    # SAR 81 cells x 2^4 rescued masks = 1296.
    env, _ = immorl_jax.make(name, **kw)
    expected = {"dst": 11 * (11 if kw else 10), "rg": 100, "sar": 1296}[name]
    assert env.n_states == expected
    extra = {"dst": 0, "rg": 2, "sar": 4}[name]
    obs = [
        (r, c) + bits
        for r in range(env.rows)
        for c in range(env.cols)
        for bits in itertools.product((0, 1), repeat=extra)
    ]
    idx = np.asarray(jax.vmap(env.state_index)(jnp.asarray(obs, jnp.int32)))
    assert sorted(idx.tolist()) == list(range(expected))
