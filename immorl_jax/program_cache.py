"""Traced programs kept on disk, so a rerun neither traces nor lowers them.

JAX's own persistent compile cache (``jax_compilation_cache_dir``) keys a program by its
lowered form: a rerun still traces and lowers every program to find its entry, which for one
of our run programs is 2-6 s of Python (docs/speed.md: most of a warm rerun of a quick study).
This cache sits above it and is keyed by what *made* the program instead: the name of the
function and its static configuration (the env and ``RunStatic``, given by the caller), the
arguments' tree, shapes and dtypes, and everything else that can change the program
(``environment()``: our source's hash and JAX's versions, the JAX settings that shape a
program, ``XLA_FLAGS``, the backend and its devices). An entry is the program exported
(``jax.export``: its StableHLO and signature), so a hit reads it in milliseconds, wraps it in
a one-call program (0.1-0.3 s to lower) whose compilation JAX's persistent cache then serves.

Why not serialized executables (``jax.experimental.serialize_executable``), which would skip
XLA too: on jax 0.10's CPU backend, a large program of ours loaded in a fresh process crashes
(a segfault, or "Function ... fusion not found") unless the same program was lowered in that
process first (docs/speed.md has the experiment). JAX's own cache loads executables with
state that path lacks; going through it is the safe way.

Safety: a key that differs in any part is a miss (traced, exported, stored); an entry that is
corrupt, was written for another key, or will not load is dropped with a ``RuntimeWarning``
(``immorl_jax.disk_cache``) and traced again, so a stored entry never stands in for another
program. Only programs whose code is all ours are cached (``cacheable``): an env or method
from another package is not in ``environment()``'s source hash, so its programs are traced as
before and go through JAX's cache alone. A program the exporter refuses is compiled the plain
way (a warning, once per program).

The cache is off until ``disk_cache.enable()`` (the CLI's default; ``--no-cache`` leaves it
off); entries live in its ``programs/`` folder.
"""

from __future__ import annotations

import contextlib
import functools
import os
import pickle
import warnings
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp

from immorl_jax import disk_cache

_KIND = "programs"
# The JAX settings that change what a traced program computes. (Our programs trace under
# host.rng_mode(); its setting is read for the key inside it.)
_SETTINGS = ("jax_enable_x64", "jax_threefry_partitionable", "jax_default_prng_impl",
             "jax_default_matmul_precision", "jax_numpy_dtype_promotion", "jax_numpy_rank_promotion",
             "jax_enable_checks", "jax_debug_nans", "jax_debug_infs", "jax_disable_jit")


def cacheable(*objects) -> bool:
    """Whether every object (an env, a method) is of a class defined in ``immorl_jax``, so its
    code is part of ``disk_cache.code_version()``."""
    return all(type(o).__module__.split(".")[0] == "immorl_jax" for o in objects)


@functools.lru_cache(maxsize=None)
def _backend() -> str:
    devices = jax.local_devices()
    first = devices[0]
    return f"{first.platform}:{getattr(first, 'device_kind', '')}:{first.client.platform_version} x{len(devices)}"


def environment() -> str:
    """Everything beside the program's own name, config and arguments that shapes it: our
    code's version, the JAX settings in force, ``XLA_FLAGS`` and the devices."""
    settings = ",".join(f"{name}={getattr(jax.config, name, None)!r}" for name in _SETTINGS)
    return f"{disk_cache.code_version()}|{settings}|XLA_FLAGS={os.environ.get('XLA_FLAGS', '')}|{_backend()}"


def key(program: str, signature) -> str:
    """The full key of ``program`` (its caller-given identity) for arguments of ``signature``
    (``parallel``'s tree and abstract values of one slice)."""
    tree, avals = signature
    return f"{program}|{tree!r}|{tuple(str(a) for a in avals)!r}|{environment()}"


def _is_key(x) -> bool:
    return jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _raw(leaves):
    """Typed PRNG keys as their key data (the exported program takes and gives plain arrays)."""
    return [jax.random.key_data(x) if _is_key(x) else x for x in leaves]


class Entry(NamedTuple):
    """A stored program: exported over the flat leaves of its arguments (keys as key data),
    with what turns its flat outputs back into the function's result."""

    exported: "jax.export.Exported"
    out_tree: object  # the result's tree structure
    out_impls: tuple  # per output leaf: its PRNG impl's name for a key, else None


