"""A pure, fixed-capacity circular replay buffer for the DDPG explorer (paper section 4.2).

Transitions (state, action, reward, next state) are written at ``ptr`` and overwrite the oldest
once ``capacity`` is reached; sampling draws uniformly among the filled rows. Fixed shapes, so it
lives in a ``scan`` carry and ``vmap``s over seeds.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax import validation


@struct.dataclass
class Transition:
    """One explorer step (SPEC 5): the region it acted from, its action, the intrinsic reward
    and the region it reached."""

    state: chex.Array  # (..., R) one-hot region of the previous proposal
    action: chex.Array  # (..., M) the explorer's action in [0, 1]^M (before the simplex map)
    reward: chex.Array  # (...,) intrinsic reward (Eq. 11)
    next_state: chex.Array  # (..., R) one-hot region of the proposed preference


@struct.dataclass
class ReplayBuffer:
    """DDPG's replay buffer of ``Transition`` s (paper section 4.2, SPEC 5)."""

    data: Transition  # leading axis: capacity
    ptr: chex.Array  # () int32 next row to write
    size: chex.Array  # () int32 rows filled (<= capacity)


def empty(capacity: int, state_dim: int, action_dim: int) -> ReplayBuffer:
    """A replay buffer (SPEC 5) of ``capacity`` rows of (state_dim, action_dim) transitions,
    none filled."""
    for name, value in (("capacity", capacity), ("state_dim", state_dim), ("action_dim", action_dim)):
        validation.check_positive_int(name, value)
    z = lambda *s: jnp.zeros((capacity,) + s, jnp.float32)  # noqa: E731
    return ReplayBuffer(
        data=Transition(z(state_dim), z(action_dim), z(), z(state_dim)),
        ptr=jnp.int32(0),
        size=jnp.int32(0),
    )


def add(buf: ReplayBuffer, t: Transition) -> ReplayBuffer:
    """``buf`` with ``t`` written at ``ptr`` (SPEC 5's replay buffer), over the oldest row once
    full."""
    capacity = buf.data.reward.shape[0]
    data = jax.tree_util.tree_map(lambda d, x: d.at[buf.ptr].set(x), buf.data, t)
    return ReplayBuffer(data=data, ptr=(buf.ptr + 1) % capacity, size=jnp.minimum(buf.size + 1, capacity))


def sample(key: chex.PRNGKey, buf: ReplayBuffer, batch_size: int) -> Transition:
    """``batch_size`` transitions drawn uniformly with replacement from the filled rows: the
    N transitions of Eq. 6-7's minibatch.

    An empty buffer returns row 0 (zeros); callers gate updates on ``buf.size > 0``.
    """
    validation.check_key("key", key)
    validation.check_positive_int("batch_size", batch_size)
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree_util.tree_map(lambda d: d[idx], buf.data)
