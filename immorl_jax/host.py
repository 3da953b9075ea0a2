"""Host devices: one XLA CPU device per core, so batched runs can shard over cores.

On a CPU, XLA splits each of our many tiny ops over all cores, and the thread hand-offs cost
more than the op does. One CPU device per core, with the seed axis sharded over them
(``immorl_jax.parallel``), keeps every core busy on its own agents instead, with no hand-offs
(the timings are in ``benchmarks/README.md``). XLA reads its flags once, when the CPU
backend starts, so the device count must be asked for before any JAX computation:
``immorl_jax.use_host_devices()`` adds ``--xla_force_host_platform_device_count`` to
``XLA_FLAGS``. ``import immorl_jax`` changes nothing by itself; the command line, the
benchmarks and the notebooks make the call first thing. Nothing is changed when the user has
set that flag, and when the backend has already started the call says so (a ``RuntimeWarning``,
once per process) instead of failing silently. ``IMMORL_JAX_HOST_DEVICES`` (e.g. ``1``), when
set, is used instead of the core count.
"""

from __future__ import annotations

import os
import re
import warnings

_FLAG = "--xla_force_host_platform_device_count"
_FLAG_VALUE = re.compile(re.escape(_FLAG) + r"=(\d+)")
_ENV = "IMMORL_JAX_HOST_DEVICES"
_warned = False  # the "JAX already started" warning is given once per process


def default_host_devices() -> int:
    """Cores this process may use (``os.sched_getaffinity`` where available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # a jax without this hook: be safe, change nothing
        return True


def _wanted(count: int | None) -> int:
    if count is not None:
        return count
    env = os.environ.get(_ENV, "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return default_host_devices()


def use_host_devices(count: int | None = None) -> int:
    """Asks XLA for ``count`` CPU devices (default: one per core); call before any JAX work.

    Before JAX's backend has started, adds ``--xla_force_host_platform_device_count=N`` to
    ``XLA_FLAGS``, with N = ``count``, else ``$IMMORL_JAX_HOST_DEVICES`` (a positive integer),
    else the number of cores this process may use. A flag already in ``XLA_FLAGS`` (the user's
    choice, or an earlier call) is left as it is. Once the backend has started, the device count
    is fixed for the process: nothing is changed, and a ``RuntimeWarning`` (once per process)
    says how many devices are in force and how to get more.

    Args:
        count: CPU devices wanted, a positive integer; ``None`` for the default above.

    Returns:
        The number of devices the runs will use: N, the count the existing flag gives, or,
        once the backend has started, ``len(jax.local_devices())``.

    Raises:
        ValueError: ``count`` is not a positive integer.
    """
    global _warned
    if count is not None:
        from immorl_jax import validation

        count = validation.check_positive_int("count", count)
    flags = os.environ.get("XLA_FLAGS", "")
    match = _FLAG_VALUE.search(flags)
    started = _backend_started()
    if not started:
        if match:
            return int(match.group(1))
        n = _wanted(count)
        os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={n}".strip()
        return n
    import jax

    in_force = len(jax.local_devices())
    if match and int(match.group(1)) == in_force:  # the flag was there when JAX started
        return in_force
    if not _warned:
        _warned = True
        n = int(match.group(1)) if match else _wanted(count)
        warnings.warn(
            f"immorl_jax.use_host_devices(): JAX already started with {in_force} device(s), so the "
            f"runs use {in_force} device(s). To get {n}, call "
            f"immorl_jax.use_host_devices() before any JAX computation (a notebook's first cell), "
            f"or restart and set XLA_FLAGS={_FLAG}={n}.",
            RuntimeWarning,
            stacklevel=2,
        )
    return in_force


def rng_mode():
    """The PRNG mode every compiled ``immorl_jax`` program traces and runs under.

    ``jax_threefry_partitionable=False``: with the partitionable default, each vmapped random
    draw compiles several times slower on XLA:CPU, and a training run has dozens of draws
    (the timings are in ``benchmarks/README.md``). We split the batch ourselves
    (``immorl_jax.parallel``: each slice draws its own agents' numbers), so partitionable draws
    buy nothing. Used as a context around our entry points only, so the user's own JAX code
    keeps the global setting, and our random streams do not depend on it.
    """
    import jax

    return jax.threefry_partitionable(False)
