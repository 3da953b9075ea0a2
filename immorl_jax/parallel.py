"""Running a per-agent function over a batch of agents, sharded over the local devices.

``sharded_vmap(fn)`` turns ``fn(*args)`` written for one agent into a jitted function over a
leading batch axis, split across devices with ``jax.shard_map`` (``sharded(fn)`` does the same
for a function already written over the batch): each device runs its own copy on its slice, with no communication (a per-agent while loop on one
device never waits for the agents of another). The batch is padded to a multiple of the device
count and the padding is dropped from the results, so the per-agent results equal those of a
plain ``jit(vmap(fn))``. On a CPU, ``immorl_jax.use_host_devices()`` gives one device per core
(``immorl_jax.host``), which is where the speed-up comes from.
"""

from __future__ import annotations

from typing import Callable, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from immorl_jax import host

AXIS = "agents"


def resolve_devices(devices: Union[str, int] = "all"):
    """The devices to use: ``"all"`` local devices, or the first ``n``."""
    local = jax.local_devices()
    if devices == "all":
        return local
    if isinstance(devices, bool) or not isinstance(devices, (int, np.integer)) or devices < 1:
        raise ValueError(f"devices must be 'all' or a positive integer, got {devices!r}")
    if devices > len(local):
        raise ValueError(f"devices={devices} but only {len(local)} local device(s) are visible")
    return local[: int(devices)]


def batch_size(tree) -> int:
    """The common leading-axis size of every leaf of ``tree``."""
    sizes = {jnp.shape(leaf)[0] for leaf in jax.tree_util.tree_leaves(tree)}
    if len(sizes) != 1:
        raise ValueError(f"batched arguments must share one leading (agent) axis size, got {sorted(sizes)}")
    return sizes.pop()


def _pad(tree, n_pad: int):
    if n_pad == 0:
        return tree
    return jax.tree_util.tree_map(
        lambda x: jnp.concatenate([x, jnp.repeat(x[:1], n_pad, axis=0)], axis=0), tree
    )


class sharded:  # noqa: N801  (used like a function transform)
    """``jit(fn)`` of a batch-level ``fn``, its leading agent axis sharded over ``devices``.

    Args:
        fn: a function of batched positional arguments (leading axis = agents) returning
            batched outputs, that treats agents independently (each device runs it on its own
            slice, so anything it reduces over the batch, such as a loop's "any agent still
            running" condition, is reduced per device).
        devices: ``"all"`` or a device count.
        max_rows_per_device: a batch larger than this many rows per device runs as several
            calls of that size (the last one padded), one compilation for all of them. None:
            one call, whatever the size.

    The compiled program is cached per (device count, argument shapes), like ``jax.jit``.
    """

    def __init__(self, fn: Callable, devices: Union[str, int] = "all", max_rows_per_device: Optional[int] = None):
        self.fn = fn
        self.devices = tuple(resolve_devices(devices))
        self.max_rows = None if max_rows_per_device is None else max_rows_per_device * len(self.devices)
        mesh = Mesh(np.array(self.devices), (AXIS,))
        spec = PartitionSpec(AXIS)
        if len(self.devices) == 1:
            self.compiled = jax.jit(fn)
        else:
            # check_vma=False: the per-agent loops carry unsharded constants (zeros, the env's
            # start state) into values that become per-device; that is what we want.
            self.compiled = jax.jit(
                jax.shard_map(fn, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
            )

    def __call__(self, *args):
        n = batch_size(args)
        d = len(self.devices)
        if self.max_rows is not None and n > self.max_rows:
            return self._chunked(args, n)
        n_pad = (-n) % d
        with host.rng_mode():
            out = self.compiled(*_pad(args, n_pad))
        if d == 1:
            return out
        return jax.tree_util.tree_map(lambda x: _gather(x, n), out)

    def _chunked(self, args, n: int):
        c = self.max_rows
        parts = []
        for start in range(0, n, c):
            rows = min(c, n - start)
            chunk = jax.tree_util.tree_map(lambda x, a=start, b=start + rows: x[a:b], args)
            with host.rng_mode():
                out = self.compiled(*_pad(chunk, c - rows))
            parts.append(jax.tree_util.tree_map(lambda x, r=rows: _host(x)[:r], out))
        return jax.tree_util.tree_map(lambda *xs: _device(_concatenate(xs)), *parts)


def _gather(x, n: int):
    """The first ``n`` rows of a result sharded over devices, as one array on one device.

    Shards are copied through the host rather than joined by an XLA collective: on XLA:CPU
    several concurrently dispatched gathers (one per output leaf) can hold every thread of the
    pool while they wait for a device whose work has no thread left to run on; XLA aborts the
    process after 40 s (seen once with 15 RG runs). A sharded result handed to the user would
    set the same trap for their next ``jnp`` call on it.
    """
    return _device(_host(x)[:n])


class _Keys:
    """Typed PRNG keys on the host: their data and impl (a leaf to ``tree_map``, on purpose)."""

    def __init__(self, data: np.ndarray, impl):
        self.data, self.impl = data, impl

    def __getitem__(self, index):
        return _Keys(self.data[index], self.impl)


def _concatenate(parts):
    if isinstance(parts[0], _Keys):
        return _Keys(np.concatenate([p.data for p in parts]), parts[0].impl)
    return np.concatenate(parts)


def _host(x):
    """``x`` copied to the host: a numpy array (typed PRNG keys as their data and impl)."""
    if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
        return _Keys(np.asarray(jax.random.key_data(x)), jax.random.key_impl(x))
    return np.asarray(x)


def _device(x):
    """The inverse of ``_host``: one array on the default device."""
    if isinstance(x, _Keys):
        return jax.random.wrap_key_data(jnp.asarray(x.data), impl=x.impl)
    return jnp.asarray(x)


def sharded_vmap(fn: Callable, devices: Union[str, int] = "all", max_rows_per_device: Optional[int] = None) -> sharded:
    """``jit(vmap(fn))`` of a per-agent ``fn``, sharded over ``devices``."""
    return sharded(jax.vmap(fn), devices, max_rows_per_device)
