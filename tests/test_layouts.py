"""Layouts (SPEC section 2): the canonical maps, random layouts, the non-stationary relocation,
and the registry's errors.

Expected values come from SPEC section 2 (maps, counts, the 25%-rounded-up rule, "free cells
only", "every victim, treasure and resource reachable") and from hand counts noted per test.
Reachability is checked with our own numpy BFS, independent of ``layouts.reachable_cells``.
"""

from __future__ import annotations

import math
from collections import deque

import jax
import numpy as np
import pytest

import immorl_jax
from immorl_jax.envs import layouts

N_LAYOUT_KEYS = 200

# SPEC section 2 maps, typed here.
from spec_maps import DST_CONCAVE, DST_DEPTHS, SAR_GRID  # noqa: E402

RG_OBJECTS = {"gold": (0, 2), "gem": (1, 4), "enemies": {(1, 2), (0, 3)}, "home": (4, 2)}

# Object counts (SPEC) and ceil(25%) of them: DST 10 -> 3, RG 4 -> 1, SAR 24 -> 6.
N_OBJECTS = {"dst": 10, "rg": 4, "sar": 24}
N_MOVE = {"dst": 3, "rg": 1, "sar": 6}

# Which object slots are goals / blockers / episode-ending stops, by SPEC's kinds:
# DST: every slot a treasure (goal and stop); RG: gold, gem goals; SAR: victims goals,
# obstacles blockers. The slot order is the env's (sar.py: victims, fires, obstacles).
SAR_VICTIMS = slice(0, 4)
SAR_FIRES = slice(4, 14)
SAR_OBSTACLES = slice(14, 24)


def _cells(arr):
    return {tuple(map(int, x)) for x in np.asarray(arr)}


def _bfs_reach(shape, start, blocked, stop):
    """Our own BFS: cells reachable from ``start`` over 4 moves, never entering ``blocked``
    and never leaving a ``stop`` cell (a DST treasure ends the episode)."""
    rows, cols = shape
    seen = {start}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell in stop and cell != start:
            continue
        r, c = cell
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            nxt = (r + dr, c + dc)
            if 0 <= nxt[0] < rows and 0 <= nxt[1] < cols and nxt not in blocked and nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return seen


def _check_layout(name, env, params, obj_pos):
    """Every SPEC rule for one layout's object positions (an (n, 2) array)."""
    obj = np.asarray(obj_pos)
    n = N_OBJECTS[name]
    assert obj.shape == (n, 2)
    # on the grid
    assert (obj[:, 0] >= 0).all() and (obj[:, 0] < env.rows).all()
    assert (obj[:, 1] >= 0).all() and (obj[:, 1] < env.cols).all()
    cells = [tuple(map(int, x)) for x in obj]
    assert len(set(cells)) == n, "two objects share a cell"
    start = tuple(map(int, np.asarray(params.start)))
    assert start not in cells, "an object on the start cell"
    terrain = np.asarray(params.terrain)
    assert not any(terrain[c] for c in cells), "an object on rock"
    # reachability of every goal (our BFS)
    blocked = {tuple(x) for x in np.argwhere(terrain)}
    stop = set()
    if name == "dst":
        goals = cells
        stop = set(cells)
    elif name == "rg":
        goals = cells[:2]  # gold, gem
    else:
        goals = cells[SAR_VICTIMS]
        blocked |= set(cells[SAR_OBSTACLES])
    reach = _bfs_reach((env.rows, env.cols), start, blocked, stop)
    for g in goals:
        assert g in reach, f"goal {g} unreachable in layout {cells}"


NAMES = ["dst", "rg", "sar"]
_JIT = {}


def _fns(env):
    """(random_layout, relocate), each jit(vmap) over keys with params shared: one compile
    per env, reused by every test (compiling these loops costs seconds on 2 cores)."""
    if env not in _JIT:
        _JIT[env] = (
            jax.jit(jax.vmap(lambda k, p: layouts.random_layout(env, k, p), in_axes=(0, None))),
            jax.jit(jax.vmap(lambda k, p: layouts.relocate(env, k, p), in_axes=(0, None))),
        )
    return _JIT[env]


