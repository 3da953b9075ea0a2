"""``immorl_jax.use_host_devices()`` gives one XLA CPU device per core, unless the user decided
otherwise; ``import immorl_jax`` alone changes nothing, and a call after JAX started says so."""

import os
import subprocess
import sys

import pytest

from immorl_jax import host

from compiles import Compiled  # noqa: E402

PROBE = "import immorl_jax, jax; n = immorl_jax.use_host_devices(); print(n, jax.local_device_count())"


def _run(env_extra, code):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "IMMORL_JAX_HOST_DEVICES")}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1]


def _devices(env_extra, code=PROBE):
    """The devices JAX gives in a fresh process; ``use_host_devices`` must have said the same."""
    returned, devices = map(int, _run(env_extra, code).split())
    assert returned == devices
    return devices


def test_import_alone_leaves_xla_flags_untouched():
    code = "import os, immorl_jax; print(repr(os.environ.get('XLA_FLAGS')))"
    assert _run({}, code) == "None"
    assert _run({"XLA_FLAGS": "--xla_cpu_enable_fast_math=false"}, code) == "'--xla_cpu_enable_fast_math=false'"


def test_one_device_per_core_by_default():
    assert _devices({}) == host.default_host_devices()


def test_explicit_count_before_jax_starts():
    code = ("import immorl_jax, jax; n = immorl_jax.use_host_devices(3); "
            "assert len(jax.local_devices()) == 3; print(n, len(jax.local_devices()))")
    assert _devices({}, code) == 3


def test_opt_out_and_count_from_the_environment():
    assert _devices({"IMMORL_JAX_HOST_DEVICES": "1"}) == 1
    assert _devices({"IMMORL_JAX_HOST_DEVICES": "3"}) == 3


