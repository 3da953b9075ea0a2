"""The paper's metrics (SPEC 7) on hand data and against SPEC 9's reference values."""

import immorl_jax  # noqa: F401
import numpy as np
import pytest

from immorl_jax import metrics

# SPEC 2: the concave DST front as (treasure, -steps), undiscounted.
DST_FRONT = np.array(
    [[1, -1], [2, -3], [3, -5], [5, -7], [8, -8], [16, -9], [24, -13], [50, -14], [74, -17], [124, -19]],
    float,
)


def test_hypervolume_of_the_dst_front_matches_spec_9():
    # SPEC 9 (moocore, reference points (0, -25) and (0, -50)): 1155.0 and 4255.0.
    assert metrics.hypervolume_raw(DST_FRONT, [0.0, -25.0]) == pytest.approx(1155.0)
    assert metrics.hypervolume_raw(DST_FRONT, [0.0, -50.0]) == pytest.approx(4255.0)


def test_hypervolume_by_hand():
    # One point (0.5, 0.5) in [0, 1]^2: a 0.5 x 0.5 box. Two boxes (0.8, 0.2) and (0.2, 0.8)
    # overlap in 0.2 x 0.2: 0.16 + 0.16 - 0.04 = 0.28.
    bounds = ((0.0, 0.0), (1.0, 1.0))
    assert metrics.hypervolume([[0.5, 0.5]], bounds) == pytest.approx(0.25)
    assert metrics.hypervolume([[0.8, 0.2], [0.2, 0.8]], bounds) == pytest.approx(0.28)
    # Scaling by the bounds: time in [-100, -1] and treasure in [0, 124]; the point
    # (-1, 124) is the ideal corner (volume 1), (-50.5, 62) is half-way on both (0.25).
    dst_bounds = ((-100.0, 0.0), (-1.0, 124.0))
    assert metrics.hypervolume([[-1.0, 124.0]], dst_bounds) == pytest.approx(1.0)
    assert metrics.hypervolume([[-50.5, 62.0]], dst_bounds) == pytest.approx(0.25)
    # 3-D: a 0.5 x 0.4 x 0.2 box.
    assert metrics.hypervolume([[0.5, 0.4, 0.2]], ((0, 0, 0), (1, 1, 1))) == pytest.approx(0.04)


def test_scaled_hypervolume_is_in_unit_interval_and_grows_with_a_dominating_point():
    rng = np.random.default_rng(0)
    bounds = ((-100.0, 0.0), (-1.0, 124.0))
    pts = np.stack([rng.uniform(-100, -1, 8), rng.uniform(0, 124, 8)], axis=1)
    hv = metrics.hypervolume(pts, bounds)
    assert 0.0 <= hv <= 1.0
    better = pts[np.argmax(pts.sum(axis=1))] + np.array([0.5, 1.0])  # dominates one point
    assert metrics.hypervolume(np.vstack([pts, better]), bounds) > hv
    # Adding a dominated point changes nothing.
    worse = pts[0] - np.array([0.5, 1.0])
    assert metrics.hypervolume(np.vstack([pts, worse]), bounds) == pytest.approx(hv)
    # Points at or below the origin of the scaled space add nothing.
    assert metrics.hypervolume([[-100.0, 50.0]], bounds) == 0.0


def test_sum_of_medians_by_hand():
    # Two preferences: medians 2 (of 1, 2, 9) and -1 (of -3, -1, 0) -> 1.
    x = np.array([[[1.0, 9.0, 2.0], [-3.0, 0.0, -1.0]]])
    assert metrics.sum_of_medians(x).tolist() == [1.0]
    with pytest.raises(ValueError, match="finite"):
        metrics.sum_of_medians(np.array([[1.0, np.nan]]))


def test_expected_utility_by_hand():
    # Weights (1, 0), (0.5, 0.5), (0, 1) over points (1, 0) and (0, 2):
    # best values 1, 1, 2 -> mean 4/3.
    w = metrics.simplex_grid(2, 2)
    np.testing.assert_allclose(w, [[0, 1], [0.5, 0.5], [1, 0]])
    assert metrics.expected_utility([[1.0, 0.0], [0.0, 2.0]], w) == pytest.approx(4 / 3)
    with pytest.raises(ValueError, match="columns"):
        metrics.expected_utility([[1.0, 0.0]], np.ones((3, 3)) / 3)


def test_simplex_grid_counts_and_sums():
    # C(d + M - 1, M - 1) points: d = 10, M = 3 -> C(12, 2) = 66.
    g = metrics.simplex_grid(3, 10)
    assert g.shape == (66, 3)
    np.testing.assert_allclose(g.sum(axis=1), 1.0)
    assert np.all(g >= 0) and len({tuple(r) for r in g.round(9)}) == 66
    with pytest.raises(ValueError, match="divisions"):
        metrics.simplex_grid(2, 0)


@pytest.mark.parametrize("bad", [np.zeros((0, 2)), np.array([1.0, 2.0]), np.array([[np.nan, 1.0]])])
def test_bad_points_are_refused(bad):
    with pytest.raises(ValueError, match="points"):
        metrics.hypervolume_raw(bad, [0.0, 0.0])
