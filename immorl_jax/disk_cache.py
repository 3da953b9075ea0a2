"""What a rerun already has, kept on disk: compiled programs, and exact solutions of layouts.

STYLE 13: a rerun loads what an earlier run computed, keyed on everything that shapes it, as
ccache and Bazel do for builds. This module is the one place that knows where that lives and
how an entry is written and read; what goes in it, and its key, belong to the module that
computes it (``immorl_jax.program_cache``: serialized executables; ``immorl_jax.oracle``:
oracle values and coverage sets).

The cache is off until ``enable`` is called (the command line does, unless ``--no-cache``;
a notebook or script may). Its folder is, in order: ``enable(path)``'s path,
``$IMMORL_JAX_CACHE_DIR``, ``~/.cache/immorl_jax``; each kind of entry has a subfolder
(``programs/``, ``oracle/``; XLA's own compile cache is ``xla/``).

An entry is one file named by the SHA-256 of its key, holding the key itself and a checksum
of its payload. A read whose key differs (a collision, however unlikely), whose checksum fails
or that cannot be read at all is dropped with a ``RuntimeWarning`` and reported as a miss, so
the caller computes again: the cache never serves a wrong answer, and a corrupt entry costs one
recomputation. Writes go to a temporary file renamed into place, so a run interrupted while
writing leaves no half-written entry, and two processes that write the same entry both
succeed. Every key includes ``code_version()``: the package's version and a hash of its
source, with JAX's and jaxlib's versions, so an edit of any module of ``immorl_jax`` starts
afresh.
"""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
import warnings
from typing import Optional

_MAGIC = b"immorl-jax-cache/1\n"
_ENV = "IMMORL_JAX_CACHE_DIR"
_root: Optional[str] = None  # the folder in force; None: the cache is off
KINDS = ("programs", "oracle", "xla")


def default_root() -> str:
    """``$IMMORL_JAX_CACHE_DIR``, else ``~/.cache/immorl_jax``."""
    return os.environ.get(_ENV) or os.path.join(os.path.expanduser("~"), ".cache", "immorl_jax")


def enable(path: Optional[str] = None) -> str:
    """Turns the on-disk cache on, in ``path`` (default: ``default_root()``), and points JAX's
    persistent compile cache at its ``xla/`` subfolder, for every program, however quick to
    compile (JAX's default keeps only those that took a second or more). Returns the folder."""
    import jax

    global _root
    root = os.path.abspath(os.path.expanduser(path or default_root()))
    os.makedirs(root, exist_ok=True)
    _root = root
    jax.config.update("jax_compilation_cache_dir", os.path.join(root, "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return root


def disable() -> None:
    """Turns the on-disk cache off for this process (nothing is read or written; XLA's compile
    cache stays as it is)."""
    global _root
    _root = None


def root() -> Optional[str]:
    """The cache's folder, or None when it is off."""
    return _root


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """The package's version, a SHA-256 of every ``.py`` file of ``immorl_jax`` (names and
    contents), and JAX's and jaxlib's versions: part of every key, so changed code never reads
    an entry written by other code."""
    import jax
    import jaxlib

    try:
        from importlib.metadata import version

        ours = version("immorl_jax")
    except Exception:  # noqa: BLE001  (running from a source tree that is not installed)
        ours = "source"
    top = os.path.dirname(os.path.abspath(__file__))
    digest = hashlib.sha256()
    for folder, dirs, files in os.walk(top):
        dirs.sort()
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                digest.update(os.path.relpath(path, top).encode() + b"\0")
                with open(path, "rb") as f:
                    digest.update(f.read() + b"\0")
    return f"immorl_jax={ours}+{digest.hexdigest()[:20]} jax={jax.__version__} jaxlib={jaxlib.__version__}"


def _path(kind: str, key: str) -> Optional[str]:
    if _root is None:
        return None
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return os.path.join(_root, kind, hashlib.sha256(key.encode()).hexdigest())


def _drop(path: str, why: str) -> None:
    warnings.warn(f"immorl_jax cache: dropped {path} ({why}); computing it again", RuntimeWarning, stacklevel=3)
    try:
        os.remove(path)
    except OSError:
        pass


def read(kind: str, key: str) -> Optional[bytes]:
    """The payload stored under ``key``, or None (the cache is off, nothing is stored, or the
    entry was unreadable, for another key, or corrupt: then it is removed, with a warning)."""
    path = _path(kind, key)
    if path is None or not os.path.exists(path):
        return None
    try:
        with open(path, "rb") as f:
            blob = f.read()
    except OSError as err:
        _drop(path, f"unreadable: {err}")
        return None
    head = len(_MAGIC)
    try:
        if blob[:head] != _MAGIC:
            raise ValueError("not a cache entry")
        n_key = int.from_bytes(blob[head:head + 8], "little")
        stored_key = blob[head + 8:head + 8 + n_key]
        digest = blob[head + 8 + n_key:head + 40 + n_key]
        payload = blob[head + 40 + n_key:]
        if stored_key != key.encode():
            raise ValueError("another key")
        if hashlib.sha256(payload).digest() != digest:
            raise ValueError("checksum mismatch")
    except ValueError as err:
        _drop(path, str(err))
        return None
    return payload


def write(kind: str, key: str, payload: bytes) -> bool:
    """Stores ``payload`` under ``key`` (atomically: a temporary file renamed into place).
    Returns whether it was written (False when the cache is off or the folder is not
    writable: a cache that cannot be written only costs time, so that is a warning)."""
    path = _path(kind, key)
    if path is None:
        return False
    encoded = key.encode()
    blob = _MAGIC + len(encoded).to_bytes(8, "little") + encoded + hashlib.sha256(payload).digest() + payload
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), prefix=".tmp-")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except OSError as err:
        warnings.warn(f"immorl_jax cache: could not write {path} ({err})", RuntimeWarning, stacklevel=2)
        return False
    return True


def drop(kind: str, key: str, why: str) -> None:
    """Removes the entry under ``key`` with a warning: for a caller whose entry read back but
    could not be used (a program that would not load)."""
    path = _path(kind, key)
    if path is not None and os.path.exists(path):
        _drop(path, why)