def test_user_flag_wins():
    assert _devices({"XLA_FLAGS": "--xla_force_host_platform_device_count=1"}) == 1
    assert _devices({"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}) == 2


def test_late_call_changes_nothing_and_warns_once():
    code = """
import warnings
import jax
jax.numpy.zeros(1).block_until_ready()  # the backend starts here, with one device
import immorl_jax
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    first = immorl_jax.use_host_devices()
    second = immorl_jax.use_host_devices(4)
runtime = [w for w in caught if issubclass(w.category, RuntimeWarning)]
assert len(runtime) == 1, [str(w.message) for w in caught]
message = str(runtime[0].message)
n = len(jax.local_devices())
assert "use_host_devices" in message and f"{n} device" in message, message
assert "xla_force_host_platform_device_count" in message, message
assert runtime[0].filename == "<string>", runtime[0].filename  # stacklevel: the caller's line
assert first == second == n, (first, second, n)
print(first, n)
"""
    assert _devices({}, code) == 1


def test_repeated_call_before_and_after_start_is_silent():
    # A notebook's first cell run again: the flag the first run set is in force, nothing to say.
    code = """
import warnings
import immorl_jax, jax
immorl_jax.use_host_devices(2)
jax.numpy.zeros(1).block_until_ready()
with warnings.catch_warnings():
    warnings.simplefilter("error")
    n = immorl_jax.use_host_devices(2)
print(n, len(jax.local_devices()))
"""
    assert _devices({}, code) == 2


@pytest.mark.parametrize("count", [0, -2, 1.5, True, "4"])
def test_bad_count_is_refused(count):
    with pytest.raises(ValueError, match="count"):
        host.use_host_devices(count)


@pytest.mark.parametrize("devices", [0, -1, "some", 99])
def test_bad_device_count_is_refused(devices):
    from immorl_jax import parallel

    with pytest.raises(ValueError, match="devices"):
        parallel.resolve_devices(devices)


@pytest.mark.parametrize("n", [1, 5, 8])
def test_sharded_vmap_equals_vmap_for_any_batch_size(n):
    # Padding to a multiple of the device count must not leak into the results.
    import jax
    import jax.numpy as jnp

    from immorl_jax import host, parallel

    def per_agent(key, x):
        return x * 2.0 + jax.random.uniform(key), jnp.sum(x)

    keys = jax.random.split(jax.random.key(0), n)
    xs = jnp.arange(n * 3, dtype=jnp.float32).reshape(n, 3)
    got = parallel.sharded_vmap(per_agent)(keys, xs)
    with host.rng_mode():  # our programs draw in this mode, whatever the global setting
        want = jax.vmap(per_agent)(keys, xs)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        assert bool(jnp.all(g == w))


def test_every_slice_runs_one_executable_compiled_once():
    # Batches of 5, 6 and 3 rows on 2 slices pad to slices of 3, 3 and 2 rows: two argument
    # signatures, two compilations. The slices run at the same time, off the main thread: a
    # host callback in the program waits at a barrier of 2 (once per slice), which only opens
    # if both slices are inside the program at once (it would time out one after the other).
    import threading

    import jax
    import jax.numpy as jnp

    from immorl_jax import parallel

    if jax.local_device_count() < 2:
        pytest.skip("needs 2 host devices (a machine with 2 cores)")
    barrier = threading.Barrier(2, timeout=30)
    threads = []

    def meet(x):
        threads.append(threading.current_thread())
        barrier.wait()
        return x

    def per_agent(x):
        y = jax.pure_callback(meet, jax.ShapeDtypeStruct((), jnp.float32), x, vmap_method="expand_dims")
        return y + 1.0

    fn = parallel.sharded_vmap(per_agent, devices=2)
    for n in (5, 6):
        assert fn(jnp.arange(n, dtype=jnp.float32)).tolist() == [i + 1.0 for i in range(n)]
    assert fn.compilations == 1
    fn(jnp.zeros(3, jnp.float32))
    assert fn.compilations == 2
    assert len(threads) == 6 and threading.main_thread() not in threads


def test_a_float64_argument_keeps_its_meaning_in_the_slices():
    # jax_enable_x64 is a thread-local setting: under it, a numpy float64 batch is float64 in
    # the program that runs each slice, as in a plain jit(vmap) under the same setting
    # (the oracle's dynamic programming runs this way).
    import jax
    import numpy as np

    from immorl_jax import parallel

    x = np.linspace(0.0, 1.0, 6) / 3.0  # an even batch: no padding, so numpy slices reach the threads
    with jax.enable_x64(True):
        got = parallel.sharded_vmap(lambda v: v * 1.1)(x)
        want = jax.jit(jax.vmap(lambda v: v * 1.1))(x)
    assert got.dtype == want.dtype == np.float64
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_cutting_padding_and_joining_a_batch_compiles_nothing_but_the_program():
    # Slicing, padding and joining device arrays would compile an XLA program per leaf shape
    # (jit(dynamic_slice), jit(concatenate), ...: with the callers' broadcasts, about 200 of
    # the 247 compilations of reproduce --quick before this was done on the host). An odd batch of leaves of three shapes, over 2 slices and in
    # chunks; shapes no other test uses, so nothing is in JAX's in-process caches already.
    import jax
    import jax.numpy as jnp
    import numpy as np

    from immorl_jax import parallel

    if jax.local_device_count() < 2:
        pytest.skip("needs 2 host devices (a machine with 2 cores)")

    def per_agent(key, x, m):
        return jnp.sum(x) + jax.random.uniform(key) + jnp.sum(m), m.T

    n = 13
    keys = jax.random.split(jax.random.key(3), n)
    xs = jnp.arange(n * 7, dtype=jnp.float32).reshape(n, 7)
    ms = jnp.arange(n * 15, dtype=jnp.int32).reshape(n, 5, 3)
    for rows in (None, 2):
        fn = parallel.sharded_vmap(per_agent, devices=2, max_rows_per_device=rows)
        with Compiled() as compiled:
            got = fn(keys, xs, ms)
        assert compiled.names == ["jit(per_agent)"]
        np.testing.assert_array_equal(np.asarray(got[1]), np.swapaxes(np.asarray(ms), 1, 2))


@pytest.mark.parametrize("devices", [1, 2])
def test_slices_padded_to_a_row_multiple_share_one_program(devices):
    # row_multiple=4: batches of 1 to 4 rows a slice run one program (4 rows a slice), 5 a
    # slice a second (8); each result is plain vmap's, by hand (2 x + 1), the padding dropped.
    import jax
    import jax.numpy as jnp
    import numpy as np

    from immorl_jax import parallel

    if jax.local_device_count() < devices:
        pytest.skip("needs 2 host devices (a machine with 2 cores)")
    fn = parallel.sharded_vmap(lambda x: 2.0 * x + 1.0, devices=devices, row_multiple=4)
    for n in [1, 3, 4 * devices]:
        xs = np.arange(n, dtype=np.float32)
        got = fn(xs)
        assert got.shape == (n,)
        np.testing.assert_array_equal(np.asarray(got), 2.0 * xs + 1.0)
    assert fn.compilations == 1
    np.testing.assert_array_equal(np.asarray(fn(np.arange(4 * devices + 1, dtype=np.float32))),
                                  2.0 * np.arange(4 * devices + 1, dtype=np.float32) + 1.0)
    assert fn.compilations == 2
    with pytest.raises(ValueError, match="row_multiple"):
        parallel.sharded_vmap(lambda x: x, row_multiple=0)


@pytest.mark.parametrize("devices, rows, multiple", [(1, None, None), (2, None, None), (2, 2, None), (1, None, 4),
                                                     (2, None, 4)])
def test_a_prepared_program_is_compiled_once_in_another_thread_and_serves_the_call(devices, rows, multiple):
    # ``prepare`` lowers here and returns the compile step (experiments.jobs.run runs it in a
    # thread of its own while another program runs); a second ``prepare`` of the same shapes,
    # before or after that step, has nothing to do, and the call then compiles nothing.
    import threading

    import jax
    import jax.numpy as jnp
    import numpy as np

    from immorl_jax import parallel

    if jax.local_device_count() < devices:
        pytest.skip("needs 2 host devices (a machine with 2 cores)")
    fn = parallel.sharded_vmap(lambda x: x * 3.0 + 1.0, devices=devices, max_rows_per_device=rows,
                               row_multiple=multiple)
    xs = jnp.arange(7, dtype=jnp.float32)
    step = fn.prepare(xs)
    assert step is not None and fn.prepare(xs) is None and fn.compilations == 0
    worker = threading.Thread(target=step)
    worker.start()
    worker.join()
    assert fn.compilations == 1 and fn.prepare(xs) is None
    got = fn(xs)
    assert fn.compilations == 1
    np.testing.assert_array_equal(np.asarray(got), np.arange(7, dtype=np.float32) * 3.0 + 1.0)
