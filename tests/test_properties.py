"""Property-based tests (hypothesis) of the grid worlds and the region bank (the hypervolume's are
in test_properties_hypervolume.py).

- Environments (SPEC section 2, paper section 5.2; the API in ``immorl_jax.envs.base``): for DST,
  RG and SAR under both layouts, on any seed and any action sequence, (a) the agent stays on the
  grid, never stands on a blocked cell (DST rock as SPEC 2 describes it, typed in
  ``spec_maps``; SAR obstacles) and moves at most one cell a step (RG's attack sends it home);
  (b) every reward is a finite vector with one entry per objective and each episode's return
  lies inside ``env.objective_bounds(params)``, which ``base.GridEnv`` documents as valid for every
  layout; every step costs the time penalty (-1) in DST and SAR; (c) the episode ends by step
  ``max_steps`` and, once ended, stepping is a no-op (state and observation unchanged, reward
  zero, flags kept). Each (env, layout) is one jitted ``lax.scan`` built once per session.
- Region bank (SPEC section 4, paper section 4.1, Table 1): on any simplex point (vertices and
  edges included) ``region_of`` gives a legal region whose labels are the hand-derived
  argmax-membership labels (low up to 0.315, medium up to 0.231/0.38 = 0.6079, high above).
  The region's centroid is the nearest legal centroid *except* when a weight lies in
  (0.6, 0.6079]: there the label is medium but the nearest peak is high's 0.75 (0.6 is the
  midpoint of the peaks 0.45 and 0.75). That is a property of Table 1's sets (medium's falling
  side and high's rising side have different slopes), not of the code; the tests pin it down:
  nearest-centroid where it holds, a hand-worked counterexample and a characterisation where it
  does not.
Default runs are derandomized and small (reproducible, a few seconds beyond the envs' compile);
the ``*_many`` twins, marked ``slow``, run 500+ fresh random examples each (``--slow``).
"""

from __future__ import annotations

import functools
from collections import Counter

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given, settings, target
from hypothesis import strategies as st

import immorl_jax
from immorl_jax import rfpb
from immorl_jax.envs import layouts

from spec_maps import DST_DEPTHS  # SPEC 2 typed apart from the code under test

FAST = settings(max_examples=40, deadline=None, derandomize=True)
MANY = settings(max_examples=500, deadline=None)

# ================================================================= environments (SPEC 2)

MAX_STEPS = 100  # make()'s default (SPEC 2, as MO-Gymnasium)
N_STEPS = 2 * MAX_STEPS  # every episode ends by MAX_STEPS, so half the steps follow its end
ENV_CASES = [(name, layout) for name in ("dst", "rg", "sar") for layout in ("canonical", "random")]
# Hand/SPEC 2: objectives per env, the slot of the time objective (-1 each step), the blocking
# slots (SAR: obstacles are slots 14..23 after 4 victims and 10 fires) and the start cell.
N_OBJECTIVES = {"dst": 2, "rg": 2, "sar": 3}
TIME_OBJECTIVE = {"dst": 0, "sar": 2}
BLOCKING = {"dst": (), "rg": (), "sar": tuple(range(14, 24))}
START = {"dst": (0, 0), "rg": (4, 2), "sar": (0, 0)}
# SPEC 2: "cells below a treasure are rock", treasure i at depth DST_DEPTHS[i] of column i.
DST_ROCK = np.array([[r > d for d in DST_DEPTHS] for r in range(11)])

_TRACES: Counter = Counter()


@functools.lru_cache(maxsize=None)
def _rollout(name: str, layout: str):
    """(env, jitted ``rollout(seed, actions)``), built once per (env, layout).

    ``rollout`` draws the layout, resets and takes ``N_STEPS`` steps without resetting, with a
    fresh key each step; it returns the params, the reset state and the stacked step outputs.
    """
    env, canonical = immorl_jax.make(name, layout=layout)

    def rollout(seed, actions):
        _TRACES[(name, layout)] += 1
        k_layout, k_reset, k_steps = jax.random.split(jax.random.PRNGKey(seed), 3)
        params = layouts.initial_layout(env, k_layout, canonical)
        obs0, state0 = env.reset(k_reset, params)

        def body(state, xs):
            key, action = xs
            obs, state, reward, terminated, truncated = env.step(key, state, action, params)
            return state, (obs, state, reward, terminated, truncated)

        xs = (jax.random.split(k_steps, N_STEPS), actions)
        _, out = jax.lax.scan(body, state0, xs)
        return params, obs0, state0, out

    return env, jax.jit(rollout)


