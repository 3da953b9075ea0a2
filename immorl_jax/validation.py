"""Eager input checks for the public entry points.

Every check runs in Python on concrete values *before* tracing, so traced code stays free of
them and a bad input gets one clear ``ValueError`` naming the field, the value and what is
allowed, never a silent wrong number or an error from inside XLA. Values that are already
tracers (a caller ``vmap``-ing or ``jit``-ing our function) cannot be inspected and are passed
through unchanged: the caller's own boundary is expected to have checked them.
"""

from __future__ import annotations

import difflib
from typing import Iterable, Sequence

import jax
import numpy as np

PREFERENCE_TOLERANCE = 1e-6


def is_concrete(x) -> bool:
    """True when ``x`` holds a value we can read now (not a tracer inside jit/vmap)."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def check_choice(field: str, value, allowed: Sequence[str]) -> str:
    """Checks that ``value`` is one of ``allowed``; suggests the closest name otherwise."""
    if isinstance(value, str) and value in allowed:
        return value
    close = difflib.get_close_matches(str(value), list(allowed), n=1, cutoff=0.0)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(
        f"{field}={value!r} is not known; allowed values: {', '.join(map(repr, allowed))}{hint}"
    )


def check_positive_int(field: str, value) -> int:
    """A count or budget: a Python/numpy integer >= 1 (bools are refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{field} must be a positive integer, got {value!r}")
    if value < 1:
        raise ValueError(f"{field} must be a positive integer (>= 1), got {value!r}")
    return int(value)


def check_unit_interval(field: str, value, *, open_low: bool = False) -> None:
    """A rate in [0, 1] (or (0, 1] with ``open_low``); skipped for tracers."""
    if not is_concrete(value):
        return
    arr = np.asarray(value, dtype=np.float64)
    lo_ok = np.all(arr > 0) if open_low else np.all(arr >= 0)
    if not np.all(np.isfinite(arr)) or not lo_ok or not np.all(arr <= 1):
        allowed = "(0, 1]" if open_low else "[0, 1]"
        raise ValueError(f"{field} must lie in {allowed}, got {value!r}")


def check_preference(field: str, w, n_objectives: int):
    """Checks a preference (or a batch of them, on the last axis) lies on the simplex.

    A preference must have ``n_objectives`` entries, be finite, be >= 0 and sum to 1 within
    ``PREFERENCE_TOLERANCE`` (paper section 3: linear scalarization over normalised weights).

    Returns:
        ``w`` unchanged (so the call can be used inline).
    """
    if not is_concrete(w):
        return w
    arr = np.asarray(w, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != n_objectives:
        raise ValueError(
            f"{field} must have {n_objectives} entries (one per objective) on its last axis, "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} must be finite (no NaN or inf), got {np.asarray(w).tolist()}")
    if np.any(arr < 0):
        raise ValueError(f"{field} must be >= 0 in every entry, got {np.asarray(w).tolist()}")
    sums = arr.sum(axis=-1)
    if np.any(np.abs(sums - 1.0) > PREFERENCE_TOLERANCE):
        raise ValueError(
            f"{field} must sum to 1 (within {PREFERENCE_TOLERANCE:g}); its entries sum to "
            f"{np.asarray(sums).tolist()}"
        )
    return w


def check_actions(field: str, actions, n_actions: int = 4) -> None:
    """Checks concrete actions are integers in ``0..n_actions-1``; skipped for tracers."""
    if not is_concrete(actions):
        return
    arr = np.asarray(actions)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{field} must be an integer action code 0..{n_actions - 1}, got {actions!r}")
    if np.any(arr < 0) or np.any(arr >= n_actions):
        raise ValueError(
            f"{field} must be in 0..{n_actions - 1} (0 up, 1 down, 2 left, 3 right), got "
            f"{arr.tolist()}"
        )


def check_finite(field: str, value) -> None:
    """Checks a concrete float input has no NaN/inf; skipped for tracers."""
    if not is_concrete(value):
        return
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} must be finite (no NaN or inf), got {value!r}")


def check_known_keys(field: str, given: Iterable[str], allowed: Sequence[str]) -> None:
    """Refuses unknown keyword overrides, naming the closest allowed key."""
    for key in given:
        if key not in allowed:
            check_choice(field, key, allowed)
