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
# How alike a misspelt name and an allowed one must be for a suggestion (difflib's ratio: two
# three-letter names that share two letters score 0.67); below it, a guess (an unknown method name matched to a known one by a
# shared suffix) misleads more than it helps.
SUGGEST_CUTOFF = 0.6


def is_concrete(x) -> bool:
    """True when ``x`` holds a value we can read now (not a tracer inside jit/vmap)."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def check_choice(field: str, value, allowed: Sequence[str]) -> str:
    """Checks that ``value`` is one of ``allowed``; suggests the closest name otherwise."""
    if isinstance(value, str) and value in allowed:
        return value
    close = difflib.get_close_matches(str(value), list(allowed), n=1, cutoff=SUGGEST_CUTOFF)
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


def check_bool(field: str, value) -> bool:
    """A switch: ``True`` or ``False`` (not 0/1, not a string)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field} must be True or False, got {value!r}")
    return bool(value)


def _interval(low, high, low_open: bool, high_open: bool) -> str:
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return f"{'(' if low_open or low is None else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"


def check_number(field: str, value, *, low=None, high=None, low_open: bool = False, high_open: bool = False,
                 scalar: bool = False):
    """A real number (or, unless ``scalar``, an array of them: a sweep's values) in the interval
    from ``low`` to ``high`` (either end open when asked, unbounded when ``None``); finite.
    Skipped for tracers.

    Returns:
        ``value`` unchanged.
    """
    if not is_concrete(value):
        return value
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None:
        raise ValueError(f"{field} must be a number in {_interval(low, high, low_open, high_open)}, got {value!r}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    if arr.dtype.kind not in "iuf" or (scalar and arr.ndim):
        raise ValueError(f"{field} must be a number in {_interval(low, high, low_open, high_open)}, got {value!r}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} must be finite (no NaN or inf), got {value!r}")
    ok = np.ones(arr.shape, bool)
    if low is not None:
        ok &= arr > low if low_open else arr >= low
    if high is not None:
        ok &= arr < high if high_open else arr <= high
    if not np.all(ok):
        raise ValueError(f"{field} must lie in {_interval(low, high, low_open, high_open)}, got {value!r}")
    return value


def check_unit_interval(field: str, value, *, open_low: bool = False) -> None:
    """A rate in [0, 1] (or (0, 1] with ``open_low``); skipped for tracers."""
    check_number(field, value, low=0.0, high=1.0, low_open=open_low)


def as_float_array(field: str, value) -> np.ndarray:
    """``value`` as a float64 array, or a ``ValueError`` naming ``field`` (not numpy's own)."""
    if isinstance(value, (str, bytes)) or value is None:
        raise ValueError(f"{field} must be an array of numbers, got {value!r}")
    try:
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise TypeError
        return arr.astype(np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be an array of numbers, got {value!r}") from None


def check_points(field: str, value, n_columns: int | None = None) -> np.ndarray:
    """An (n, M) float array with n >= 1 (``M = n_columns`` when given), finite."""
    arr = as_float_array(field, value)
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ValueError(f"{field} must be an (n, M) array with n >= 1, got shape {arr.shape}")
    if n_columns is not None and arr.shape[1] != n_columns:
        raise ValueError(f"{field} must have {n_columns} columns (one per objective), got {arr.shape[1]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} must be finite (no NaN or inf)")
    return arr


def check_key(field: str, key, *, batch: bool = False) -> None:
    """A JAX PRNG key: ``jax.random.key(seed)`` (or a legacy uint32 ``PRNGKey``), or with
    ``batch`` a 1-D array of typed keys, one per agent. Skipped for tracers."""
    if not is_concrete(key):
        return
    how = "jax.random.split(jax.random.key(seed), n)" if batch else "jax.random.key(seed)"
    try:
        arr = jax.numpy.asarray(key)
    except (TypeError, ValueError):
        arr = None
    if arr is not None and jax.numpy.issubdtype(arr.dtype, jax.dtypes.prng_key):
        if arr.ndim == (1 if batch else 0):
            return
    elif arr is not None and not batch and arr.dtype == np.uint32 and arr.shape == (2,):
        return  # a legacy raw key
    what = "a 1-D array of typed PRNG keys, one per agent" if batch else "one PRNG key"
    if arr is None:
        shown = repr(key)
    elif jax.numpy.issubdtype(arr.dtype, jax.dtypes.prng_key):
        shown = f"typed keys of shape {tuple(arr.shape)}"
    else:
        shown = f"a {arr.dtype} array of shape {tuple(arr.shape)}"
    raise ValueError(f"{field} must be {what} (e.g. {how}), got {shown}")


def check_int_seed(field: str, value) -> int:
    """An integer seed (a master PRNG seed such as a study's ``key``; no bool) as an int."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{field} must be an integer seed, got {value!r}")
    return int(value)


def check_preference(field: str, w, n_objectives: int, *, normalize: bool = False,
                     rescale_hint: bool = True):
    """Checks a preference (or a batch of them, on the last axis) lies on the simplex.

    A preference must have ``n_objectives`` entries, be finite, be >= 0 and sum to 1 within
    ``PREFERENCE_TOLERANCE`` (paper Definition 2.3: the weights of a preference sum to one).
    With ``normalize=True`` any finite, non-negative ``w`` with a positive sum is accepted and
    divided by its sum instead (``[1, 3]`` becomes ``[0.25, 0.75]``). ``rescale_hint=False``: a
    caller without that option, whose message does not suggest it. A batch's message names its
    first row off the simplex.

    Returns:
        ``w`` unchanged (so the call can be used inline), or normalised (float64 numpy; a
        traced ``w`` is divided by its sum in the trace).
    """
    if not is_concrete(w):
        return w / jax.numpy.sum(w, axis=-1, keepdims=True) if normalize else w
    arr = as_float_array(field, w)
    if arr.ndim == 0 or arr.shape[-1] != n_objectives:
        raise ValueError(
            f"{field} must have {n_objectives} entries (one per objective) on its last axis, "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} must be finite (no NaN or inf), got {arr.tolist()}")
    if np.any(arr < 0):
        raise ValueError(f"{field} must be >= 0 in every entry, got {arr.tolist()}")
    sums = arr.sum(axis=-1, keepdims=normalize)
    if normalize:
        if np.any(sums <= 0):
            raise ValueError(f"{field} cannot be normalized: its entries sum to 0, got {arr.tolist()}")
        return arr / sums
    off = np.abs(sums - 1.0) > PREFERENCE_TOLERANCE
    if np.any(off):
        hint = "; pass normalize=True to rescale it" if rescale_hint else ""
        where = (f"its entries sum to {np.asarray(sums).tolist()}" if arr.ndim == 1 else
                 f"row {int(np.flatnonzero(off.reshape(-1))[0])} sums to {float(sums.reshape(-1)[off.reshape(-1)][0])!r}")
        raise ValueError(f"{field} must sum to 1 (within {PREFERENCE_TOLERANCE:g}{hint}); {where}")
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
    arr = as_float_array(field, value)
    if not np.all(np.isfinite(arr)):
        shown = arr.tolist() if arr.size <= 20 else f"{np.sum(~np.isfinite(arr))} non-finite of {arr.size} entries"
        raise ValueError(f"{field} must be finite (no NaN or inf), got {shown}")


def check_known_keys(field: str, given: Iterable[str], allowed: Sequence[str]) -> None:
    """Refuses unknown keyword overrides, naming the closest allowed key."""
    for key in given:
        if key not in allowed:
            check_choice(field, key, allowed)