def export(fn, args) -> Optional[Entry]:
    """``fn(*args)`` traced and exported (call it under the config the program runs in, e.g.
    ``host.rng_mode()``); None, with a warning, if the exporter refuses it."""
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    in_impls = [jax.random.key_impl(x) if _is_key(x) else None for x in leaves]
    out_meta = {}

    def flat(*raw):
        typed = [x if impl is None else jax.random.wrap_key_data(x, impl=impl) for x, impl in zip(raw, in_impls)]
        out_leaves, out_tree = jax.tree_util.tree_flatten(fn(*jax.tree_util.tree_unflatten(in_tree, typed)))
        out_meta["tree"] = out_tree
        out_meta["impls"] = tuple(str(jax.random.key_impl(x)) if _is_key(x) else None for x in out_leaves)
        return _raw(out_leaves)

    # named after the program, so XLA's logs and profiles say which one it is
    flat.__name__ = flat.__qualname__ = getattr(fn, "__name__", "program")
    try:
        exported = jax.export.export(jax.jit(flat))(*_raw(leaves))
    except Exception as err:  # noqa: BLE001  (a program the exporter refuses still runs, uncached)
        warnings.warn(f"immorl_jax cache: this program cannot be kept ({type(err).__name__}: {err}); "
                      "it is traced again in every process", RuntimeWarning, stacklevel=2)
        return None
    return Entry(exported, out_meta["tree"], out_meta["impls"])


_retracing = False


@contextlib.contextmanager
def retracing():
    """Inside the block no program is read from the cache: each is traced and lowered again
    (then exported and written over its entry, as on a miss), while XLA's compile cache still
    serves its compiled code, which is the same program's. So a count of how often the code
    traces a program (a test of one compilation per configuration) sees every trace, without
    compiling again what the session has compiled."""
    global _retracing
    before, _retracing = _retracing, True
    try:
        yield
    finally:
        _retracing = before


def read(full_key: str) -> Optional[Entry]:
    """The entry stored under ``full_key``; None on a miss (or when the cache is off, inside
    ``retracing``, or when the entry would not load: then it is dropped, with a warning)."""
    if _retracing:
        return None
    payload = disk_cache.read(_KIND, full_key)
    if payload is None:
        return None
    try:
        blob, out_tree, out_impls = pickle.loads(payload)
        return Entry(jax.export.deserialize(bytearray(blob)), out_tree, tuple(out_impls))
    except Exception as err:  # noqa: BLE001  (any failure to load is a miss, never a wrong program)
        disk_cache.drop(_KIND, full_key, f"would not load: {type(err).__name__}: {err}")
        return None


def write(full_key: str, entry: Entry) -> bool:
    """Stores ``entry`` under ``full_key`` (nothing when the cache is off)."""
    if disk_cache.root() is None:
        return False
    payload = pickle.dumps((bytes(entry.exported.serialize()), entry.out_tree, entry.out_impls),
                           protocol=pickle.HIGHEST_PROTOCOL)
    return disk_cache.write(_KIND, full_key, payload)


def lower(entry: Entry, args) -> "jax.stages.Lowered":
    """The one-call program that runs ``entry`` on arguments shaped like ``args``, lowered
    (its compilation is JAX's: through its persistent cache)."""
    def loaded(*raw):
        return entry.exported.call(*raw)

    # "<program>_loaded" in XLA's logs: the stored program, not a fresh trace of it
    loaded.__name__ = loaded.__qualname__ = f"{entry.exported.fun_name}_loaded"
    return jax.jit(loaded).lower(*_raw(jax.tree_util.tree_leaves(args)))


class Program:
    """A compiled ``entry``, called like the ``jax.stages.Compiled`` of the function it was
    exported from: the same arguments (typed keys included), the same result tree."""

    def __init__(self, compiled: "jax.stages.Compiled", entry: Entry):
        self.compiled = compiled
        self.entry = entry

    def __call__(self, *args):
        out = self.compiled(*_raw(jax.tree_util.tree_leaves(args)))
        typed = [x if impl is None else jax.random.wrap_key_data(x, impl=impl)
                 for x, impl in zip(out, self.entry.out_impls)]
        return jax.tree_util.tree_unflatten(self.entry.out_tree, typed)
