"""``import immorl_jax`` gives one XLA CPU device per core, unless the user decided otherwise."""

import os
import subprocess
import sys

import pytest

from immorl_jax import _platform

PROBE = "import immorl_jax, jax; print(jax.local_device_count())"


def _devices(env_extra, code=PROBE):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "IMMORL_JAX_HOST_DEVICES")}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return int(out.stdout.strip().splitlines()[-1])


def test_one_device_per_core_by_default():
    assert _devices({}) == _platform.default_host_devices()


def test_opt_out_and_explicit_count():
    assert _devices({"IMMORL_JAX_HOST_DEVICES": "1"}) == 1
    assert _devices({"IMMORL_JAX_HOST_DEVICES": "3"}) == 3


def test_user_flag_wins():
    assert _devices({"XLA_FLAGS": "--xla_force_host_platform_device_count=1"}) == 1


def test_no_change_once_jax_has_started():
    code = "import jax; jax.numpy.zeros(1); import immorl_jax; print(jax.local_device_count())"
    assert _devices({}, code) == 1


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

    from immorl_jax import _platform, parallel

    def per_agent(key, x):
        return x * 2.0 + jax.random.uniform(key), jnp.sum(x)

    keys = jax.random.split(jax.random.key(0), n)
    xs = jnp.arange(n * 3, dtype=jnp.float32).reshape(n, 3)
    got = parallel.sharded_vmap(per_agent)(keys, xs)
    with _platform.rng_mode():  # our programs draw in this mode, whatever the global setting
        want = jax.vmap(per_agent)(keys, xs)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        assert bool(jnp.all(g == w))
