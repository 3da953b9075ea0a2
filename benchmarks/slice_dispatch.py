"""Why ``immorl_jax.parallel`` runs one executable from one thread per slice.

A batch split into d slices keeps d cores busy only if the slices' programs run at once. This
measures, for one compiled program (a while loop of elementwise work, like a per-agent
episode loop, of ``--iters`` iterations), the wall time of d calls on d equal inputs:

- ``serial_s``: one after another, each waited for;
- ``one_thread_dispatch_s``: dispatched from one thread to the default device, then waited for
  (JAX's asynchronous dispatch);
- ``devices_one_thread_s``: dispatched from one thread, one input on each of d host devices
  (a program compiled per device);
- ``threads_s``: the same executable called from d threads at once, on the default device
  (what ``parallel.sharded`` does).

``threads_speedup = serial_s / threads_s``. One JSON line; run it on a quiet machine
(``other_processes_cores``). The library's own split is checked for equal numbers in
``tests/test_determinism.py``; this script only times the dispatch.

    python benchmarks/slice_dispatch.py [--iters 400000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import immorl_jax

immorl_jax.use_host_devices()  # before any JAX work: one XLA CPU device per core

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from _common import OtherLoad, machine_info  # noqa: E402


def program(iters: int):
    def body(carry):
        i, x = carry
        return i + 1, jnp.sin(x) * 0.999 + jnp.cos(x[::-1]) * 0.001

    return jax.jit(lambda x: jax.lax.while_loop(lambda c: c[0] < iters, body, (0, x))[1])


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=400_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    devices = jax.local_devices()
    d = len(devices)
    if d < 2:
        raise SystemExit("needs 2 or more host devices (a machine with 2 or more cores)")
    f = program(args.iters)
    on_default = [jnp.linspace(0.0, 1.0, 64) + i for i in range(d)]
    on_each = [jax.device_put(x, dev) for x, dev in zip(on_default, devices)]
    for x in on_default + on_each:  # compile for every device first: only dispatch is timed
        f(x).block_until_ready()

    def serial():
        for x in on_default:
            f(x).block_until_ready()

    def one_thread(inputs):
        for y in [f(x) for x in inputs]:
            y.block_until_ready()

    pool = ThreadPoolExecutor(d)

    def threads():
        list(pool.map(lambda x: f(x).block_until_ready(), on_default))

    load = OtherLoad()
    out = {
        "slices": d,
        "iters": args.iters,
        "serial_s": median_time(serial, args.repeats),
        "one_thread_dispatch_s": median_time(lambda: one_thread(on_default), args.repeats),
        "devices_one_thread_s": median_time(lambda: one_thread(on_each), args.repeats),
        "threads_s": median_time(threads, args.repeats),
    }
    out["threads_speedup"] = out["serial_s"] / out["threads_s"]
    out["other_processes_cores"] = load.cores()
    out.update(machine_info())
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in out.items()}))


if __name__ == "__main__":
    main()
