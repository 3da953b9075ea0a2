"""The oracle's solutions kept on disk, so a rerun, and every other study on the same layouts,
reads them instead of solving again (docs/speed.md: most of a warm rerun of a quick study was
the oracle solving what the last run had solved).

``values`` and ``coverage_sets`` are ``immorl_jax.oracle``'s batched solvers
(``optimal_values`` / ``random_values``, ``coverage_sets``) behind a ``disk_cache`` entry keyed
by the batch's content: which solver, the env (its ``repr``: every structural field), every
leaf of the layouts' stack (shape, dtype and bytes) and of the weights, and the code's version
(``disk_cache.code_version()``, which every key holds). The same batch of the same layouts
under the same code reads the stored floats: the numbers a solve gives, bit for bit (float64
stored as float64). Anything else is a miss and is solved; a corrupt entry is dropped with a
warning and solved (``disk_cache``). An env whose class is not ours (a plugin) is solved every
time, as its model's code is not in the version hash.

With the cache off (``disk_cache.enable`` not called: the library's default; the CLI calls it
unless ``--no-cache``) these are the oracle's functions and nothing is written.
"""

from __future__ import annotations

import hashlib
import io

import jax
import numpy as np

from immorl_jax import disk_cache, oracle, program_cache

_KIND = "oracle"
_RULES = ("optimal", "random")


def _key(what: str, env, *trees) -> str:
    digest = hashlib.sha256()
    for tree in trees:
        for leaf in jax.tree_util.tree_leaves(tree):
            arr = np.ascontiguousarray(np.asarray(leaf))
            digest.update(f"{arr.shape}{arr.dtype.str};".encode())
            digest.update(arr.tobytes())
    return f"{what}|{env!r}|{digest.hexdigest()}|{disk_cache.code_version()}"


def _encode(arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, *arrays)
    return buf.getvalue()


def _decode(payload: bytes):
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as data:
            return [data[f"arr_{i}"] for i in range(len(data.files))]
    except Exception:  # noqa: BLE001  (checksummed, so only a format change reaches here)
        return None


def _stored(what: str, env, args, solve):
    """``solve()`` (a list of arrays), read from the cache when an entry for ``args`` exists."""
    if disk_cache.root() is None or not program_cache.cacheable(env):
        return solve()
    key = _key(what, env, *args)
    payload = disk_cache.read(_KIND, key)
    if payload is not None:
        arrays = _decode(payload)
        if arrays is not None:
            return arrays
        disk_cache.drop(_KIND, key, "unreadable arrays")
    arrays = solve()
    disk_cache.write(_KIND, key, _encode(arrays))
    return arrays


def values(rule: str, env, params, w) -> np.ndarray:
    """``oracle.optimal_values`` (``rule="optimal"``) or ``oracle.random_values``
    (``"random"``) of a stack of layouts and their preferences (SPEC 7's references), read from
    the cache when this batch was solved before. Same arguments and checks as those.

    Returns:
        (n,) float64.
    """
    if rule not in _RULES:
        raise ValueError(f"rule must be one of {_RULES}, got {rule!r}")
    solver = oracle.optimal_values if rule == "optimal" else oracle.random_values
    w = np.asarray(w, np.float64)
    return _stored(f"values:{rule}", env, (params, w), lambda: [solver(env, params, w)])[0]


def coverage_sets(env, params, weights=None) -> list:
    """``oracle.coverage_sets`` of a stack of layouts (SPEC 2 and 7: the exact convex coverage
    set of each over ``weights``), read from the cache when this batch was solved before.

    Returns:
        A list of n (k_i, M) float64 arrays.
    """
    spec = weights if isinstance(weights, str) or weights is None else np.asarray(weights, np.float64)
    tag = "default" if spec is None else spec if isinstance(spec, str) else "grid"
    args = (params,) if isinstance(spec, (str, type(None))) else (params, spec)
    return _stored(f"coverage:{tag}", env, args, lambda: oracle.coverage_sets(env, params, weights))


def coverage_set_sizes(env, params, weights=None) -> np.ndarray:
    """(n,) int: the number of points of each layout's coverage set (``coverage_sets``)."""
    return np.array([len(c) for c in coverage_sets(env, params, weights)], np.int64)
