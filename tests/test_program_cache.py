"""The program cache (``immorl_jax.program_cache`` over ``immorl_jax.disk_cache``): a rerun reads
a traced program instead of tracing it, and never runs a program other than the one a fresh
trace would give.

The expected values are the same function's outputs through plain ``jax.jit(jax.vmap(fn))``
(no cache involved; ``reference``), or, for a run of a method, the same run with the cache off.
"""

import os
import pickle
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from immorl_jax import disk_cache, host, parallel, program_cache


@struct.dataclass
class Pair:
    a: jax.Array
    key: jax.Array  # a typed PRNG key, in and out
    label: str = struct.field(pytree_node=False, default="pair")


TRACES = []


def one(pair, x):
    TRACES.append(1)  # runs once per trace
    k1, k2 = jax.random.split(pair.key)
    return Pair(a=pair.a * x + jax.random.uniform(k2, pair.a.shape), key=k1), jnp.sum(x)


def inputs(n=4, m=3):
    keys = jax.random.split(jax.random.key(7), n)
    return Pair(a=jnp.arange(n * m, dtype=jnp.float32).reshape(n, m), key=keys), jnp.linspace(0.5, 2.0, n)


def reference(*args):
    """``one`` through plain ``jit(vmap)``, under the PRNG mode our programs run in (``host``)."""
    with host.rng_mode():
        return jax.jit(jax.vmap(one))(*args)


def leaves(tree):
    return [np.asarray(jax.random.key_data(x)) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else np.asarray(x)
            for x in jax.tree_util.tree_leaves(tree)]


def same(a, b) -> bool:
    la, lb = leaves(a), leaves(b)
    return (jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
            and all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(la, lb)))


def fresh(cache_key="tests.program_cache.one"):
    return parallel.sharded_vmap(one, 1, cache_key=cache_key)


def test_a_rerun_reads_the_program_and_gives_the_same_numbers(disk_cache_dir):
    expected = reference(*inputs())  # no cache anywhere on this path
    TRACES.clear()
    first = fresh()
    out1 = first(*inputs())
    assert len(TRACES) == 1 and first.loaded == 0 and first.compilations == 1
    assert len(os.listdir(os.path.join(disk_cache_dir, "programs"))) == 1
    second = fresh()  # as a new process would: nothing in memory
    out2 = second(*inputs())
    assert len(TRACES) == 1, "the rerun traced the function again"
    assert second.loaded == 1 and second.compilations == 1
    assert same(out1, expected) and same(out2, expected)
    assert out2[0].label == "pair" and jnp.issubdtype(out2[0].key.dtype, jax.dtypes.prng_key)


def test_prepare_reads_the_program_too(disk_cache_dir):
    fresh()(*inputs())
    TRACES.clear()
    fn = fresh()
    step = fn.prepare(*inputs())
    assert step is not None and not TRACES and fn.loaded == 1
    step()
    out = fn(*inputs())
    assert not TRACES and same(out, reference(*inputs()))


def test_retracing_reads_no_program_and_compiles_nothing_again(disk_cache_dir):
    # a stored program is traced again inside the block (a count of traces sees it), and XLA
    # compiles nothing: every compile request JAX makes there is a hit of its persistent cache
    # (JAX's monitoring events), or none is made (its in-memory cache). The plain path the old
    # test helper took (the cache off: jit's own lowering, another module) makes a request that
    # misses: checked below, so the check can fail.
    events = []

    def listen(event, **_):
        if event in ("/jax/compilation_cache/compile_requests_use_cache", "/jax/compilation_cache/cache_hits"):
            events.append(event.rsplit("/", 1)[-1])

    fresh()(*inputs())
    TRACES.clear()
    jax.monitoring.register_event_listener(listen)
    try:
        with program_cache.retracing():
            fn = fresh()
            out = fn(*inputs())
        retraced = list(events)
        events.clear()
        disk_cache.disable()
        plain = fresh(cache_key="tests.program_cache.one.plain")
        plain(*inputs())
    finally:
        jax.monitoring.unregister_event_listener(listen)
        disk_cache.enable(disk_cache_dir)
    assert len(TRACES) == 2 and fn.loaded == 0, "a program was read inside retracing()"
    assert retraced.count("compile_requests_use_cache") == retraced.count("cache_hits"), retraced
    assert events.count("compile_requests_use_cache") > events.count("cache_hits"), events
    assert same(out, reference(*inputs()))
    TRACES.clear()
    again = fresh()
    again(*inputs())
    assert not TRACES and again.loaded == 1  # read again after the block


