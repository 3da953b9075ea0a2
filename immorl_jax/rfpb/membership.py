"""Fuzzy membership of preference weights and the fuzzy preference regions (paper section 4.1,
Table 1, Eq. 5; SPEC section 4).

Each weight ``w_i`` of a preference gets one of three labels, ``LOW=0``, ``MEDIUM=1``,
``HIGH=2``: the argmax of three membership functions (ties go to the first maximum, i.e. the
lower label). ``low`` is a left shoulder (1 up to ``b``), ``medium`` a triangle and ``high`` a
right shoulder (1 from ``b`` on), so every weight in [0, 1] has a label. A preference's region is
its tuple of labels; the legal regions are the tuples some preference on the simplex produces
(the paper excludes e.g. (low, low) and (high, high) for two objectives).

The region table is *computed* exactly, in rational arithmetic: the label of a weight is
piecewise constant on [0, 1], changing only at the sets' corners or where two membership lines
cross, so each label owns a finite union of intervals, and a label tuple is legal when the
Minkowski sum of its intervals contains 1 (the simplex constraint ``sum(w) = 1``). Open and
closed interval ends are tracked, so a tuple only reachable through an excluded endpoint is not
listed.
"""

from __future__ import annotations

import dataclasses
import itertools
from fractions import Fraction
from typing import List, Sequence, Tuple

import chex
import jax.numpy as jnp
import numpy as np

LOW, MEDIUM, HIGH = 0, 1, 2
LABEL_NAMES = ("low", "medium", "high")

# Paper Table 1: (a, b, c) of the low, medium and high sets.
TABLE_1 = ((0.00, 0.18, 0.35), (0.28, 0.45, 0.65), (0.57, 0.75, 1.00))


def _membership_rows(w, abc, xp):
    """(..., 3) memberships of weights ``w`` (...) given the (3, 3) corners ``abc`` (any xp)."""
    (_, b0, c0), (a1, b1, c1), (a2, b2, _) = abc
    low = xp.clip((c0 - w) / (c0 - b0), 0.0, 1.0)  # left shoulder
    rise = (w - a1) / (b1 - a1)
    fall = (c1 - w) / (c1 - b1)
    medium = xp.clip(xp.minimum(rise, fall), 0.0, 1.0)  # triangle
    high = xp.clip((w - a2) / (b2 - a2), 0.0, 1.0)  # right shoulder
    return xp.stack([low, medium, high], axis=-1)


@dataclasses.dataclass(frozen=True)
class FuzzySets:
    """The three fuzzy sets shared by every weight (paper Table 1 by default).

    ``abc[k] = (a, b, c)`` for set ``k`` in (low, medium, high). Pass other corners for the
    "fuzzy sets" ablation; they must satisfy ``a < b < c`` for each set. The low set's ``a`` and
    the high set's ``c`` do not change the shoulders' shape (kept for Table 1's layout).
    """

    abc: Tuple[Tuple[float, float, float], ...] = TABLE_1

    def __post_init__(self):
        abc = tuple(tuple(float(x) for x in row) for row in self.abc)
        if len(abc) != 3 or any(len(row) != 3 for row in abc):
            raise ValueError(f"sets.abc must be 3 rows (low, medium, high) of (a, b, c), got {self.abc!r}")
        for name, (a, b, c) in zip(LABEL_NAMES, abc):
            if not (np.isfinite([a, b, c]).all() and a < b < c):
                raise ValueError(f"sets.abc[{name}] must satisfy a < b < c, got {(a, b, c)!r}")
        object.__setattr__(self, "abc", abc)  # hashable, floats only

    @property
    def array(self) -> np.ndarray:
        """(3, 3) float64 corners, rows low/medium/high, columns a/b/c."""
        return np.asarray(self.abc, np.float64)

    def memberships(self, w) -> np.ndarray:
        """(M, 3) float64 memberships of each weight of ``w`` (M,) (or (..., M, 3) for a batch),
        by Table 1's triangles and shoulders (SPEC 4)."""
        return _membership_rows(np.asarray(w, np.float64), self.abc, np)

    def labels(self, w) -> np.ndarray:
        """(M,) int labels (0 low, 1 medium, 2 high): argmax membership, first max on ties
        (paper section 4.1, SPEC 4)."""
        return np.argmax(self.memberships(w), axis=-1)


# --- exact region table --------------------------------------------------------------------


def _exact_memberships(x: Fraction, sets: FuzzySets) -> List[Fraction]:
    """The three memberships of one rational weight, in exact arithmetic."""
    abc = [[Fraction(str(v)) for v in row] for row in sets.abc]
    clip = lambda v: min(max(v, Fraction(0)), Fraction(1))  # noqa: E731
    (_, b0, c0), (a1, b1, c1), (a2, b2, _) = abc
    return [
        clip((c0 - x) / (c0 - b0)),
        clip(min((x - a1) / (b1 - a1), (c1 - x) / (c1 - b1))),
        clip((x - a2) / (b2 - a2)),
    ]


def _exact_label(x: Fraction, sets: FuzzySets) -> int:
    m = _exact_memberships(x, sets)
    return m.index(max(m))  # first max, as np.argmax / jnp.argmax


# An interval of [0, 1]: (lo, hi, lo_closed, hi_closed), ends as Fractions.
_Interval = Tuple[Fraction, Fraction, bool, bool]


