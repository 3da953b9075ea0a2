"""The checks of ``immorl_jax.validation`` themselves, and ``normalize=True``.

Expected values are worked out by hand (``[1, 3]`` normalised is ``[0.25, 0.75]``; interval
ends). ``tests/test_bad_inputs.py`` covers every entry point's use of them.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax import validation
from immorl_jax.learners import sql
from immorl_jax.rfpb import RFPB


def test_normalize_divides_by_the_sum():
    np.testing.assert_allclose(validation.check_preference("w", [1.0, 3.0], 2, normalize=True), [0.25, 0.75])
    batch = validation.check_preference("w", [[2.0, 2.0, 4.0], [0.0, 0.0, 5.0]], 3, normalize=True)
    np.testing.assert_allclose(batch, [[0.25, 0.25, 0.5], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("w, words", [
    ([1.0, -1.0, 1.0], ">= 0"), ([np.nan, 1.0, 0.0], "finite"), ([0.0, 0.0, 0.0], "sum to 0"), ([1.0, 1.0], "3 entries"),
])
def test_normalize_still_refuses_what_cannot_be_a_preference(w, words):
    with pytest.raises(ValueError, match=words):
        validation.check_preference("w", w, 3, normalize=True)


def test_the_tolerance_is_one_in_a_million():
    validation.check_preference("w", [0.5, 0.5 + 0.9e-6], 2)
    with pytest.raises(ValueError, match="sum to 1"):
        validation.check_preference("w", [0.5, 0.5 + 1.1e-6], 2)


def test_a_traced_preference_passes_and_is_normalised_in_the_trace():
    out = jax.jit(lambda w: validation.check_preference("w", w, 2, normalize=True))(jnp.asarray([1.0, 3.0]))
    np.testing.assert_allclose(out, [0.25, 0.75])
    # Unchecked under a trace: the caller's own boundary checks (no error from a tracer).
    jax.jit(lambda w: validation.check_preference("w", w, 2))(jnp.asarray([5.0, 5.0]))


def test_training_with_normalize_equals_training_on_the_normalised_preference():
    env, params = immorl_jax.make("dst")
    key = jax.random.key(3)
    q_a, stats_a = sql.train(key, env, params, [1.0, 3.0], 5, normalize=True)
    q_b, stats_b = sql.train(key, env, params, [0.25, 0.75], 5)
    np.testing.assert_array_equal(np.asarray(q_a), np.asarray(q_b))
    np.testing.assert_array_equal(np.asarray(stats_a.scalar_return), np.asarray(stats_b.scalar_return))


def test_region_of_with_normalize():
    bank = RFPB(2)
    assert int(bank.region_of([1.0, 3.0], normalize=True)) == int(bank.region_of([0.25, 0.75]))


@pytest.mark.parametrize("kwargs, value, ok", [
    (dict(low=0.0, high=1.0), 0.0, True),
    (dict(low=0.0, high=1.0, low_open=True), 0.0, False),
    (dict(low=0.0, high=1.0, high_open=True), 1.0, False),
    (dict(low=0.0), 1e9, True),
    (dict(low=0.0), -1e-9, False),
    (dict(low=0.0, high=1.0), [0.1, 0.9], True),  # a sweep's values
    (dict(low=0.0, high=1.0), [0.1, 1.1], False),
    (dict(low=0.0, high=1.0, scalar=True), [0.1, 0.9], False),
    (dict(), np.inf, False),
    (dict(), True, False),
    (dict(), "0.1", False),
    (dict(), None, False),
])
def test_check_number_ranges(kwargs, value, ok):
    if ok:
        validation.check_number("x", value, **kwargs)
    else:
        with pytest.raises(ValueError, match="^x must"):
            validation.check_number("x", value, **kwargs)


def test_interval_text_names_open_and_closed_ends():
    with pytest.raises(ValueError, match=r"lie in \(0, 1\]"):
        validation.check_number("lr", 0.0, low=0.0, high=1.0, low_open=True)
    with pytest.raises(ValueError, match=r"lie in \[0, inf\)"):
        validation.check_number("sigma", -1.0, low=0.0)


def test_keys():
    validation.check_key("key", jax.random.key(0))
    validation.check_key("key", jax.random.PRNGKey(0))  # a legacy raw key
    validation.check_key("keys", jax.random.split(jax.random.key(0), 3), batch=True)
    for bad in (0, np.zeros(2, np.int32), jax.random.split(jax.random.key(0), 3)):
        with pytest.raises(ValueError, match="key must be one PRNG key"):
            validation.check_key("key", bad)
    with pytest.raises(ValueError, match="keys must be a 1-D array"):
        validation.check_key("keys", jax.random.PRNGKey(0), batch=True)


@pytest.mark.parametrize("name, suggestion", [("dsx", "dst"), ("rgg", "rg"), ("search-and-rescu", "search-and-rescue")])
def test_close_names_are_suggested(name, suggestion):
    with pytest.raises(ValueError, match=f"did you mean '{suggestion}'"):
        immorl_jax.make(name)


def test_a_far_name_gets_no_guess():
    with pytest.raises(ValueError) as info:
        immorl_jax.make("cartpole")
    assert "did you mean" not in str(info.value) and "'dst'" in str(info.value)
