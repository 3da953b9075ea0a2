"""Property-based tests (hypothesis) of the hypervolume.

Hypervolume (SPEC section 7; ``immorl_jax.metrics``): invariant to the order of the points,
never smaller after adding a point (and at most the new point's box larger), the box volume
for one point (maximisation above ``ref``, by hand), in [0, 1] once scaled by the bounds,
points outside the bounds clipped to them (as ``scale_to_bounds`` documents), and equal both
to moocore's minimising hypervolume on negated points and to an exact inclusion-exclusion sum
in rational arithmetic written here (independent of moocore, which ``metrics`` itself calls).

Default runs are derandomized and small; the ``*_many`` twins, marked ``slow``, run 500+ fresh
random examples each (``--slow``).
"""

from __future__ import annotations

import itertools
from fractions import Fraction

import moocore
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import immorl_jax
from immorl_jax import metrics

FAST = settings(max_examples=40, deadline=None, derandomize=True)
MANY = settings(max_examples=500, deadline=None)

# ================================================================= hypervolume (SPEC 7)

coords = st.one_of(  # small integers give ties and shared coordinates; floats anything else
    st.integers(-4, 4).map(float),
    st.floats(-100.0, 100.0, allow_nan=False, allow_infinity=False, allow_subnormal=False),
)


@st.composite
def point_sets(draw, max_n=7):
    """(points (n, M), ref (M,)) with M in 2..4, n in 1..max_n; the ref below most points."""
    m = draw(st.integers(2, 4))
    n = draw(st.integers(1, max_n))
    pts = draw(st.lists(st.lists(coords, min_size=m, max_size=m), min_size=n, max_size=n))
    ref_coords = st.one_of(st.integers(-5, 0).map(float), st.floats(-100.0, 0.0))
    ref = draw(st.lists(ref_coords, min_size=m, max_size=m))
    return np.asarray(pts, np.float64), np.asarray(ref, np.float64)


def _exact_hv(points, ref) -> float:
    """Hand formula, exact: inclusion-exclusion over the subsets of the points' boxes above
    ``ref`` (maximisation), in rationals (every float is one), so no cancellation error."""
    pts = [[Fraction(float(x)) for x in p] for p in points]
    r = [Fraction(float(x)) for x in ref]
    total = Fraction(0)
    for k in range(1, len(pts) + 1):
        for sub in itertools.combinations(pts, k):
            vol = Fraction(1)
            for j in range(len(r)):
                vol *= max(Fraction(0), min(p[j] for p in sub) - r[j])
            total += vol if k % 2 else -vol
    return float(total)


def _approx(x):
    return pytest.approx(x, rel=1e-9, abs=1e-9)


def _check_hv_reference(data):
    pts, ref = data
    hv = metrics.hypervolume_raw(pts, ref)
    # moocore minimises: negate points and reference. Points not strictly better than ref are
    # passed too (moocore gives them no volume).
    assert hv == _approx(float(moocore.hypervolume(-pts, ref=-ref)))
    assert hv == _approx(_exact_hv(pts, ref))


@FAST
@given(point_sets())
def test_hypervolume_agrees_with_moocore_and_inclusion_exclusion(data):
    _check_hv_reference(data)


@pytest.mark.slow
@MANY
@given(point_sets())
def test_hypervolume_agrees_with_moocore_and_inclusion_exclusion_many(data):
    _check_hv_reference(data)


def _check_hv_single(p, ref):
    # Hand: one point's hypervolume is its box above ref, or 0 unless better on every objective.
    box = float(np.prod(p - ref)) if np.all(p > ref) else 0.0
    assert metrics.hypervolume_raw(p[None], ref) == _approx(box)


@FAST
@given(point_sets(max_n=1))
def test_hypervolume_of_one_point_is_its_box(data):
    pts, ref = data
    _check_hv_single(pts[0], ref)


@pytest.mark.slow
@MANY
@given(point_sets(max_n=1))
def test_hypervolume_of_one_point_is_its_box_many(data):
    pts, ref = data
    _check_hv_single(pts[0], ref)