@pytest.mark.parametrize("change", ["shape", "name", "code", "x64"])
def test_anything_that_shapes_the_program_is_part_of_its_key(disk_cache_dir, change, monkeypatch):
    fresh()(*inputs())
    TRACES.clear()
    args, key_name = inputs(), "tests.program_cache.one"
    if change == "shape":
        args = inputs(m=5)
    elif change == "name":
        key_name = "tests.program_cache.another"
    elif change == "code":
        monkeypatch.setattr(disk_cache, "code_version", lambda: "other code")
    fn = fresh(key_name)
    if change == "x64":
        with jax.enable_x64(True):
            out = fn(*args)
    else:
        out = fn(*args)
    assert len(TRACES) == 1 and fn.loaded == 0, f"a changed {change} read the stored program"
    assert len(os.listdir(os.path.join(disk_cache_dir, "programs"))) == 2
    if change != "x64":
        assert same(out, reference(*args))


def _only_entry(disk_cache_dir) -> str:
    (name,) = os.listdir(os.path.join(disk_cache_dir, "programs"))
    return os.path.join(disk_cache_dir, "programs", name)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "bad payload"])
def test_a_corrupt_entry_is_dropped_with_a_warning_and_traced_again(disk_cache_dir, damage):
    fresh()(*inputs())
    path = _only_entry(disk_cache_dir)
    blob = open(path, "rb").read()
    if damage == "garbage":
        blob = b"not an entry at all"
    elif damage == "truncated":
        blob = blob[: len(blob) // 2]
    else:  # a well-formed entry, checksum and all, whose payload is not a program
        disk_cache.write("programs", _key_of(path), pickle.dumps(("not", "a", "program")))
        blob = open(path, "rb").read()
    with open(path, "wb") as f:
        f.write(blob)
    TRACES.clear()
    fn = fresh()
    with pytest.warns(RuntimeWarning, match="immorl_jax cache: dropped"):
        out = fn(*inputs())
    assert len(TRACES) == 1 and fn.loaded == 0
    assert same(out, reference(*inputs()))
    TRACES.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # rewritten: read back without a warning
        assert same(fresh()(*inputs()), out) and not TRACES


def _key_of(path: str) -> str:
    blob = open(path, "rb").read()
    head = len(b"immorl-jax-cache/1\n")
    n = int.from_bytes(blob[head:head + 8], "little")
    return blob[head + 8:head + 8 + n].decode()


def test_an_entry_written_for_another_key_is_never_served(disk_cache_dir):
    """Two keys whose files collide (forced here by copying one entry over the other's name)."""
    fresh()(*inputs())
    small = _only_entry(disk_cache_dir)
    fresh()(*inputs(m=5))
    other = [p for p in os.listdir(os.path.join(disk_cache_dir, "programs")) if not small.endswith(p)][0]
    other = os.path.join(disk_cache_dir, "programs", other)
    with open(small, "rb") as f:
        blob = f.read()
    with open(other, "wb") as f:  # the m=5 key's file now holds the m=3 program
        f.write(blob)
    TRACES.clear()
    fn = fresh()
    with pytest.warns(RuntimeWarning, match="another key"):
        out = fn(*inputs(m=5))
    assert len(TRACES) == 1 and same(out, reference(*inputs(m=5)))


def test_nothing_is_kept_when_the_cache_is_off_or_the_code_is_not_ours(disk_cache_dir):
    disk_cache.disable()
    TRACES.clear()
    fresh()(*inputs())
    fresh()(*inputs())
    assert len(TRACES) == 2 and not os.path.exists(os.path.join(disk_cache_dir, "programs"))

    class Outside:  # an env or method of another package: its code is not in the key
        pass

    Outside.__module__ = "someone_elses_package.envs"
    assert program_cache.cacheable(object.__new__(type("Ours", (), {"__module__": "immorl_jax.envs.dst"})))
    assert not program_cache.cacheable(Outside())


def test_a_run_of_a_method_gives_the_same_numbers_with_the_cache_on_and_off(disk_cache_dir):
    """A real program (DST, null, quick preset, 2 seeds): read back from the cache, traced with
    it off; every record equal bit for bit."""
    from immorl_jax.experiments import jobs, program
    from immorl_jax.experiments.config import preset

    job = jobs.Job("dst", preset("quick", method="null", test_preferences=3, test_episodes_per_preference=20),
                   seeds=2)

    def once():
        program.clear_cache()  # nothing in memory: as a new process
        return jobs.run([job], devices=1)[0]

    stored = once()
    read = once()
    import immorl_jax

    env, _ = immorl_jax.make("dst", layout=job.config.layout)
    assert program.program(env, job.config, devices=1).loaded == 1, "the second run traced its program"
    disk_cache.disable()
    plain = once()
    for key in ("metrics", "records", "adapted", "per_preference_median"):
        assert stored[key] == plain[key] and read[key] == plain[key], key
