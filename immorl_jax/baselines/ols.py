"""Optimistic Linear Support, OLS (Roijers et al. 2014; paper section 3.1.2; SPEC section 6):
the corner-weight geometry.

OLS builds a convex coverage set by solving, one at a time, the single-objective problems at
the *corner weights* of the current set's scalarized-value surface
``V(w) = max_i w . v_i`` over the simplex. This module holds that geometry as a numpy helper
for notebooks and tests; the OLS training loop over S-QL (issue 4) is not built yet.

For M <= 3 objectives no LP or vertex-enumeration library is needed: a corner of the surface
is a point of the simplex where M of the hyperplanes ``u = w . v_i`` (value planes) and
``w_j = 0`` (simplex faces), at least one of them a value plane, meet and where ``u`` equals
``V(w)``. ``corner_weights`` enumerates those intersections and keeps the ones on the surface.
"""

from __future__ import annotations

import itertools

import numpy as np

TOLERANCE = 1e-9


def corner_weights(values) -> np.ndarray:
    """The corner weights of the upper surface of ``w -> max_i w . values[i]`` on the simplex.

    Args:
        values: (n, M) value vectors (n >= 1, M >= 2), e.g. the coverage set's policy values.

    Returns:
        (k, M) float64 corner weights, duplicates removed, sorted lexicographically. The
        simplex vertices (the one-hot weights) are always corners.
    """
    v = np.asarray(values, np.float64)
    if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] < 2:
        raise ValueError(f"values must be an (n, M) array with n >= 1 and M >= 2, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values must be finite (no NaN or inf)")
    n, m = v.shape
    # Unknowns x = (w_1..w_M, u). Row i < n: value plane  w . v_i - u = 0;
    # row n + j: face  w_j = 0. The simplex row  sum(w) = 1  is always part of the system.
    planes = np.zeros((n + m, m + 1))
    planes[:n, :m], planes[:n, m] = v, -1.0
    planes[n:, :m] = np.eye(m)
    simplex = np.append(np.ones(m), 0.0)
    found = []
    for rows in itertools.combinations(range(n + m), m):
        if min(rows) >= n:  # faces only: u is left free
            continue
        a = np.vstack([planes[list(rows)], simplex])
        if abs(np.linalg.det(a)) < TOLERANCE:
            continue
        x = np.linalg.solve(a, np.append(np.zeros(m), 1.0))
        w, u = x[:m], x[m]
        if np.any(w < -1e-9):
            continue
        if u < np.max(v @ w) - 1e-9 * max(1.0, abs(u)):  # below the surface: not a corner
            continue
        found.append(np.clip(w, 0.0, 1.0) / np.clip(w, 0.0, 1.0).sum())
    unique = np.unique(np.round(np.array(found), 9), axis=0)
    return unique
