"""``immorl_jax.evaluate.score_policy``: any policy scored on SPEC 7's scale, on ``reproduce``'s
runs and test preferences (docs/scores.md).

DST is deterministic, so a fixed rule's value is known by hand from the run's layout (SPEC 2's
rewards: ``[time, treasure] = [-1, value on arrival]`` each step, the episode ends on any
treasure, truncated after ``max_steps = 100``; undiscounted, as the oracle's horizon). The hand
values below are plain arithmetic on the layouts the function reports, never its own numbers.
Every DST call uses 2 runs and the default 10 preferences, so they share one compiled oracle.
"""

import glob
import inspect
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax import evaluate, oracle
from immorl_jax.evaluate import score_policy
from immorl_jax.experiments import reproduce

GridWorldEnv = pytest.importorskip("immorl_jax.interop").GridWorldEnv

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUNS = 2
ROWS, COLS, MAX_STEPS = 11, 10, 100
# SPEC 2: treasure slot i's value (concave DST); random layouts move the cells, not the values
VALUES = (1.0, 2.0, 3.0, 5.0, 8.0, 16.0, 24.0, 50.0, 74.0, 124.0)
# SPEC 2: the rock under Vamplew's treasures (depths 1, 2, 3, 4, 4, 4, 7, 7, 9, 10 of columns
# 0..9): column 0 is rock from row 2 down
DEPTHS = (1, 2, 3, 4, 4, 4, 7, 7, 9, 10)

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def always(a):
    return lambda obs, w: a


@pytest.fixture(scope="module")
def right():
    return score_policy(always(RIGHT), "dst", runs=RUNS, episodes=1)


def treasure_at(layout, cell):
    """The slot of the treasure on ``cell`` in a (10, 2) layout, or None."""
    hits = [s for s, c in enumerate(np.asarray(layout).tolist()) if tuple(c) == cell]
    return hits[0] if hits else None


def hand_return_always_right(layout):
    """'Always right' from the start (0, 0) walks row 0 (no rock there): the first treasure at
    (0, c), c = 1..9, is reached after c steps, return (-c, value); with none the submarine ends
    at the east wall, pushing into it until the cap: (-100, 0). E.g. run 0 of key 0 has slot 2
    (value 3) at (0, 7): (-7, 3), so w = (0.663, 0.337) gives -7 * 0.663 + 3 * 0.337 = -3.63."""
    for c in range(1, COLS):
        s = treasure_at(layout, (0, c))
        if s is not None:
            return np.array([-float(c), VALUES[s]])
    return np.array([-float(MAX_STEPS), 0.0])


def hand_return_always_down(layout):
    """'Always down' from (0, 0): (1, 0) is the only free cell below (rock from row 2 in column
    0); a treasure there is reached in 1 step, return (-1, value), else the submarine sits on
    (1, 0) until the cap: (-100, 0)."""
    assert DEPTHS[0] == 1  # the rock of column 0 starts at row 2
    s = treasure_at(layout, (1, 0))
    return np.array([-1.0, VALUES[s]]) if s is not None else np.array([-float(MAX_STEPS), 0.0])


# ----------------------------------------------------------------------------- hand values
def test_always_right_value_by_hand(right):
    r = right
    assert r["env"] == "dst" and r["value"].shape == r["cells"].shape == (RUNS, 10)
    assert r["layouts"].shape == (RUNS, 10, 2)
    hand = np.stack([hand_return_always_right(layout) for layout in r["layouts"]])  # (runs, 2)
    assert (hand[:, 0] > -MAX_STEPS).any(), "no run reaches a treasure: a weak test"
    np.testing.assert_allclose(r["vector"], np.broadcast_to(hand[:, None, :], r["vector"].shape))
    np.testing.assert_allclose(r["value"], hand @ r["preferences"].T, rtol=0, atol=1e-9)
    # the score formula of SPEC 7 on the returned references
    np.testing.assert_allclose(r["cells"], (r["value"] - r["random"]) / (r["oracle"] - r["random"]), atol=1e-12)
    # each run's score, SPEC 7's run score: the ratio of the sums over its preferences
    gained = r["value"].sum(axis=1) - r["random"].sum(axis=1)
    np.testing.assert_allclose(r["score"], gained / (r["oracle"].sum(axis=1) - r["random"].sum(axis=1)))
    # a fixed move can be optimal: run 1 of key 0 has 50 three cells east of the start, the
    # best reach when time weighs 0.97; elsewhere it falls short
    assert (r["cells"] <= 1 + 1e-9).all() and (r["cells"] < 1 - 1e-6).any()
    agg = r["aggregates"]
    assert agg["cells"] == RUNS * 10 and agg["degenerate"] == 0
    assert agg["iqm_ci"][0] <= agg["iqm"] <= agg["iqm_ci"][1]


