"""OLS corner weights (Roijers et al. 2014) on hand-made value sets, against hand-found corners."""

import immorl_jax  # noqa: F401
import numpy as np
import pytest

from immorl_jax.baselines.ols import corner_weights


def as_set(w):
    return {tuple(np.round(r, 6)) for r in np.asarray(w)}


def test_single_policy_has_only_the_simplex_vertices():
    assert as_set(corner_weights([[3.0, 4.0]])) == {(0.0, 1.0), (1.0, 0.0)}


def test_two_objectives_by_hand():
    # max(w1, w2) breaks at w1 = 0.5.
    assert as_set(corner_weights([[1, 0], [0, 1]])) == {(0, 1), (0.5, 0.5), (1, 0)}
    # Adding (0.6, 0.6): max(w1, 1 - w1, 0.6) breaks where w1 = 0.6 and 1 - w1 = 0.6;
    # (0.5, 0.5) is below the new plane, so no longer a corner.
    assert as_set(corner_weights([[1, 0], [0, 1], [0.6, 0.6]])) == {(0, 1), (0.4, 0.6), (0.6, 0.4), (1, 0)}
    # A dominated value (0.2, 0.2) adds no corner.
    assert as_set(corner_weights([[1, 0], [0, 1], [0.2, 0.2]])) == {(0, 1), (0.5, 0.5), (1, 0)}


def test_three_objectives_by_hand():
    eye = np.eye(3)
    third = round(1 / 3, 6)
    # max(w1, w2, w3): the vertices, the edge midpoints (two weights equal on a face) and the
    # centre (all three equal).
    want = {(1, 0, 0), (0, 1, 0), (0, 0, 1), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5), (third, third, third)}
    assert as_set(corner_weights(eye)) == want
    # With (0.5, 0.5, 0.5) the flat 0.5 covers the triangle where every w_i <= 0.5, whose
    # vertices are the edge midpoints: the centre is no longer a corner.
    got = as_set(corner_weights(np.vstack([eye, [0.5, 0.5, 0.5]])))
    assert got == want - {(third, third, third)}


def test_corners_lie_on_the_simplex_and_duplicates_are_removed():
    rng = np.random.default_rng(0)
    values = rng.uniform(0, 1, (6, 3))
    w = corner_weights(np.vstack([values, values]))  # every value twice
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)
    assert np.all(w >= 0)
    assert len(as_set(w)) == len(w)
    assert as_set(w) == as_set(corner_weights(values))


@pytest.mark.parametrize("bad", [np.zeros((0, 2)), np.ones((3, 1)), np.array([[np.nan, 1.0]])])
def test_bad_values_are_refused(bad):
    with pytest.raises(ValueError, match="values"):
        corner_weights(bad)