@pytest.fixture(scope="module", params=NAMES)
def drawn(request):
    """200 random layouts and 200 relocations (of the canonical and of a random layout)."""
    name = request.param
    env, params = immorl_jax.make(name)
    rand_fn, reloc_fn = _fns(env)
    keys = jax.random.split(jax.random.PRNGKey(42), N_LAYOUT_KEYS)
    rand = rand_fn(keys, params)
    reloc = reloc_fn(keys, params)
    first = jax.tree_util.tree_map(lambda x: x[0], rand)
    reloc2 = reloc_fn(jax.random.split(jax.random.PRNGKey(7), N_LAYOUT_KEYS), first)
    return name, env, params, rand, reloc, first, reloc2


def test_random_layouts_obey_spec(drawn):
    name, env, params, rand, *_ = drawn
    obj = np.asarray(rand.obj_pos)
    for i in range(N_LAYOUT_KEYS):
        _check_layout(name, env, params, obj[i])


def test_random_layouts_keep_terrain_values_and_start(drawn):
    # SPEC: "values kept"; terrain (DST rock) never moves; the start stays.
    name, env, params, rand, *_ = drawn
    for field in ("terrain", "start") + (("values",) if name == "dst" else ()):
        got = np.asarray(getattr(rand, field))
        want = np.asarray(getattr(params, field))
        assert (got == want[None]).all(), field


def test_random_layouts_differ_by_key(drawn):
    name, env, params, rand, *_ = drawn
    obj = np.asarray(rand.obj_pos)
    distinct = {o.tobytes() for o in obj}
    if name == "rg":
        # RG's guarded rule (envs.rg.ResourceGathering.random_objects): 4 corners x which
        # resource (2) x the other resource's cell (25 - home - the corner and its 2 guards =
        # 21) = 168 placements, by hand; 200 uniform draws of 168 are expected to show
        # 168 (1 - (167/168)^200) = 117.5 distinct ones (sd about 4).
        assert 100 <= len(distinct) <= 168
    else:
        # DST's 10 treasures and SAR's 24 objects have far more placements than draws: < 0.1
        # repeat expected in 200 draws.
        assert len(distinct) >= N_LAYOUT_KEYS - 2
    canon = np.asarray(params.obj_pos)
    assert sum(np.array_equal(o, canon) for o in obj) <= 1
    # every slot moves somewhere in some layout
    assert (obj != canon[None]).any(axis=2).any(axis=0).all()


def test_random_layout_same_key_same_layout(drawn):
    name, env, params, rand, *_ = drawn
    key = jax.random.split(jax.random.PRNGKey(42), N_LAYOUT_KEYS)[3]
    again = np.asarray(_fns(env)[0](jax.numpy.stack([key] * N_LAYOUT_KEYS), params).obj_pos)
    for row in again:
        np.testing.assert_array_equal(row, np.asarray(rand.obj_pos)[3])


@pytest.mark.parametrize("which", ["from_canonical", "from_random"])
def test_relocate_moves_ceil_quarter_to_empty_cells(drawn, which):
    name, env, params, _, reloc, first, reloc2 = drawn
    before = np.asarray((params if which == "from_canonical" else first).obj_pos)
    after = np.asarray((reloc if which == "from_canonical" else reloc2).obj_pos)
    n = N_OBJECTS[name]
    assert N_MOVE[name] == math.ceil(0.25 * n)  # SPEC: 25% of the objects, rounded up
    old_cells = _cells(before)
    moved_slots = np.zeros(n, int)
    for i in range(N_LAYOUT_KEYS):
        moved = (after[i] != before).any(axis=1)
        assert moved.sum() == N_MOVE[name], f"layout {i}: {moved.sum()} objects moved"
        moved_slots += moved
        # each moved object lands on a cell that held no object before the move
        for cell in after[i][moved]:
            assert tuple(map(int, cell)) not in old_cells
        _check_layout(name, env, params, after[i])
    # the objects to move are drawn: over 200 draws every slot moves at least once
    # (P(a slot never moves) = (1 - k/n)^200 < 1e-24), and none moves in every draw.
    assert (moved_slots > 0).all(), moved_slots
    assert (moved_slots < N_LAYOUT_KEYS).all(), moved_slots
    # different keys, different relocations. RG can only move 1 of 4 objects to one of
    # 25 - 1 (home) - 4 (occupied) = 20 cells: 80 outcomes, ~73 distinct expected in 200 draws.
    distinct = len({a.tobytes() for a in after})
    assert distinct >= (50 if name == "rg" else N_LAYOUT_KEYS - 5), distinct