def test_always_down_value_by_hand():
    r = score_policy(always(DOWN), "dst", runs=RUNS, episodes=1)
    hand = np.stack([hand_return_always_down(layout) for layout in r["layouts"]])
    np.testing.assert_allclose(r["value"], hand @ r["preferences"].T, rtol=0, atol=1e-9)
    assert (r["cells"] < 1 - 1e-6).all()


def test_the_oracles_own_policy_scores_one(right):
    """Each run's agent follows the DP's optimal actions (``oracle.optimal_policy``) on that run's
    layout: every cell is 1."""
    env, params = immorl_jax.make("dst", layout="random")
    worlds = evaluate.layouts("dst", runs=RUNS)
    np.testing.assert_array_equal(np.stack([np.asarray(p.obj_pos) for p in worlds]), right["layouts"])

    def agent(layout):
        plans = {}

        def plan(w):
            # DST is deterministic: walk the time-indexed DP actions from the start once, and
            # keep the action taken at each cell (the optimal path visits a cell at most once)
            policy = oracle.optimal_policy(env, layout, w)
            walk = GridWorldEnv("dst", params=layout)
            obs, _ = walk.reset(seed=0)
            out = {}
            for t in range(env.max_steps):
                cell = tuple(int(x) for x in obs)
                assert cell not in out
                out[cell] = int(policy.action[t, int(env.state_index(obs))])
                obs, _, terminated, truncated, _ = walk.step(out[cell])
                if terminated or truncated:
                    break
            return out

        def act(obs, w):
            k = np.asarray(w).tobytes()
            if k not in plans:
                plans[k] = plan(w)
            return plans[k][tuple(int(x) for x in obs)]

        return act

    r = score_policy([agent(p) for p in worlds], "dst", runs=RUNS, episodes=1)
    np.testing.assert_allclose(r["cells"], 1.0, atol=1e-6)
    np.testing.assert_allclose(r["value"], r["oracle"], atol=1e-9)


def test_a_uniformly_random_act_scores_near_zero():
    rng = np.random.default_rng(0)
    r = score_policy(lambda obs, w: int(rng.integers(4)), "dst", runs=RUNS, episodes=10)
    assert abs(float(np.mean(r["cells"]))) < 0.3  # 200 episodes against the exact random value