def _check_hv_order_and_growth(pts, ref, perm, q):
    hv = metrics.hypervolume_raw(pts, ref)
    assert metrics.hypervolume_raw(pts[list(perm)], ref) == _approx(hv)
    grown = metrics.hypervolume_raw(np.vstack([pts, q]), ref)
    # Hand: adding a point adds the part of its box not already covered: between 0 and its box.
    box = float(np.prod(q - ref)) if np.all(q > ref) else 0.0
    assert hv - 1e-9 * max(1.0, hv) <= grown <= hv + box + 1e-9 * max(1.0, hv + box)
    if np.any(np.all(pts >= q, axis=1)):  # q weakly dominated: it adds nothing
        assert grown == _approx(hv)


@st.composite
def order_and_growth(draw):
    pts, ref = draw(point_sets())
    perm = draw(st.permutations(range(len(pts))))
    q = np.asarray(draw(st.lists(coords, min_size=len(ref), max_size=len(ref))))
    return pts, ref, perm, q


@FAST
@given(order_and_growth())
def test_hypervolume_ignores_order_and_never_shrinks(data):
    _check_hv_order_and_growth(*data)


@pytest.mark.slow
@MANY
@given(order_and_growth())
def test_hypervolume_ignores_order_and_never_shrinks_many(data):
    _check_hv_order_and_growth(*data)


# Bounds: the three envs' documented ones (as make() builds them) and drawn ones.
ENV_BOUNDS = [(lambda e, p: tuple(np.asarray(b, np.float64) for b in e.objective_bounds(p)))(*immorl_jax.make(name))
              for name in ("dst", "rg", "sar")]


@st.composite
def bounded_points(draw):
    """(points, bounds, inside): bounds lo < hi; points inside them, or anywhere if not inside."""
    if draw(st.booleans()):
        lo, hi = (np.asarray(b, np.float64) for b in draw(st.sampled_from(ENV_BOUNDS)))
    else:
        m = draw(st.integers(2, 4))
        lo = np.asarray(draw(st.lists(st.floats(-100.0, 100.0), min_size=m, max_size=m)))
        hi = lo + np.asarray(draw(st.lists(st.floats(0.5, 100.0), min_size=m, max_size=m)))
    m, n = len(lo), draw(st.integers(1, 6))
    inside = draw(st.booleans())
    u = np.asarray(
        draw(
            st.lists(
                st.lists(st.floats(0.0, 1.0) if inside else st.floats(-1.0, 2.0), min_size=m, max_size=m),
                min_size=n,
                max_size=n,
            )
        )
    )
    pts = lo + u * (hi - lo)
    if inside:
        pts = np.clip(pts, lo, hi)  # lo + u * (hi - lo) may round a hair past hi
    return pts, (tuple(lo), tuple(hi)), inside


def _check_scaled(pts, bounds, inside):
    lo, hi = (np.asarray(b) for b in bounds)
    hv = metrics.hypervolume(pts, bounds)
    assert 0.0 <= hv <= 1.0
    # Hand: objective i scaled by (x - lo_i)/(hi_i - lo_i) then clipped to [0, 1] (the
    # documented behaviour of scale_to_bounds), hypervolume against the origin.
    scaled = np.clip((pts - lo) / (hi - lo), 0.0, 1.0)
    assert hv == _approx(_exact_hv(scaled, np.zeros(len(lo))))
    # Points outside the bounds count as if clipped onto them.
    assert hv == _approx(metrics.hypervolume(np.clip(pts, lo, hi), bounds))
    if not inside:
        # Hand: a point at or beyond hi on every objective is the unit box; one at or below lo
        # on some objective adds nothing.
        assert metrics.hypervolume(np.vstack([pts, hi + 1.0]), bounds) == _approx(1.0)
        low = pts.copy()
        low[:, 0] = lo[0] - 1.0
        assert metrics.hypervolume(low, bounds) == 0.0


@FAST
@given(bounded_points())
def test_scaled_hypervolume_in_unit_interval_and_clipped(data):
    _check_scaled(*data)


@pytest.mark.slow
@MANY
@given(bounded_points())
def test_scaled_hypervolume_in_unit_interval_and_clipped_many(data):
    _check_scaled(*data)
