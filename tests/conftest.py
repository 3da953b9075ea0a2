"""Shared pytest set-up: long runs are opt-in with ``--slow``; one XLA compile cache per session.

The cache (a fresh temporary folder, or ``$IMMORL_JAX_CACHE_DIR``) is shared with the CLI and
notebook runs the tests start, and with both pytest-xdist workers (they inherit the variable
set here by the controlling process), so a program compiled once in the session is loaded, not
compiled again, by the next process that needs it.
"""

import os
import tempfile

import pytest

os.environ.setdefault("IMMORL_JAX_CACHE_DIR", tempfile.mkdtemp(prefix="immorl_jax_xla_"))

import jax  # noqa: E402  (after the cache folder is chosen)

import immorl_jax  # noqa: E402

immorl_jax.use_host_devices()  # one XLA CPU device per core, as the CLI does; before any JAX work
jax.config.update("jax_compilation_cache_dir", os.environ["IMMORL_JAX_CACHE_DIR"])


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", default=False, help="also run the long tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="long run: pass --slow to include it")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