def test_the_canonical_layout_plays_the_papers_map_in_every_run():
    """``layout="canonical"``: every run plays Vamplew's map, treasure i at (DEPTHS[i], i) (SPEC
    2), with its hand values: 'always down' reaches the value-1 treasure below the start in one
    step, (-1, 1); 'always right' walks row 0, which holds no treasure, to the cap, (-100, 0);
    the optimum at w is the best of the ten shortest trips, w . (-(DEPTHS[i] + i), VALUES[i])
    (each treasure ends the episode, so no return holds two)."""
    down = score_policy(always(DOWN), "dst", runs=RUNS, episodes=1, layout="canonical")
    right = score_policy(always(RIGHT), "dst", runs=RUNS, episodes=1, layout="canonical")
    canonical = [[d, c] for c, d in enumerate(DEPTHS)]
    for r in (down, right):
        assert r["layout"] == "canonical"
        np.testing.assert_array_equal(r["layouts"], np.broadcast_to(canonical, (RUNS, 10, 2)))
    np.testing.assert_array_equal(evaluate.layouts("dst", runs=RUNS, layout="canonical")[1].obj_pos, canonical)
    prefs = down["preferences"]
    np.testing.assert_array_equal(prefs, right["preferences"])  # the same fixed set as the default layout's
    np.testing.assert_allclose(down["vector"], np.broadcast_to([-1.0, 1.0], (RUNS, 10, 2)))
    np.testing.assert_allclose(down["value"], np.broadcast_to(prefs @ [-1.0, 1.0], (RUNS, 10)), atol=1e-9)
    np.testing.assert_allclose(right["value"], np.broadcast_to(prefs @ [-100.0, 0.0], (RUNS, 10)), atol=1e-9)
    trips = np.array([[-(d + c), VALUES[c]] for c, d in enumerate(DEPTHS)])  # (10, 2): steps and value
    best = (prefs @ trips.T).max(axis=1)
    np.testing.assert_allclose(down["oracle"], np.broadcast_to(best, (RUNS, 10)), atol=1e-4)
    np.testing.assert_array_equal(down["oracle"], right["oracle"])
    np.testing.assert_array_equal(down["random"][0], down["random"][1])  # one layout, one reference
    # the default is still reproduce's rule (random layouts), which moves treasures off the map
    assert evaluate.layouts("dst", runs=RUNS)[0].obj_pos.tolist() != canonical


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("returned", [7, -1, 1.5, float("nan"), "up", np.array([0, 1]), None, True, np.float32(2.0)])
def test_a_bad_action_names_act(returned):
    with pytest.raises(ValueError, match=r"\bact\b") as e:
        score_policy(lambda obs, w: returned, "dst", runs=RUNS, episodes=1)
    msg = str(e.value)
    assert "0..3" in msg and "run 0, preference 0, episode 0, step 0" in msg
    if isinstance(returned, int) and not isinstance(returned, bool):
        assert str(returned) in msg


def test_bad_act_objects_and_names():
    with pytest.raises(ValueError, match="act must be a callable"):
        score_policy(3, "dst", runs=RUNS)
    with pytest.raises(ValueError, match="2 callables"):
        score_policy([always(0)] * 3, "dst", runs=RUNS)
    with pytest.raises(ValueError, match="env_name='dsst' is not known; allowed values: ") as e:
        score_policy(always(0), "dsst", runs=RUNS)
    assert all(repr(n) in str(e.value) for n in immorl_jax.envs.names()) and "did you mean 'dst'" in str(e.value)
    with pytest.raises(ValueError, match="env_name"):
        evaluate.layouts("nowhere")
    with pytest.raises(ValueError, match="non-stationary.*not supported"):
        score_policy(always(0), "dst", condition="non-stationary")
    with pytest.raises(ValueError, match="condition='moving' is not known"):
        score_policy(always(0), "dst", condition="moving")
    with pytest.raises(ValueError, match="layout='grid' is not known"):
        score_policy(always(0), "dst", layout="grid")
    with pytest.raises(ValueError, match="layout"):
        evaluate.layouts("dst", layout="fixed")
    for field, kwargs in (("runs", {"runs": 0}), ("episodes", {"episodes": 1.5}), ("key", {"key": "0"})):
        with pytest.raises(ValueError, match=field):
            score_policy(always(0), "dst", **kwargs)


@pytest.mark.parametrize("prefs, match", [
    ([[0.5, 0.4]], "sum to 1.*row 0 sums to 0.9"),
    ([[0.5, 0.5], [0.45, 0.45]], "row 1 sums to 0.9"),
    ([[0.2, 0.3, 0.5]], "2 columns"),
    ([[float("nan"), 1.0]], "finite"),
    ([[-0.5, 1.5]], ">= 0"),
    ([0.5, 0.5], r"\(n, M\)"),
    ("even", "array of numbers"),
])
def test_bad_preferences_name_the_field(prefs, match):
    with pytest.raises(ValueError, match="preferences") as e:
        score_policy(always(0), "dst", preferences=prefs, runs=RUNS)
    assert e.match(match)