seeds = st.integers(0, 2**31 - 1)
# Any sequence, or runs of one action (which walk into walls and stay on cells, as a fire).
action_lists = st.one_of(
    st.lists(st.integers(0, 3), min_size=N_STEPS, max_size=N_STEPS),
    st.lists(st.tuples(st.integers(0, 3), st.integers(1, 12)), min_size=1, max_size=40).map(
        lambda runs: np.resize(np.concatenate([[a] * k for a, k in runs]), N_STEPS).tolist()
    ),
)


def _check_env(name, layout, seed, actions):
    env, rollout = _rollout(name, layout)
    params, obs0, state0, out = jax.device_get(
        rollout(np.int32(seed), np.asarray(actions, np.int32))
    )
    assert _TRACES[(name, layout)] == 1  # compiled once for every example
    obs, states, reward, terminated, truncated = out
    m = N_OBJECTIVES[name]

    # Reset: the start cell (SPEC 2), step 0, no flags.
    assert tuple(state0.pos) == START[name]
    assert int(state0.t) == 0 and not state0.terminated and not state0.truncated

    # (a) On the grid, off blocked cells, one cell a step at most.
    pos = np.concatenate([state0.pos[None], states.pos])  # (N_STEPS + 1, 2)
    assert np.all((pos[:, 0] >= 0) & (pos[:, 0] < env.rows)), pos
    assert np.all((pos[:, 1] >= 0) & (pos[:, 1] < env.cols)), pos
    assert env.blocking_slots == BLOCKING[name]
    blocked = np.zeros((env.rows, env.cols), bool)
    if name == "dst":
        assert np.array_equal(params.terrain, DST_ROCK)  # rock never moves, in any layout
        blocked |= DST_ROCK
    for slot in BLOCKING[name]:
        blocked[tuple(params.obj_pos[slot])] = True
    on_blocked = blocked[pos[:, 0], pos[:, 1]]
    assert not on_blocked.any(), f"agent on a blocked cell at steps {np.flatnonzero(on_blocked)}"
    jump = np.abs(np.diff(pos, axis=0)).sum(axis=1) > 1
    if name == "rg":  # paper semantics: an attack (enemy -1) puts the agent back home
        sent_home = (reward[:, 1] == -1.0) & np.all(pos[1:] == START["rg"], axis=1)
        jump &= ~sent_home
    assert not jump.any(), f"moved more than one cell at steps {np.flatnonzero(jump)}"

    # (b) Finite rewards of the right shape; the episode's return inside the bounds.
    assert reward.shape == (N_STEPS, m) and reward.dtype == np.float32
    assert np.all(np.isfinite(reward))
    lo, hi = (np.asarray(b, np.float64) for b in env.objective_bounds(params))
    assert lo.shape == hi.shape == (m,)
    episode_return = reward.astype(np.float64).sum(axis=0)  # one episode: no reset, ends by 100
    assert np.all(lo <= episode_return) and np.all(episode_return <= hi), (episode_return, lo, hi)
    for i in range(m):  # steer the search towards returns at the bounds
        target(float((hi[i] - episode_return[i]) / (hi[i] - lo[i])), label=f"objective {i} low")
        target(float((episode_return[i] - lo[i]) / (hi[i] - lo[i])), label=f"objective {i} high")

    # (c) Ends by max_steps; then a no-op with the flags kept.
    assert np.array_equal(terminated, states.terminated)
    assert np.array_equal(truncated, states.truncated)
    done = terminated | truncated
    assert done.any()
    end = int(np.argmax(done))  # index of the step that ends the episode
    assert end < MAX_STEPS
    assert not terminated[:end].any() and not truncated[:end].any()
    assert bool(truncated[end]) == (end + 1 == MAX_STEPS)  # truncated exactly at step 100
    np.testing.assert_array_equal(states.t[: end + 1], np.arange(1, end + 2))
    if name in TIME_OBJECTIVE:
        assert np.all(reward[: end + 1, TIME_OBJECTIVE[name]] == -1.0)
    after = slice(end + 1, None)
    assert np.all(reward[after] == 0.0)
    assert np.all(terminated[after] == terminated[end]) and np.all(truncated[after] == truncated[end])
    for leaf in jax.tree_util.tree_leaves((obs, states)):
        assert np.all(leaf[after] == leaf[end]), "state or observation changed after the end"


