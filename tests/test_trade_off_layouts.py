"""Random layouts keep their env's trade-off (SPEC 2; ``experiments.layouts.run_layouts``).

A random layout is accepted only if its exact coverage set has at least ``env.min_coverage_set``
points (2 for DST, SAR and RG), and is redrawn from the run key's own stream otherwise; RG's
random layouts guard a resource in a corner with both enemies. The checks here recount each
accepted layout's coverage set with ``oracle.coverage_sets`` over the full weight grid (11
weights for two objectives, 66 for three), not with the one-hot screen the draw used.
"""

import dataclasses

import jax
import numpy as np
import pytest

import immorl_jax
from immorl_jax import host, oracle
from immorl_jax.envs import layouts
from immorl_jax.experiments import layouts as screen
from immorl_jax.envs.dst import DeepSeaTreasure

# 1,000 layouts per env. SAR's DP (1,296 states a step) costs about 18 ms a weight and layout,
# 1.2 s a layout over its 66-weight grid, so the default run recounts 10 SAR layouts over the
# grid, and --slow counts all 1,000 by the one-hot solves (at least 2 points over the one-hot
# weights exactly when over any grid: oracle.coverage_sets).
N_LAYOUTS = {"dst": 1000, "rg": 1000, "sar": 10}


def _keys(n, seed=0):
    return jax.random.split(jax.random.key(seed), n)


@pytest.mark.parametrize("name", ["dst", "rg", "sar"])
def test_every_random_layout_has_a_trade_off_after_redrawing(name):
    env, params = immorl_jax.make(name, layout="random")
    assert env.min_coverage_set == 2
    rows = screen.run_layouts(env, _keys(N_LAYOUTS[name]), params)
    sizes = np.array([len(c) for c in oracle.coverage_sets(env, rows)])
    assert (sizes >= 2).all(), (name, np.bincount(sizes))


@pytest.mark.slow
def test_every_sar_layout_of_a_thousand_has_a_trade_off_after_redrawing():
    env, params = immorl_jax.make("sar", layout="random")
    rows = screen.run_layouts(env, _keys(1000), params)
    sizes = oracle.coverage_set_sizes(env, rows, "extremes")
    assert (sizes >= 2).all(), np.bincount(sizes)


def test_a_first_draw_that_passes_is_kept_and_one_that_fails_is_redrawn():
    # DST's uniform draws have one coverage-set point in about 1 of 9 layouts
    # (benchmarks/coverage_sets.py): among 64 runs some are redrawn and most are not.
    env, params = immorl_jax.make("dst", layout="random")
    keys = _keys(64, seed=3)
    with host.rng_mode():  # the library's PRNG mode, as every program draws
        first = np.asarray(jax.vmap(lambda k: layouts.initial_layout(env, layouts.run_layout_key(k), params).obj_pos)(keys))
    one_point = oracle.coverage_set_sizes(env, immorl_jax.parallel.broadcast_host(params, 64).replace(obj_pos=first)) < 2
    assert 0 < one_point.sum() < 64
    got = np.asarray(screen.run_layouts(env, keys, params).obj_pos)
    np.testing.assert_array_equal(got[~one_point], first[~one_point])
    assert all(not np.array_equal(got[i], first[i]) for i in np.flatnonzero(one_point))
    # a function of the key: the same keys, in another order and a fresh memo, give the same layouts
    screen._SCREENED.clear()
    again = np.asarray(screen.run_layouts(env, keys[::-1], params).obj_pos)[::-1]
    np.testing.assert_array_equal(again, got)


def test_rg_random_layouts_guard_a_resource_in_a_corner():
    env, params = immorl_jax.make("rg", layout="random")
    obj = np.asarray(screen.run_layouts(env, _keys(200, seed=5), params).obj_pos)
    corners = {(0, 0): {(0, 1), (1, 0)}, (0, 4): {(0, 3), (1, 4)}, (4, 0): {(3, 0), (4, 1)},
               (4, 4): {(3, 4), (4, 3)}}  # each corner's two neighbours, by hand
    for gold, gem, e1, e2 in obj.tolist():
        guarded = [r for r in (tuple(gold), tuple(gem)) if r in corners]
        assert any(corners[r] == {tuple(e1), tuple(e2)} for r in guarded), (gold, gem, e1, e2)
        assert [4, 2] not in (gold, gem, e1, e2)  # home stays free
    # both resources are guarded in some layouts and every corner is used
    assert {tuple(o[0]) in corners and corners[tuple(o[0])] == {tuple(o[2]), tuple(o[3])} for o in obj} == {True, False}
    assert {tuple(c) for o in obj for c in o[:2] if tuple(c) in corners} == set(corners)


def test_canonical_layouts_are_not_screened():
    # the canonical RG map has one coverage-set point (tests/test_coverage_set.py) and stays an option
    env, params = immorl_jax.make("rg")
    rows = screen.run_layouts(env, _keys(3), params)
    np.testing.assert_array_equal(np.asarray(rows.obj_pos), np.repeat(np.asarray(params.obj_pos)[None], 3, axis=0))


@dataclasses.dataclass(frozen=True)
class _Impossible(DeepSeaTreasure):
    # DST's coverage sets have at most 3 points over the 11-weight grid (benchmarks/coverage_sets.py)
    min_coverage_set = 12


def test_a_minimum_no_layout_meets_is_a_value_error_naming_it():
    base, params = immorl_jax.make("dst", layout="random")
    env = _Impossible(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base)})
    with pytest.raises(ValueError, match="min_coverage_set=12"):
        screen.run_layouts(env, _keys(2), params)


def test_coverage_sets_of_a_stack_equal_coverage_set_one_by_one():
    env, params = immorl_jax.make("dst", layout="random")
    rows = screen.run_layouts(env, _keys(5, seed=8), params)
    batch = oracle.coverage_sets(env, rows)
    for i, c in enumerate(batch):
        one = oracle.coverage_set(env, jax.tree_util.tree_map(lambda x, i=i: x[i], rows))
        np.testing.assert_array_equal(c, one)


def test_extremes_are_a_value_error_for_other_words():
    env, params = immorl_jax.make("dst")
    with pytest.raises(ValueError, match="weights"):
        oracle.coverage_set_sizes(env, immorl_jax.parallel.broadcast_host(params, 2), "corners")