def label_intervals(sets: FuzzySets) -> List[List[_Interval]]:
    """For each label, the exact intervals of [0, 1] where it is the argmax label (SPEC 4's
    labels, from which the regions are computed).

    Between consecutive corners all memberships are linear, so their order can only change where
    two lines cross; between consecutive such points the label is constant (read at the
    midpoint), and each point itself is labelled exactly.
    """
    corners = sorted({Fraction(0), Fraction(1)} | {
        Fraction(str(v)) for row in sets.abc for v in row if 0 <= v <= 1
    })
    points = set(corners)
    for x0, x1 in zip(corners[:-1], corners[1:]):
        m0, m1 = _exact_memberships(x0, sets), _exact_memberships(x1, sets)
        for i, j in itertools.combinations(range(3), 2):
            d0, d1 = m0[i] - m0[j], m1[i] - m1[j]
            if d0 * d1 < 0:  # the two lines cross strictly inside (x0, x1)
                points.add(x0 + d0 / (d0 - d1) * (x1 - x0))
    points = sorted(points)
    atoms = [(p, p, True, True, _exact_label(p, sets)) for p in points]
    atoms += [(p, q, False, False, _exact_label((p + q) / 2, sets)) for p, q in zip(points[:-1], points[1:])]
    atoms.sort(key=lambda t: (t[0], not t[2]))  # point before the open interval it starts
    out: List[List[_Interval]] = [[] for _ in range(3)]
    for lo, hi, lc, hc, lab in atoms:
        ivs = out[lab]
        if ivs and ivs[-1][1] == lo and (ivs[-1][3] or lc):  # touching: merge
            ivs[-1] = (ivs[-1][0], hi, ivs[-1][2], hc)
        else:
            ivs.append((lo, hi, lc, hc))
    return out


def _sum_contains_one(ivs: Sequence[_Interval]) -> bool:
    """Whether the Minkowski sum of intervals contains 1 (an open end stays open)."""
    lo, hi = sum(iv[0] for iv in ivs), sum(iv[1] for iv in ivs)
    lc, hc = all(iv[2] for iv in ivs), all(iv[3] for iv in ivs)
    return (lo < 1 or (lo == 1 and lc)) and (1 < hi or (hi == 1 and hc))


def regions(n_objectives: int, sets: FuzzySets = FuzzySets()) -> np.ndarray:
    """(R, M) int32 table of the legal label tuples, in lexicographic order.

    A tuple is legal when some preference on the simplex (``w >= 0``, ``sum(w) = 1``) has exactly
    those labels; computed exactly (see the module docstring). SPEC 4: 5 regions for M=2, 16 for
    M=3 with Table 1's sets.
    """
    if isinstance(n_objectives, bool) or not isinstance(n_objectives, (int, np.integer)) or n_objectives < 2:
        raise ValueError(f"n_objectives must be an integer >= 2, got {n_objectives!r}")
    per_label = label_intervals(sets)
    table = [
        labs
        for labs in itertools.product(range(3), repeat=int(n_objectives))  # lexicographic
        if any(_sum_contains_one(choice) for choice in itertools.product(*(per_label[l] for l in labs)))
    ]
    return np.asarray(table, np.int32).reshape(-1, n_objectives)


def centroids(region_table, sets: FuzzySets = FuzzySets()) -> np.ndarray:
    """(R, M) float64 centroids: each label's ``b`` (the set's peak), paper section 4.1."""
    return sets.array[:, 1][np.asarray(region_table)]


def adjacent(region_table, sets: FuzzySets = FuzzySets()) -> np.ndarray:
    """(R, 2) int32: each region's two nearest other regions by centroid distance (Eq. 5).

    Distances are compared exactly (squared, in rationals), so ties are real ties and go to the
    lower region index. Needs at least 3 regions.
    """
    table = np.asarray(region_table)
    if table.shape[0] < 3:
        raise ValueError(f"adjacent needs at least 3 regions, got {table.shape[0]}")
    b = [Fraction(str(row[1])) for row in sets.abc]
    cents = [[b[l] for l in row] for row in table.tolist()]
    out = []
    for i, ci in enumerate(cents):
        d2 = [(sum((x - y) ** 2 for x, y in zip(ci, cj)), j) for j, cj in enumerate(cents) if j != i]
        out.append([j for _, j in sorted(d2)[:2]])
    return np.asarray(out, np.int32)


def region_of(w: chex.Array, region_table, sets: FuzzySets = FuzzySets()) -> chex.Array:
    """() int32 index of ``w``'s region in ``region_table`` (Algorithm 2's FuzzyMembership,
    lines 1 and 10; pure JAX; jit/vmap over ``w``).

    Labels by argmax membership (first max on ties), then the label tuple is matched against the
    static table. A ``w`` off the simplex can give a tuple outside the table (eager callers reject
    such inputs); rather than a silent out-of-range index, it then gets the region whose centroid
    is nearest to ``w``.
    """
    table = np.asarray(region_table, np.int32)
    chex.assert_shape(w, (table.shape[1],))
    w = jnp.asarray(w, jnp.float32)
    labs = jnp.argmax(_membership_rows(w, sets.abc, jnp), axis=-1).astype(jnp.int32)
    hit = jnp.all(jnp.asarray(table) == labs[None, :], axis=-1)
    nearest = jnp.argmin(jnp.sum((jnp.asarray(centroids(table, sets), jnp.float32) - w) ** 2, axis=-1))
    return jnp.where(jnp.any(hit), jnp.argmax(hit), nearest).astype(jnp.int32)