@pytest.mark.parametrize("name, layout", ENV_CASES)
@FAST
@given(seed=seeds, actions=action_lists)
def test_env_invariants(name, layout, seed, actions):
    _check_env(name, layout, seed, actions)


@pytest.mark.slow
@pytest.mark.parametrize("name, layout", ENV_CASES)
@MANY
@given(seed=seeds, actions=action_lists)
def test_env_invariants_many(name, layout, seed, actions):
    _check_env(name, layout, seed, actions)


# ================================================================= region bank (SPEC 4)

B = (0.18, 0.45, 0.75)  # Table 1's peaks: the centroid coordinates of low, medium, high
# Hand: low/medium cross where (0.35 - w)/0.17 = (w - 0.28)/0.17, w = 0.315 (a tie, which goes
# to low); medium/high where (0.65 - w)/0.2 = (w - 0.57)/0.18, w = 0.231/0.38 = 0.60789...
CROSS_LM, CROSS_MH = 0.315, 0.231 / 0.38
# Hand: a weight's nearest peak changes at the midpoints of the peaks, (0.18 + 0.45)/2 = 0.315
# (equal to CROSS_LM) and (0.45 + 0.75)/2 = 0.6 (below CROSS_MH).
MID_LM, MID_MH = (B[0] + B[1]) / 2, (B[1] + B[2]) / 2
# region_of labels in float32: closer than this to a crossing its label may differ from the
# exact one (and a distance tie at a midpoint may break either way).
EPS = 1e-6

_TABLES = {m: rfpb.regions(m) for m in (2, 3, 4)}
_REGION_OF = {
    m: jax.jit(functools.partial(rfpb.region_of, region_table=_TABLES[m])) for m in (2, 3, 4)
}


def _hand_labels(w):
    """Argmax-membership labels from the hand-derived crossings (0 low, 1 medium, 2 high)."""
    return tuple(0 if x <= CROSS_LM else 1 if x <= CROSS_MH else 2 for x in w)


def _near(w, points):
    return any(abs(x - p) < EPS for x in w for p in points)


@st.composite
def simplex_points(draw):
    """A point of the simplex for M in 2..4: a vertex, a point of an edge, any point, or one
    with a weight just off a label crossing or a peaks' midpoint (10^-5.5 to 10^-2 away)."""
    m = draw(st.integers(2, 4))
    kind = draw(st.sampled_from(["vertex", "edge", "any", "near"]))
    w = np.zeros(m)
    if kind == "vertex":
        w[draw(st.integers(0, m - 1))] = 1.0
    elif kind == "edge":
        i, j = draw(st.permutations(range(m)))[:2]
        t = draw(st.floats(0.0, 1.0))
        w[i], w[j] = t, 1.0 - t
    elif kind == "any":
        x = np.asarray(draw(st.lists(st.floats(0.0, 1.0), min_size=m, max_size=m)))
        w = x / x.sum() if x.sum() > 1e-3 else np.full(m, 1.0 / m)
    else:
        near = draw(st.sampled_from([CROSS_LM, MID_MH, CROSS_MH]))
        wi = near + draw(st.sampled_from([-1.0, 1.0])) * 10 ** draw(st.floats(-5.5, -2.0))
        w = _fill(draw, m, draw(st.integers(0, m - 1)), wi)
    return w


def _fill(draw, m, i, wi):
    """A simplex point with weight ``wi`` at ``i``, the rest spread by drawn proportions."""
    rest = np.asarray(draw(st.lists(st.floats(0.0, 1.0), min_size=m - 1, max_size=m - 1)))
    rest = rest / rest.sum() if rest.sum() > 1e-3 else np.full(m - 1, 1.0 / (m - 1))
    return np.insert(rest * (1.0 - wi), i, wi)


