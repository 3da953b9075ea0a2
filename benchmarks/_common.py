"""What the benchmark scripts share: compile timing, other processes' load, the machine's description.

A script imports it as ``import _common`` or ``from _common import ...``: run as
``python benchmarks/x.py``, a script's own folder is on ``sys.path``; the tests get the folder
from ``pythonpath`` in pyproject.toml's pytest table. Nothing here imports JAX (or
``immorl_jax``, or numba) at module level, so a script may import this first, parse its
arguments (``--help`` stays quick) and still call ``immorl_jax.use_host_devices()`` before
JAX's backend starts.
"""

from __future__ import annotations

import os
import platform
import re
import time
from importlib import metadata
from typing import Dict, List, Optional, Tuple

# Every timing assumes the machine is ours (the programs use every core): more cores than this
# kept busy by other processes meanwhile, on average, flags the timing.
SHARED_CORES = 0.2


# Optimized-HLO instructions that XLA:CPU's thunk runtime does not run as kernels of their own.
NOT_KERNELS = {"parameter", "get-tuple-element", "tuple", "bitcast", "constant", "while", "conditional", "call",
               "after-all"}


def hlo_kernels(text: str) -> List[Tuple[str, str]]:
    """``(name, opcode)`` of the instructions of an optimized HLO module (``Compiled.as_text()``,
    or a dump's ``after_optimizations.txt``) that XLA:CPU's thunk runtime compiles and runs as
    kernels of their own: fusions and unfused ops, outside fused computations (loops, branches
    and tuple plumbing are not kernels). What a program's compile time follows."""
    out, computation = [], None
    for line in text.splitlines():
        if re.match(r"^(%|ENTRY)\S*.*\{$", line):
            computation = line.split()[0]
        m = re.match(r"^\s*(?:ROOT\s+)?%([\w.\-]+) = \S+ ([\w\-]+)\(", line)
        if m and computation and not computation.startswith(("%fused_", "%wrapped_")) and m.group(2) not in NOT_KERNELS:
            out.append((m.group(1), m.group(2)))
    return out


class CompileTimer:
    """Wall time inside JAX's trace / lower / compile events (the union of their spans)."""

    EVENTS = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    )

    def __init__(self):
        self.spans = []

    def _listen(self, event, start, end, **kwargs):
        if event in self.EVENTS:
            self.spans.append((start, end))

    def __enter__(self):
        from jax import monitoring

        monitoring.register_event_time_span_listener(self._listen)
        return self

    def __exit__(self, *exc):
        from jax import monitoring

        monitoring.unregister_event_time_span_listener(self._listen)

    @property
    def seconds(self) -> float:
        # Spans nest (a jitted helper traced inside a bigger trace), so merge them.
        total, cur_start, cur_end = 0.0, None, None
        for start, end in sorted(self.spans):
            if cur_end is None or start > cur_end:
                if cur_end is not None:
                    total += cur_end - cur_start
                cur_start, cur_end = start, end
            else:
                cur_end = max(cur_end, end)
        if cur_end is not None:
            total += cur_end - cur_start
        return total


def timed(fn) -> float:
    """Seconds for ``fn()``, up to when every array it returns is ready (JAX dispatches async)."""
    import jax

    start = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - start


def _busy_s() -> Optional[float]:
    """CPU seconds the whole machine has been busy (Linux /proc/stat; else None)."""
    try:
        with open("/proc/stat") as f:
            ticks = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)  # idle + iowait
    return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _own_s() -> float:
    """CPU seconds this process has used."""
    t = os.times()
    return t.user + t.system


class OtherLoad:
    """Cores that OTHER processes kept busy, on average, since ``start()`` (Linux; else None).

    The timings assume the machine is ours: a run that uses every core is slowed most by a
    process beside it. Busy CPU time from /proc/stat minus this process's own.
    """

    def __init__(self):
        self.start()

    def start(self):
        self.t0, self.busy0, self.own0 = time.perf_counter(), _busy_s(), _own_s()

    def cores(self) -> Optional[float]:
        busy = _busy_s()
        if busy is None or self.busy0 is None:
            return None
        other = (busy - self.busy0) - (_own_s() - self.own0)
        return max(0.0, other / max(time.perf_counter() - self.t0, 1e-9))


def is_shared(cores: Optional[float]) -> bool:
    """Whether other processes kept more than ``SHARED_CORES`` cores busy (``OtherLoad.cores()``)."""
    return cores is not None and cores > SHARED_CORES


def warn_if_shared(cores: Optional[float]) -> None:
    """Prints a table's warning line under a row whose timing other processes shared."""
    if is_shared(cores):
        print(f"#   warning: other processes kept {cores:.2f} cores busy", flush=True)


def machine_info() -> Dict[str, object]:
    """The CPU, cores, JAX devices, numba threads and the versions a timing depends on."""
    import jax
    import numpy as np

    import immorl_jax

    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass

    def version(dist):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    try:
        import numba

        numba_threads = numba.get_num_threads()
    except ImportError:  # numba not installed
        numba_threads = None

    return {
        "cpu": cpu,
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "devices": len(jax.local_devices()),
        "device_kind": jax.local_devices()[0].device_kind,
        "numba_threads": numba_threads,
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": version("jaxlib"),
        "numpy": np.__version__,
        "numba": version("numba"),
        "mo_gymnasium": version("mo-gymnasium"),
        "gymnasium": version("gymnasium"),
        "immorl_jax": immorl_jax.__version__,
    }


def machine_line(info: Dict[str, object]) -> str:
    """A table's first line: ``# CPU, N cores, D XLA devices, jax V``."""
    return f"# {info['cpu']}, {info['cores']} cores, {info['devices']} XLA devices, jax {info['jax']}"


def add_grid_options(parser, methods) -> None:
    """``--envs``, ``--methods`` and ``--seeds``: the paper's grid, which the Experiment 1 and 2
    timings share."""
    parser.add_argument("--envs", default="sar,dst,rg")
    parser.add_argument("--methods", default=",".join(methods))
    parser.add_argument("--seeds", type=int, default=15)


def check_grid(parser, args, methods) -> None:
    """An unknown ``--envs`` name or a ``--methods`` name not in ``methods`` fails before any work."""
    from immorl_jax import envs

    for name in args.envs.split(","):
        envs.make(name)
    for m in args.methods.split(","):
        if m not in methods:
            parser.error(f"--methods: {m!r} is not one of {', '.join(methods)}")


def check_loop_seeds(parser, args) -> None:
    """``--loop-seeds`` defaults to ``--seeds`` and must lie between 1 and it."""
    args.loop_seeds = args.loop_seeds or args.seeds
    if not 1 <= args.loop_seeds <= args.seeds:
        parser.error("--loop-seeds must lie between 1 and --seeds")
