"""The adapters' randomness: a counter-based hash, a few fused integer ops per copy and step.

A step of an adapter needs the env's step uniforms and (vector env, auto-reset) its reset
uniforms. Drawn with ``jax.random`` they cost a threefry evaluation per copy and step, which
XLA:CPU runs as a small loop, slower than this hash (the timings are in ``benchmarks/README.md``).
Here a copy's stream is
``(seed word, counter)``; its k-th word at counter c is
``lowbias32(seed word ^ lowbias32(c * 8 + k))`` (Wellons' lowbias32 integer hash), 24 bits
of which make a uniform in [0, 1). The learners keep ``jax.random``; only the Gymnasium adapters
use this. The single and the vector adapter share it, so copy i of a vector env and a single
env seeded alike walk the same stream.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from immorl_jax.envs.base import GridEnv

WORDS_PER_DRAW = 8  # counter stride: up to 8 uniforms a draw (SAR needs 4 + 1)


def lowbias32(x: jax.Array) -> jax.Array:
    """Chris Wellons' lowbias32 (bias 0.17), a 32-bit integer hash."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def n_uniforms(env: GridEnv):
    """``(reset, step)`` uniforms a draw makes; an env that needs more than ``WORDS_PER_DRAW``
    in all would overlap the next draw's numbers, and is refused."""
    n_reset, n_step = max(env.n_reset_uniforms, 1), max(env.n_step_uniforms, 1)
    if n_reset + n_step > WORDS_PER_DRAW:
        raise ValueError(f"env {env.name!r} draws {n_reset} + {n_step} uniforms a reset and step; the Gymnasium "
                         f"adapters give at most {WORDS_PER_DRAW} in all (interop.draws.WORDS_PER_DRAW)")
    return n_reset, n_step


def draw(stream: jax.Array, env: GridEnv):
    """``(next_stream, reset_uniforms, step_uniforms)`` from a (2,) uint32 (seed word, counter)."""
    n_reset, n_step = n_uniforms(env)
    seed, counter = stream[0], stream[1]
    k = jnp.arange(n_reset + n_step, dtype=jnp.uint32)
    bits = lowbias32(seed ^ lowbias32(counter * jnp.uint32(WORDS_PER_DRAW) + k))
    u = (bits >> 8).astype(jnp.float32) * (1.0 / (1 << 24))
    return jnp.stack([seed, counter + jnp.uint32(1)]), u[:n_reset], u[n_reset:]


def seed_data(seed) -> jax.Array:
    """The stream a seed starts: its hashed seed word and counter 0."""
    s = jnp.asarray(seed, jnp.uint32)
    return jnp.stack([lowbias32(s ^ jnp.uint32(0x9E3779B9)), jnp.uint32(0)])
