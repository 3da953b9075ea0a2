"""Running a per-agent function over a batch of agents, split over the local devices.

``sharded_vmap(fn)`` turns ``fn(*args)`` written for one agent into a jitted function over a
leading batch axis, split across devices (``sharded(fn)`` does the same for a function already
written over the batch): the batch is cut into one equal slice per device, and each device runs
the same one-device program on its slice, with no communication (a per-agent while loop on one
device never waits for the agents of another). The batch is padded to a multiple of the device
count and the padding is dropped from the results, so the per-agent results equal those of a
plain ``jit(vmap(fn))``. On a CPU, ``immorl_jax.use_host_devices()`` gives one device per core
(``immorl_jax.host``), which is where the speed-up comes from.

Why one-device programs and not ``jax.shard_map``: a program partitioned over several devices
goes through XLA's SPMD pipeline, which merges equal subexpressions before the algebraic
simplifier runs, so the simplifier rewrites some divisions differently (Eq. 4's beta came out
``(sum / n) / max(std, floor)`` on 2 devices and ``sum / (n * max(std, floor))`` on one; the
reward predictor's outputs differed too). A seed's numbers then depended on the device count by
float32 rounding (issue 20). Running the one-device executable on every slice makes them
identical by construction; the price is one XLA compilation per device (they run concurrently,
one thread per device: measured +21 % cold time against ``shard_map`` on 2 devices, DST IM-MORL,
``benchmarks/README.md``), while tracing is shared.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np

from immorl_jax import host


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
    """``jit(fn)`` of a batch-level ``fn``, its leading agent axis split over ``devices``.

    Args:
        fn: a function of batched positional arguments (leading axis = agents) returning
            batched outputs, that treats agents independently (each device runs it on its own
            slice, so anything it reduces over the batch, such as a loop's "any agent still
            running" condition, is reduced per device).
        devices: ``"all"`` or a device count.
        max_rows_per_device: a batch larger than this many rows per device runs as several
            calls of that size (the last one padded), one compilation for all of them. None:
            one call, whatever the size.

    The compiled program is cached per (device, argument shapes), like ``jax.jit``: one trace,
    and one compilation per device, of the same one-device program.
    """

    def __init__(self, fn: Callable, devices: Union[str, int] = "all", max_rows_per_device: Optional[int] = None):
        self.fn = fn
        self.devices = tuple(resolve_devices(devices))
        self.max_rows = None if max_rows_per_device is None else max_rows_per_device * len(self.devices)
        self.compiled = jax.jit(fn)
        self._traced = set()  # the argument signatures already traced

    def __call__(self, *args):
        n = batch_size(args)
        d = len(self.devices)
        if self.max_rows is not None and n > self.max_rows:
            return self._chunked(args, n)
        if d == 1:
            with host.rng_mode():
                return self.compiled(*args)
        return jax.tree_util.tree_map(lambda x: _device(x[:n]), self._split(_pad(args, (-n) % d)))

    def _split(self, args):
        """The padded batch ``args`` run as one equal slice per device; host arrays back."""
        rows = batch_size(args) // len(self.devices)
        slices = [jax.tree_util.tree_map(lambda x, a=i * rows: jax.device_put(x[a:a + rows], dev), args)
                  for i, dev in enumerate(self.devices)]
        leaves, tree = jax.tree_util.tree_flatten(slices[0])
        signature = (tree, tuple((leaf.shape, str(leaf.dtype)) for leaf in leaves))
        if signature not in self._traced:
            # Trace once, here: the threads below then share the trace and only lower and
            # compile, one program per device.
            with host.rng_mode():
                self.compiled.trace(*slices[0])
            self._traced.add(signature)

        def run(one):
            with host.rng_mode():  # a thread-local setting: entered in each thread
                return jax.tree_util.tree_map(_host, self.compiled(*one))

        # One thread per device, so that the devices' first calls compile concurrently (XLA
        # releases the GIL); later calls only dispatch.
        with ThreadPoolExecutor(len(self.devices)) as pool:
            outs = list(pool.map(run, slices))
        return jax.tree_util.tree_map(lambda *xs: _concatenate(xs), *outs)

    def _chunked(self, args, n: int):
        c = self.max_rows
        parts = []
        for start in range(0, n, c):
            rows = min(c, n - start)
            chunk = jax.tree_util.tree_map(lambda x, a=start, b=start + rows: x[a:b], args)
            parts.append(jax.tree_util.tree_map(lambda x, r=rows: x[:r], self._split(_pad(chunk, c - rows))))
        return jax.tree_util.tree_map(lambda *xs: _device(_concatenate(xs)), *parts)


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
