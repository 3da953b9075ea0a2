"""Shared pytest set-up: long runs are opt-in with ``--slow``; one on-disk cache per session.

The cache (``immorl_jax.disk_cache``: programs, XLA's compile cache, the oracle's solutions; in
a fresh temporary folder, or ``$IMMORL_JAX_CACHE_DIR``) is on, as in the CLI, and shared with
the CLI and notebook runs the tests start and with both pytest-xdist workers (they inherit the
variable set here by the controlling process), so a program traced and compiled once in the
session is loaded, not traced or compiled again, by the next process that needs it.
"""

import os
import tempfile

import pytest

os.environ.setdefault("IMMORL_JAX_CACHE_DIR", tempfile.mkdtemp(prefix="immorl_jax_cache_"))

import immorl_jax  # noqa: E402  (after the cache folder is chosen)
from immorl_jax import disk_cache  # noqa: E402

immorl_jax.use_host_devices()  # one XLA CPU device per core, as the CLI does; before any JAX work
disk_cache.enable()  # $IMMORL_JAX_CACHE_DIR, as the CLI's default


@pytest.fixture
def disk_cache_dir(tmp_path):
    """The on-disk cache in a fresh folder for one test (its path), then the session's again."""
    import jax

    before = disk_cache.root()
    xla = jax.config.jax_compilation_cache_dir
    root = disk_cache.enable(str(tmp_path / "cache"))
    yield root
    if before is None:
        disk_cache.disable()
    else:
        disk_cache.enable(before)
    jax.config.update("jax_compilation_cache_dir", xla)


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", default=False, help="also run the long tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="long run: pass --slow to include it")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