def test_relocate_keeps_kinds_and_values(drawn):
    name, env, params, _, reloc, *_ = drawn
    for field in ("terrain", "start") + (("values",) if name == "dst" else ()):
        assert (np.asarray(getattr(reloc, field)) == np.asarray(getattr(params, field))[None]).all()


def test_goals_reachable_agrees_with_our_bfs_on_blocked_layouts():
    # A SAR layout with victim (0,8) walled in by obstacles at (0,7) and (1,8): our BFS says
    # unreachable, so `goals_reachable` must say False; the canonical map says True.
    env, params = immorl_jax.make("sar")
    obj = np.asarray(params.obj_pos).copy()
    assert tuple(obj[0]) == (0, 8)
    # move two obstacles onto (0,7) (a fire in the canonical map) and (1,8); move that fire away
    fire_07 = [i for i in range(4, 14) if tuple(obj[i]) == (0, 7)][0]
    obj[fire_07] = (2, 2)
    obj[14] = (0, 7)
    obj[15] = (1, 8)
    walled = params.replace(obj_pos=jax.numpy.asarray(obj))
    cells = [tuple(x) for x in obj]
    reach = _bfs_reach((9, 9), (0, 0), set(cells[SAR_OBSTACLES]), set())
    assert (0, 8) not in reach
    reachable = jax.jit(lambda p: layouts.goals_reachable(env, p))  # one compile, two calls
    assert not bool(reachable(walled))
    assert bool(reachable(params))
    # and relocate never returns such a layout: a draw that leaves (0,8) walled in (most of
    # them: only 6 of 24 objects move) is drawn again
    keys = jax.random.split(jax.random.PRNGKey(0), N_LAYOUT_KEYS)
    out = np.asarray(_fns(env)[1](keys, walled).obj_pos)
    for o in out:
        cells = [tuple(map(int, x)) for x in o]
        assert set(cells[SAR_VICTIMS]) <= _bfs_reach((9, 9), (0, 0), set(cells[SAR_OBSTACLES]), set())


