"""The oracle's solutions on disk (``immorl_jax.oracle_store`` over ``immorl_jax.disk_cache``):
a batch solved once is read back, the same float64 bits, and never stands in for another batch.

Expected values are the oracle's own solves of the same batch with the cache off
(``oracle.optimal_values`` / ``random_values`` / ``coverage_sets``; the oracle itself is checked
against closed forms in test_oracle.py): what is checked here is the store's part, that it
returns what a solve returns and solves only what it has not stored.
"""

import os
import warnings

import jax
import numpy as np
import pytest

import immorl_jax
from immorl_jax import disk_cache, oracle, oracle_store


@pytest.fixture
def solves(monkeypatch):
    """Counts the oracle's batched solves (each call of one of its three batched functions)."""
    calls = []
    for name in ("optimal_values", "random_values", "coverage_sets"):
        real = getattr(oracle, name)

        def counted(*args, _real=real, _name=name, **kwargs):
            calls.append(_name)
            return _real(*args, **kwargs)

        monkeypatch.setattr(oracle, name, counted)
    return calls


def batch(n=5, seed=0):
    env, params = immorl_jax.make("dst", layout="random")
    keys = jax.random.split(jax.random.key(seed), n)
    from immorl_jax.experiments.layouts import run_layouts

    stack = run_layouts(env, keys, params)
    w = np.random.default_rng(seed).dirichlet(np.ones(2), n)
    return env, stack, w


def off(fn):
    """``fn()`` with the cache off: what a plain solve gives."""
    before = disk_cache.root()
    disk_cache.disable()
    try:
        return fn()
    finally:
        disk_cache.enable(before)


@pytest.mark.parametrize("rule", ["optimal", "random"])
def test_a_solved_batch_is_read_back_with_the_same_bits(disk_cache_dir, solves, rule):
    env, stack, w = batch()
    expected = off(lambda: (oracle.optimal_values if rule == "optimal" else oracle.random_values)(env, stack, w))
    solves.clear()
    first = oracle_store.values(rule, env, stack, w)
    assert solves == [f"{rule}_values"]
    again = oracle_store.values(rule, env, stack, w)
    assert solves == [f"{rule}_values"]  # read, not solved
    assert again.dtype == np.float64 and np.array_equal(again, expected) and np.array_equal(first, expected)
    assert os.listdir(os.path.join(disk_cache_dir, "oracle"))


def test_another_layout_preference_or_rule_is_solved_not_served(disk_cache_dir, solves):
    env, stack, w = batch()
    base = oracle_store.values("optimal", env, stack, w)
    moved = stack.replace(obj_pos=np.asarray(stack.obj_pos)[::-1].copy())
    other_w = w[::-1].copy()
    for args, solver, rule in [((moved, w), oracle.optimal_values, "optimal"),
                               ((stack, other_w), oracle.optimal_values, "optimal"),
                               ((stack, w), oracle.random_values, "random")]:
        n = len(solves)
        got = oracle_store.values(rule, env, *args)
        assert len(solves) == n + 1
        np.testing.assert_array_equal(got, off(lambda: solver(env, *args)))
    assert not np.array_equal(oracle_store.values("random", env, stack, w), base)


def test_coverage_sets_are_read_back(disk_cache_dir, solves):
    env, stack, _ = batch(3, seed=2)
    expected = off(lambda: oracle.coverage_sets(env, stack))
    solves.clear()
    first = oracle_store.coverage_sets(env, stack)
    again = oracle_store.coverage_sets(env, stack)
    coarse = oracle.weight_grid(2, 4)
    other = oracle_store.coverage_sets(env, stack, coarse)  # another weight set: solved
    assert solves == ["coverage_sets", "coverage_sets"]
    for got in (first, again):
        assert len(got) == len(expected)
        for g, e in zip(got, expected):
            assert g.dtype == np.float64 and np.array_equal(g, e)
    np.testing.assert_array_equal(oracle_store.coverage_set_sizes(env, stack, coarse), [len(c) for c in other])
    assert solves == ["coverage_sets", "coverage_sets"]


def test_a_corrupt_entry_is_dropped_with_a_warning_and_solved_again(disk_cache_dir, solves):
    env, stack, w = batch()
    expected = oracle_store.values("optimal", env, stack, w)
    folder = os.path.join(disk_cache_dir, "oracle")
    for name in os.listdir(folder):
        with open(os.path.join(folder, name), "r+b") as f:
            f.seek(-3, os.SEEK_END)
            f.write(b"xyz")  # the payload no longer matches its checksum
    n = len(solves)
    with pytest.warns(RuntimeWarning, match="immorl_jax cache: dropped"):
        got = oracle_store.values("optimal", env, stack, w)
    assert len(solves) == n + 1
    np.testing.assert_array_equal(got, expected)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the entry written again reads cleanly
        np.testing.assert_array_equal(oracle_store.values("optimal", env, stack, w), expected)


def test_with_the_cache_off_nothing_is_written(disk_cache_dir, solves):
    disk_cache.disable()
    try:
        env, stack, w = batch()  # its layout screen solves through the store too
        oracle_store.values("optimal", env, stack, w)
        oracle_store.values("optimal", env, stack, w)
    finally:
        disk_cache.enable(disk_cache_dir)
    assert solves.count("optimal_values") == 2  # solved both times
    assert not os.path.exists(os.path.join(disk_cache_dir, "oracle"))  # and stored nowhere


def test_an_unknown_rule_is_refused_by_name():
    env, stack, w = batch(2)
    with pytest.raises(ValueError, match="rule must be one of"):
        oracle_store.values("greedy", env, stack, w)


def test_the_screen_reads_the_store(disk_cache_dir, solves):
    # a second screen of the same runs in a fresh process would find the sizes on disk: here the
    # process's own memo is cleared to stand for that process
    from immorl_jax.experiments import layouts as screen

    env, params = immorl_jax.make("dst", layout="random")
    keys = jax.random.split(jax.random.key(11), 16)
    first = np.asarray(screen.run_layouts(env, keys, params).obj_pos)
    n = solves.count("coverage_sets")
    assert n >= 1
    screen._SCREENED.clear()
    again = np.asarray(screen.run_layouts(env, keys, params).obj_pos)
    assert solves.count("coverage_sets") == n
    np.testing.assert_array_equal(again, first)
