"""Host-device set-up: one XLA CPU device per core, so batched runs can shard over cores.

On a CPU, XLA splits each of our many tiny ops over all cores, and the thread hand-offs cost
more than the op (1,000 S-QL agents ran 3.4x slower that way on 2 cores). One CPU device per
core, with the seed axis sharded over them (``immorl_jax.parallel``), keeps every core busy on
its own agents instead (1.9x faster than one device). XLA reads its flags when the CPU backend
starts, so we add ``--xla_force_host_platform_device_count`` to ``XLA_FLAGS`` at import, before
any computation. Nothing is changed when the user has set that flag, when the backend has already
started, or when ``IMMORL_JAX_HOST_DEVICES`` is set (its value, e.g. ``1``, is used instead of
the core count).
"""

from __future__ import annotations

import os

_FLAG = "--xla_force_host_platform_device_count"


def default_host_devices() -> int:
    """Cores this process may use (``os.sched_getaffinity`` where available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def configure_host_devices() -> None:
    """Adds the host-device flag to ``XLA_FLAGS`` if nothing has fixed it yet."""
    flags = os.environ.get("XLA_FLAGS", "")
    if _FLAG in flags:
        return
    try:
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return
    except (ImportError, AttributeError):  # a jax without this hook: be safe, change nothing
        return
    wanted = os.environ.get("IMMORL_JAX_HOST_DEVICES", "")
    count = int(wanted) if wanted.isdigit() and int(wanted) > 0 else default_host_devices()
    if count > 1:
        os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={count}".strip()


def rng_mode():
    """The PRNG mode every compiled ``immorl_jax`` program traces and runs under.

    ``jax_threefry_partitionable=False``: with the partitionable default, each vmapped random
    draw compiled ~7x slower on XLA:CPU (about 2 s against 0.3 s per draw in jax 0.10, measured
    here), and a training run has dozens of draws. We shard with ``shard_map`` (each device
    draws its own agents' numbers), so partitionable draws buy nothing. Used as a context
    around our entry points only, so the user's own JAX code keeps the global setting, and our
    random streams do not depend on it.
    """
    import jax

    return jax.threefry_partitionable(False)