@st.composite
def band_points(draw):
    """A simplex point with one weight in (0.6, 0.6079): medium, but nearest high's peak."""
    m = draw(st.integers(2, 4))
    return _fill(draw, m, draw(st.integers(0, m - 1)), draw(st.floats(MID_MH + EPS, CROSS_MH - EPS)))


def _region_and_distances(w):
    m = len(w)
    table = _TABLES[m]
    idx = int(_REGION_OF[m](jnp.asarray(w, jnp.float32)))
    d2 = np.sum((rfpb.centroids(table) - w) ** 2, axis=1)  # float64, every legal region
    return table, idx, d2


def _check_region(w):
    assert abs(w.sum() - 1.0) < 1e-12 and np.all(w >= 0)
    table, idx, d2 = _region_and_distances(w)
    assert 0 <= idx < len(table)
    labels = tuple(table[idx].tolist())
    if not _near(w, (CROSS_LM, CROSS_MH)):
        assert labels == _hand_labels(w), (w, labels)
    # Nearest centroid: holds unless a weight is in (0.6, 0.6079] (see the module docstring;
    # ``test_nearest_centroid_fails_in_the_band`` covers those points).
    in_band = any(MID_MH < x <= CROSS_MH for x in w)
    if not in_band and not _near(w, (CROSS_LM, MID_MH, CROSS_MH)):
        assert d2[idx] <= d2.min() + 1e-9, (w, labels, table[np.argmin(d2)])


@settings(FAST, max_examples=300)  # cheap: one jitted call an example
@given(simplex_points())
@example(np.array([1.0, 0.0]))
@example(np.array([0.5, 0.5]))
@example(np.array([1 / 3, 1 / 3, 1 / 3]))
@example(np.array([0.0, 0.0, 0.0, 1.0]))
@example(np.array([0.25, 0.25, 0.25, 0.25]))
def test_region_labels_and_nearest_centroid(w):
    _check_region(w)


@pytest.mark.slow
@settings(MANY, max_examples=2000)
@given(simplex_points())
def test_region_labels_and_nearest_centroid_many(w):
    _check_region(w)


def test_nearest_centroid_fails_in_the_band_by_hand():
    # Hand: w = (0.605, 0.395). Memberships of 0.605: medium (0.65 - 0.605)/0.2 = 0.225, high
    # (0.605 - 0.57)/0.18 = 0.194, so medium; 0.395 is medium (low 0). Region (M, M), index 1
    # of [(L,H), (M,M), (M,H), (H,L), (H,M)], centroid (0.45, 0.45): squared distance
    # 0.155^2 + 0.055^2 = 0.02705. But (H, M), index 4, centroid (0.75, 0.45) is nearer:
    # 0.145^2 + 0.055^2 = 0.02405.
    table, idx, d2 = _region_and_distances(np.array([0.605, 0.395]))
    assert idx == 1 and tuple(table[idx]) == (1, 1)
    np.testing.assert_allclose(d2[[1, 4]], [0.02705, 0.02405], atol=1e-12)
    assert int(np.argmin(d2)) == 4


def _check_band(w):
    # In the band the nearest legal centroid is the one of the nearest-peak labels (hand: low
    # below 0.315, medium below 0.6, high above), which put high where argmax puts medium; the
    # region's own centroid is strictly farther.
    table, idx, d2 = _region_and_distances(w)
    if _near(w, (CROSS_LM, MID_MH)):
        return
    nearest_peak = tuple(0 if x < MID_LM else 1 if x < MID_MH else 2 for x in w)
    rows = {tuple(r): i for i, r in enumerate(table.tolist())}
    assert tuple(table[idx].tolist()) == _hand_labels(w)
    assert nearest_peak in rows  # hand: the others sum to < 0.4, so high + the rest is legal
    assert int(np.argmin(d2)) == rows[nearest_peak]
    assert d2[idx] > d2.min() + 1e-9


@FAST
@given(band_points())
def test_nearest_centroid_fails_in_the_band(w):
    _check_band(w)


@pytest.mark.slow
@MANY
@given(band_points())
def test_nearest_centroid_fails_in_the_band_many(w):
    _check_band(w)
