"""Running a per-agent function over a batch of agents, split over the local cores.

``sharded_vmap(fn)`` turns ``fn(*args)`` written for one agent into a jitted function over a
leading batch axis, split into slices that run at once (``sharded(fn)`` does the same for a
function already written over the batch): the batch is cut into one equal slice per device,
and every slice runs the same compiled one-device program, each called from a thread of its
own, with no communication (a per-agent while loop in one slice never waits for the agents of
another). XLA:CPU runs much of a call on the thread that makes it, so d slices keep d cores busy.
The batch is padded to a multiple of the slice count and the padding is dropped from the
results, so the per-agent results equal those of a plain ``jit(vmap(fn))``. Cutting, padding
and joining happen on the host (``to_host``, ``concatenate_host``, ``to_device``): done on device
arrays, every leaf shape would compile an XLA program of its own. On a CPU,
``immorl_jax.use_host_devices()`` gives one device per core (``immorl_jax.host``), so
``devices="all"`` is one slice per core.

Why not ``jax.shard_map`` over the host devices: a program partitioned over several devices
goes through XLA's SPMD pipeline, which merges equal subexpressions before the algebraic
simplifier runs, so the simplifier can rewrite some divisions differently (Eq. 4's beta as
``(sum / n) / max(std, floor)`` on several devices and ``sum / (n * max(std, floor))`` on one;
the reward predictor's outputs too), and a seed's numbers would depend on the device count by
float32 rounding. One one-device executable for every slice makes them identical by
construction, and it is compiled once, where one program per device (the other way to run
one-device programs on several devices) compiles once per device (``benchmarks/README.md``).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np

from immorl_jax import disk_cache, host, program_cache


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
    """The common leading-axis size of every leaf of ``tree`` (device arrays, or host arrays
    from ``to_host``)."""
    sizes = {len(leaf) if isinstance(leaf, _Keys) else np.shape(leaf)[0] for leaf in jax.tree_util.tree_leaves(tree)}
    if len(sizes) != 1:
        raise ValueError(f"batched arguments must share one leading (agent) axis size, got {sorted(sizes)}")
    return sizes.pop()


def _pad(tree, n_pad: int):
    """``tree`` (host arrays) with its first row repeated ``n_pad`` more times at the end."""
    if n_pad == 0:
        return tree
    return jax.tree_util.tree_map(lambda x: _concatenate([x, x[np.zeros(n_pad, np.intp)]]), tree)


class sharded:  # noqa: N801  (used like a function transform)
    """``jit(fn)`` of a batch-level ``fn``, its leading agent axis split over ``devices``.

    Args:
        fn: a function of batched positional arguments (leading axis = agents) returning
            batched outputs, that treats agents independently (each slice runs on its own, so
            anything it reduces over the batch, such as a loop's "any agent still running"
            condition, is reduced per slice).
        devices: ``"all"`` or a device count: the number of slices run at once.
        max_rows_per_device: a batch larger than this many rows per slice runs as several
            calls of that size (the last one padded), one compilation for all of them. None:
            one call, whatever the size.
        row_multiple: a slice is padded up to a multiple of this many rows, so batches of
            nearby sizes (3 seeds or 5, one condition or two) run one compiled program. None:
            slices as small as the batch allows.
        cache_key: what ``fn`` is, as a string that names it and every static value it closes
            over (``experiments.program`` gives the env and the run's static config): with it,
            each traced program is kept in ``immorl_jax.program_cache`` when the on-disk
            cache is on, and a later process reads it instead of tracing it, and compiles it
            through JAX's persistent cache. None: not kept there (JAX's own compile cache
            still applies).

    The batched arguments may be device arrays or host arrays (``to_host``, ``broadcast_host``,
    ``concatenate_host``): a batch built on the host goes to the devices once, slice by slice.
    One program is compiled per argument signature (shapes and dtypes of one slice), and all
    slices run it: ``compilations`` counts them (``loaded``: those of them read from the
    program cache, not traced).
    """

    def __init__(self, fn: Callable, devices: Union[str, int] = "all", max_rows_per_device: Optional[int] = None,
                 row_multiple: Optional[int] = None, cache_key: Optional[str] = None):
        self.fn = fn
        self.cache_key = cache_key
        self.devices = tuple(resolve_devices(devices))
        self.max_rows = None if max_rows_per_device is None else max_rows_per_device * len(self.devices)
        if row_multiple is not None and (isinstance(row_multiple, bool) or not isinstance(row_multiple, int)
                                         or row_multiple < 1):
            raise ValueError(f"row_multiple must be None or a positive integer, got {row_multiple!r}")
        self.row_multiple = row_multiple
        self.compiled = jax.jit(fn)
        self._executables = {}  # argument signature -> jax.stages.Compiled
        self._lock = threading.Lock()  # ``prepare``'s compile may finish in another thread
        self._preparing = set()  # signatures ``prepare`` has lowered and not yet compiled
        self.loaded = 0  # programs read from the program cache instead of traced

    @property
    def compilations(self) -> int:
        """How many programs this function has compiled (one per argument signature)."""
        return len(self._executables)

    def executable(self, *args) -> "jax.stages.Compiled":
        """The compiled program for arguments shaped like ``args``: on first use traced (or read
        from the program cache) and compiled (through JAX's persistent compile cache where one
        is set), then reused."""
        signature = _signature(args)
        with self._lock:
            exe = self._executables.get(signature)
        if exe is None:
            exe = self._compile(*self._lower(signature, args))
            with self._lock:
                exe = self._executables.setdefault(signature, exe)
        return exe

    def _lower(self, signature, args):
        """``(lowered, entry)``: the program for ``args``, lowered in this thread and config.
        With the program cache in use (``cache_key``, and ``disk_cache`` on), it is read from
        there (``entry``: counted in ``loaded``) or traced, exported and stored, then lowered
        as a call of the exported program; else ``entry`` is None and it is ``jit``'s own."""
        with host.rng_mode():
            full_key = None
            if self.cache_key is not None and disk_cache.root() is not None:
                full_key = program_cache.key(self.cache_key, signature)
            entry = None if full_key is None else program_cache.read(full_key)
            if entry is not None:
                with self._lock:
                    self.loaded += 1
            elif full_key is not None:
                entry = program_cache.export(self.fn, args)
                if entry is not None:
                    program_cache.write(full_key, entry)
            if entry is None:
                return self.compiled.lower(*args), None
            return program_cache.lower(entry, args), entry

    @staticmethod
    def _compile(lowered, entry):
        exe = lowered.compile()
        return exe if entry is None else program_cache.Program(exe, entry)

    def prepare(self, *args) -> Optional[Callable[[], None]]:
        """Traces and lowers (or reads from the program cache), in the caller's thread and
        config, the program ``self(*args)`` would run, and returns ``compile()``: the XLA
        compilation, which may then run in any thread (``experiments.jobs.run`` compiles the
        next programs that way while one runs: XLA:CPU compiles much of a program on one
        thread). None when that program is compiled, or being compiled, already. Runs nothing."""
        n = batch_size(args)
        rows = self._slice_rows(n)
        if len(self.devices) == 1 and rows == n:
            example = to_device(args)
        else:  # one slice, shaped as __call__ cuts them: a chunk's share, or the padded batch's
            example = jax.tree_util.tree_map(lambda x: _device(x[:rows]), _pad(to_host(args), max(0, rows - n)))
        signature = _signature(example)
        with self._lock:
            if signature in self._executables or signature in self._preparing:
                return None
            self._preparing.add(signature)
        try:
            lowered, entry = self._lower(signature, example)
        except BaseException:
            with self._lock:
                self._preparing.discard(signature)
            raise

        def compile_() -> None:
            try:
                exe = self._compile(lowered, entry)
                with self._lock:
                    self._executables.setdefault(signature, exe)
            finally:
                with self._lock:
                    self._preparing.discard(signature)

        return compile_

    def _slice_rows(self, n: int) -> int:
        """The rows of one slice of a call with ``n`` rows: a chunk's share when the batch runs
        in chunks, else the batch's share rounded up to ``row_multiple``."""
        d = len(self.devices)
        if self.max_rows is not None and n > self.max_rows:
            return self.max_rows // d
        rows = -(-n // d)
        return rows if self.row_multiple is None else -(-rows // self.row_multiple) * self.row_multiple

    def __call__(self, *args):
        n = batch_size(args)
        d = len(self.devices)
        if self.max_rows is not None and n > self.max_rows:
            return self._chunked(args, n)
        rows = self._slice_rows(n)
        if d == 1 and rows == n:
            args = to_device(args)  # a no-op for device arrays
            return self.executable(*args)(*args)
        # The batch is cut and padded on the host: slicing device arrays here would compile an
        # XLA program per leaf shape (with the callers' broadcasts, most of a run's compilations
        # would be such; benchmarks/README.md).
        host_args = to_host(args)  # a no-op for host arrays
        return jax.tree_util.tree_map(lambda x: _device(x[:n]), self._split(_pad(host_args, rows * d - n)))

    def _split(self, args):
        """The padded batch ``args`` (host arrays) run as ``len(devices)`` equal slices at
        once; host arrays back. One executable, on the default device, runs every slice, each
        dispatched from a thread of its own: XLA:CPU runs much of a call on the calling thread,
        so concurrent calls run in parallel, one core each, where asynchronous dispatch from
        one thread overlaps them only partly (``benchmarks/slice_dispatch.py``)."""
        d = len(self.devices)
        rows = batch_size(args) // d
        # Device arrays made here, under the caller's config (jax_enable_x64 is thread-local:
        # a numpy float64 argument must mean in the threads what it meant to the lowering).
        slices = [jax.tree_util.tree_map(lambda x, a=i * rows: _device(x[a:a + rows]), args) for i in range(d)]
        exe = self.executable(*slices[0])

        def run(one):
            return jax.tree_util.tree_map(_host, exe(*one))

        with ThreadPoolExecutor(d) as pool:
            outs = list(pool.map(run, slices))
        return jax.tree_util.tree_map(lambda *xs: _concatenate(xs), *outs)

    def _chunked(self, args, n: int):
        c = self.max_rows
        args = to_host(args)
        parts = []
        for start in range(0, n, c):
            rows = min(c, n - start)
            chunk = jax.tree_util.tree_map(lambda x, a=start, b=start + rows: x[a:b], args)
            parts.append(jax.tree_util.tree_map(lambda x, r=rows: x[:r], self._split(_pad(chunk, c - rows))))
        return jax.tree_util.tree_map(lambda *xs: _device(_concatenate(xs)), *parts)


def _signature(args):
    """What one compiled program serves: the arguments' tree, shapes and dtypes."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    return tree, tuple(jax.typeof(leaf) for leaf in leaves)


class _Keys:
    """Typed PRNG keys on the host: their data and impl (a leaf to ``tree_map``, on purpose)."""

    def __init__(self, data: np.ndarray, impl):
        self.data, self.impl = data, impl

    def __getitem__(self, index):
        return _Keys(self.data[index], self.impl)

    def __len__(self):
        return len(self.data)


def _concatenate(parts):
    if isinstance(parts[0], _Keys):
        return _Keys(np.concatenate([p.data for p in parts]), parts[0].impl)
    return np.concatenate(parts)


def _host(x):
    """``x`` copied to the host: a numpy array (typed PRNG keys as their data and impl)."""
    if isinstance(x, _Keys):
        return x
    if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
        return _Keys(np.asarray(jax.random.key_data(x)), jax.random.key_impl(x))
    return np.asarray(x)


def to_host(tree):
    """Every leaf of ``tree`` copied to the host (numpy; typed PRNG keys as their data and
    impl), for cutting, padding and joining batches without compiling anything."""
    return jax.tree_util.tree_map(_host, tree)


def to_device(tree):
    """The inverse of ``to_host``: every leaf one array on the default device."""
    return jax.tree_util.tree_map(_device, tree)


def broadcast_host(tree, n: int):
    """Every leaf of ``tree`` repeated along a new leading axis of ``n`` rows, on the host (a
    read-only numpy view: nothing is copied or compiled)."""
    return jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)), tree)


def concatenate_host(trees):
    """Host trees (``to_host``) joined along their leading axis, leaf by leaf."""
    return jax.tree_util.tree_map(lambda *xs: _concatenate(xs), *trees)


def _device(x):
    """The inverse of ``_host``: one array on the default device. ``device_put``, not
    ``jnp.asarray``: in jax 0.10 the latter compiles a copy program per shape and dtype."""
    if isinstance(x, _Keys):
        return jax.random.wrap_key_data(jax.device_put(x.data), impl=x.impl)
    return jax.device_put(x)


def sharded_vmap(fn: Callable, devices: Union[str, int] = "all", max_rows_per_device: Optional[int] = None,
                 row_multiple: Optional[int] = None, cache_key: Optional[str] = None) -> sharded:
    """``jit(vmap(fn))`` of a per-agent ``fn``, sharded over ``devices`` (``cache_key``: see
    ``sharded``)."""
    return sharded(jax.vmap(fn), devices, max_rows_per_device, row_multiple,
                   None if cache_key is None else f"vmap|{cache_key}")
