"""The CPU lowering of JAX's threefry hash our programs compile with (``host.use_unrolled_threefry``).

It must be the same function as JAX's own, since every key, split and draw of every result goes
through it. Expected values: the known answers of Threefry-2x32's reference implementation
(Random123, Salmon et al. 2011; the three vectors JAX's own tests check), and JAX's own lowering,
run in a fresh process that never imports immorl_jax.
"""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry_2x32

from immorl_jax import host

# (key, counter) -> hash, from Random123's test_threefry.cpp (threefry2x32, 20 rounds)
KNOWN = [
    ((0x00000000, 0x00000000), (0x00000000, 0x00000000), (0x6B200159, 0x99BA4EFE)),
    ((0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF), (0x1CB996FC, 0xBB002BE7)),
    ((0x13198A2E, 0x03707344), (0x243F6A88, 0x85A308D3), (0xC4923A9C, 0x483DF7A0)),
]

# Draws of every kind our code makes (splits, fold-ins, bits, the samplers built on them),
# vmapped over keys as our programs draw them, with odd and even sizes (threefry pads odd counts).
DRAWS = """
import jax, jax.numpy as jnp
def draws(keys):
    one = lambda f: jax.jit(jax.vmap(f))(keys)
    return {
        "split": jax.random.key_data(one(lambda k: jax.random.split(k, 5))),
        "fold_in": jax.random.key_data(one(lambda k: jax.random.fold_in(k, 123457))),
        "bits": one(lambda k: jax.random.bits(k, (3, 33), jnp.uint32)),
        "bits_1": one(lambda k: jax.random.bits(k, (), jnp.uint32)),
        "uniform": one(lambda k: jax.random.uniform(k, (1001,))),
        "normal": one(lambda k: jax.random.normal(k, (17, 2))),
        "truncated_normal": one(lambda k: jax.random.truncated_normal(k, -2.0, 2.0, (40,))),
        "randint": one(lambda k: jax.random.randint(k, (64,), 0, 11)),
        "bernoulli": one(lambda k: jax.random.bernoulli(k, 0.3, (9,))),
        "choice": one(lambda k: jax.random.choice(k, 20, (6,), replace=False)),
        "permutation": one(lambda k: jax.random.permutation(k, 13)),
    }
"""

CHILD = DRAWS + """
import json, sys
import numpy as np
assert "immorl_jax" not in sys.modules
out = {}
for partitionable in (False, True):
    with jax.threefry_partitionable(partitionable):
        keys = jax.random.split(jax.random.key(2026), 7)
        out.update({f"{k}/{partitionable}": np.asarray(v).tolist() for k, v in draws(keys).items()})
print(json.dumps(out))
"""


def test_the_reference_implementations_known_answers():
    host.use_unrolled_threefry()
    for key, count, want in KNOWN:
        got = jax.jit(threefry_2x32)(np.uint32(key), np.uint32(count))
        assert [int(v) for v in got] == list(want)
        # and the function itself, eagerly
        a, b = host.threefry2x32_unrolled(*(np.uint32(v) for v in key + count))
        assert (int(a), int(b)) == want


def test_every_kind_of_draw_equals_jax_own_lowering():
    p = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    theirs = json.loads(p.stdout)
    host.use_unrolled_threefry()
    ns = {}
    exec(DRAWS, ns)
    for partitionable in (False, True):
        with jax.threefry_partitionable(partitionable):
            keys = jax.random.split(jax.random.key(2026), 7)
            ours = ns["draws"](keys)
        for name, value in ours.items():
            np.testing.assert_array_equal(np.asarray(value), np.asarray(theirs[f"{name}/{partitionable}"]),
                                          err_msg=f"{name}, partitionable={partitionable}")


@pytest.mark.parametrize("shape", [(), (4,), (5, 3)])
def test_a_compiled_draw_is_straight_line_code(shape):
    # JAX's CPU lowering is a rolled loop: a while in the program for every draw
    with host.rng_mode():
        text = jax.jit(lambda k: jax.random.bits(k, shape, jnp.uint32)).lower(jax.random.key(0)).as_text()
    assert "stablehlo.while" not in text