# ----------------------------------------------------------------------------- any kind of act
def test_a_jax_act_equals_the_numpy_one(right):
    r = score_policy(lambda obs, w: jnp.int32(RIGHT), "dst", runs=RUNS, episodes=1)
    for k in ("value", "cells", "oracle", "random", "score"):
        np.testing.assert_array_equal(r[k], right[k])
    # a jitted rule that reads obs and w: down at column 0 while w favours treasure, else right
    rule = jax.jit(lambda obs, w: jnp.where((obs[1] == 0) & (w[1] > 0.5), DOWN, RIGHT))
    plain = lambda obs, w: DOWN if obs[1] == 0 and w[1] > 0.5 else RIGHT  # noqa: E731
    a = score_policy(rule, "dst", runs=RUNS, episodes=1)
    b = score_policy(plain, "dst", runs=RUNS, episodes=1)
    np.testing.assert_array_equal(a["value"], b["value"])


def test_given_preferences_and_an_agent_per_run():
    prefs = np.array([[0.5, 0.5], [0.1, 0.9]] * 5)  # ten rows: the compiled oracle of the other calls
    r = score_policy([always(RIGHT), always(DOWN)], "deep-sea-treasure", preferences=prefs, runs=RUNS, episodes=1)
    np.testing.assert_array_equal(r["preferences"], prefs)
    assert r["env"] == "dst"
    hand = np.stack([hand_return_always_right(r["layouts"][0]), hand_return_always_down(r["layouts"][1])])
    np.testing.assert_allclose(r["value"], hand @ prefs.T, atol=1e-9)


# ----------------------------------------------------------------------------- the runs are reproduce's
def test_the_defaults_are_reproduces():
    params = inspect.signature(reproduce.paper_jobs).parameters
    assert (params["seeds"].default, params["key"].default) == (evaluate.REPRODUCE_RUNS, evaluate.REPRODUCE_KEY)
    sig = inspect.signature(score_policy).parameters
    assert (sig["runs"].default, sig["key"].default) == (evaluate.REPRODUCE_RUNS, evaluate.REPRODUCE_KEY)


def test_the_references_are_those_of_the_committed_reproduction(right):
    """The committed ``reproduce`` run (docs/results) has the same preferences, oracle and
    random values at run 0 and 1: the same layouts."""
    files = glob.glob(str(ROOT / "docs/results/runs/dst-null-stationary-*.json"))
    if not files:
        pytest.skip("no committed DST results")
    k = jax.random.key(0)
    if not np.array_equal(jax.random.key_data(jax.random.split(k, RUNS)),
                          jax.random.key_data(jax.random.split(k, 15))[:RUNS]):
        pytest.skip("this PRNG mode's split(key, 2) is not the head of split(key, 15)")
    with open(files[0]) as f:
        committed = json.load(f)
    assert committed["key"] == evaluate.REPRODUCE_KEY
    np.testing.assert_allclose(right["preferences"], committed["test_preferences"], atol=1e-7)
    np.testing.assert_array_equal(right["oracle"], np.asarray(committed["oracle"]["zero_shot"])[:RUNS])
    np.testing.assert_array_equal(right["random"], np.asarray(committed["random"]["zero_shot"])[:RUNS])


def test_same_key_same_result_and_another_key_other_layouts(right):
    again = score_policy(always(RIGHT), "dst", runs=RUNS, episodes=1)
    for k, v in right.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(again[k], v)
        else:
            assert again[k] == v
    other = score_policy(always(RIGHT), "dst", runs=RUNS, key=1, episodes=1)
    assert not np.array_equal(other["layouts"], right["layouts"])


def test_a_stochastic_env_is_a_function_of_the_key():
    """RG (attacks with probability 0.1): the rollouts are seeded from the run keys."""
    prefs = np.array([[0.5, 0.5]])
    act = lambda obs, w: int(obs[0] + obs[1]) % 4  # noqa: E731  (a fixed rule that wanders)
    a = score_policy(act, "rg", preferences=prefs, runs=RUNS, episodes=3)
    b = score_policy(act, "rg", preferences=prefs, runs=RUNS, episodes=3)
    np.testing.assert_array_equal(a["value"], b["value"])
    assert a["episodes"] == 3 and np.isfinite(a["cells"]).all()
    assert (a["random"] < a["oracle"]).all()
