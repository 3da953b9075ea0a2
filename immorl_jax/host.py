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

    Entering it also compiles threefry on CPU as straight-line code (``use_unrolled_threefry``).
    """
    import jax

    use_unrolled_threefry()
    return jax.threefry_partitionable(False)


# Threefry-2x32's rotation constants, 4 rounds each, alternating (Salmon et al. 2011, table 4).
_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = 0x1BD11BDA  # the key schedule's constant (Threefish)
_unrolled = False  # the CPU lowering below is registered once per process


def _rotate_left(x, d: int):
    from jax import lax
    import numpy as np

    return lax.shift_left(x, np.uint32(d)) | lax.shift_right_logical(x, np.uint32(32 - d))


def threefry2x32_unrolled(key1, key2, x1, x2):
    """Threefry-2x32 with 20 rounds (Salmon et al. 2011): the hash of the counter words
    ``(x1, x2)`` under the key ``(key1, key2)``, uint32 arrays broadcast together, written as
    straight-line elementwise ops: 5 key injections of 4 rounds each. The same function as
    ``jax.extend.random.threefry2x32_p`` (tests/test_threefry_lowering.py checks the reference
    implementation's known answers and JAX's own lowering, bit for bit)."""
    import jax.numpy as jnp
    import numpy as np

    shape = jnp.broadcast_shapes(jnp.shape(key1), jnp.shape(key2), jnp.shape(x1), jnp.shape(x2))
    key1, key2, x1, x2 = (jnp.broadcast_to(jnp.asarray(a, jnp.uint32), shape) for a in (key1, key2, x1, x2))
    ks = (key1, key2, key1 ^ key2 ^ np.uint32(_PARITY))
    a, b = x1 + ks[0], x2 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            a = a + b
            b = _rotate_left(b, r) ^ a
        a = a + ks[(i + 1) % 3]
        b = b + ks[(i + 2) % 3] + np.uint32(i + 1)
    return a, b


def use_unrolled_threefry() -> None:
    """Lowers JAX's threefry hash on CPU as ``threefry2x32_unrolled`` from now on in this
    process (once; ``rng_mode`` calls it).

    JAX lowers it on CPU as a rolled loop (5 iterations of 4 rounds), and XLA:CPU compiles each
    of a program's draws, splits and fold-ins into a ``while`` with a copy of every carried
    array: about half of a program's kernels (``benchmarks/README.md``). Straight-line rounds
    fuse into one elementwise kernel per draw instead. The hash is the same, so every key,
    split and draw is the same bits as under JAX's own lowering, in our programs and in the
    user's JAX code alike; only the compiled form differs (the timings are in docs/speed.md).
    """
    global _unrolled
    if _unrolled:
        return
    from jax.extend.random import threefry2x32_p
    from jax.interpreters import mlir

    mlir.register_lowering(threefry2x32_p, mlir.lower_fun(threefry2x32_unrolled, multiple_results=True),
                           platform="cpu")
    _unrolled = True