# ------------------------------------------------------------------ initial_layout
@pytest.mark.parametrize("name", ["dst", "rg", "sar"])
def test_initial_layout_canonical_is_unchanged(name):
    env, params = immorl_jax.make(name)
    assert env.layout == "canonical"
    out = layouts.initial_layout(env, jax.random.PRNGKey(3), params)
    for a, b in zip(jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("name", ["dst", "rg", "sar"])
def test_initial_layout_random_draws_a_layout(name):
    env, params = immorl_jax.make(name, layout="random")
    assert env.layout == "random"
    keys = jax.random.split(jax.random.PRNGKey(11), 8)
    outs = jax.jit(jax.vmap(lambda k: layouts.initial_layout(env, k, params)))(keys)
    obj = np.asarray(outs.obj_pos)
    assert len({o.tobytes() for o in obj}) == 8
    for o in obj:
        _check_layout(name, env, params, o)


# ------------------------------------------------------------------ canonical maps (SPEC)
@pytest.mark.parametrize("columns", [10, 11])
def test_dst_canonical_map(columns):
    env, params = immorl_jax.make("dst", columns=columns)
    assert (env.rows, env.cols) == (11, columns)
    assert tuple(np.asarray(params.start)) == (0, 0)
    # treasure i at depth DEPTHS[i] of column i, values 1..124 (SPEC)
    assert [tuple(x) for x in np.asarray(params.obj_pos)] == [(d, c) for c, d in enumerate(DST_DEPTHS)]
    np.testing.assert_allclose(np.asarray(params.values), DST_CONCAVE)
    # rock exactly below every treasure; the 11th column (if any) is open water
    want = np.zeros((11, columns), bool)
    for c, d in enumerate(DST_DEPTHS):
        want[d + 1 :, c] = True
    np.testing.assert_array_equal(np.asarray(params.terrain), want)
    assert np.asarray(params.terrain).sum() == 49  # hand: 9+8+7+6+6+6+3+3+1+0


def test_dst_convex_values():
    _, params = immorl_jax.make("dst", values="convex")
    np.testing.assert_allclose(
        np.asarray(params.values), [0.7, 8.2, 11.5, 14.0, 15.1, 16.1, 19.6, 20.3, 22.4, 23.7], rtol=1e-6
    )


def test_rg_canonical_map():
    env, params = immorl_jax.make("rg")
    assert (env.rows, env.cols) == (5, 5)
    obj = [tuple(x) for x in np.asarray(params.obj_pos)]
    assert obj[0] == RG_OBJECTS["gold"] and obj[1] == RG_OBJECTS["gem"]
    assert set(obj[2:]) == RG_OBJECTS["enemies"]
    assert tuple(np.asarray(params.start)) == RG_OBJECTS["home"]
    assert not np.asarray(params.terrain).any()
    assert abs(float(params.attack_prob) - 0.1) < 1e-7
    assert not bool(params.attack_ends_episode)
    assert bool(immorl_jax.make("rg", attack_ends_episode=True)[1].attack_ends_episode)


def test_sar_canonical_map():
    env, params = immorl_jax.make("sar")
    assert (env.rows, env.cols) == (9, 9)
    obj = [tuple(map(int, x)) for x in np.asarray(params.obj_pos)]
    assert len(obj) == 24
    victims, fires, obstacles = set(obj[SAR_VICTIMS]), set(obj[SAR_FIRES]), set(obj[SAR_OBSTACLES])
    # SPEC: 4 victims, 10 fires, 10 obstacles at the map's cells
    assert len(victims) == 4 and len(fires) == 10 and len(obstacles) == 10
    assert victims == _cells(np.argwhere(SAR_GRID == "H"))
    assert fires == _cells(np.argwhere(SAR_GRID == "F"))
    assert obstacles == _cells(np.argwhere(SAR_GRID == "O"))
    assert tuple(np.asarray(params.start)) == (0, 0)
    assert int(params.death_min) == 20 and int(params.death_max) == 60


# ------------------------------------------------------------------ registry errors
def test_unknown_env_name_lists_known_names():
    with pytest.raises(ValueError) as err:
        immorl_jax.make("nope")
    msg = str(err.value)
    assert "nope" in msg
    for known in ("'dst'", "'rg'", "'sar'"):
        assert known in msg


def test_close_env_name_gets_a_suggestion():
    with pytest.raises(ValueError, match=r"did you mean 'dst'"):
        immorl_jax.make("dts")


def test_unknown_override_is_named():
    with pytest.raises(ValueError) as err:
        immorl_jax.make("dst", colums=11)
    assert "colums" in str(err.value)
    assert "columns" in str(err.value)  # suggests the close, allowed one
    with pytest.raises(ValueError, match="columns"):
        immorl_jax.make("rg", columns=11)  # a DST-only override


def test_unknown_layout_raises():
    with pytest.raises(ValueError, match="randm"):
        immorl_jax.make("dst", layout="randm")


def test_aliases_build_the_same_env():
    for alias, name in (
        ("deep-sea-treasure", "dst"),
        ("resource-gathering", "rg"),
        ("search-and-rescue", "sar"),
    ):
        assert immorl_jax.make(alias)[0] == immorl_jax.make(name)[0]
