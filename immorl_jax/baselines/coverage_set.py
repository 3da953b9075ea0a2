"""A fixed-capacity coverage set of policies, the thing OLS and TLO build (paper section 3.1.2;
SPEC sections 6 and 7).

Each slot holds a Q-table, the policy's vector value (measured by greedy rollouts, SPEC 6) and
the weight it was learned for; a mask says which slots are filled. Fixed shapes, so a batch of
seeds ``vmap``s.
"""

from __future__ import annotations

from typing import Tuple

import chex
import jax.numpy as jnp
from flax import struct

from immorl_jax import validation


@struct.dataclass
class CoverageSet:
    """A coverage set of policies (paper Definition 2.6) with fixed capacity: tables, vector
    values measured by greedy rollouts (SPEC 6), training weights, filled-slot mask."""

    q: chex.Array  # (K, S, A) or (K, S, A, M) the policies' tables
    value: chex.Array  # (K, M) float32 each policy's vector value (mean greedy return)
    weight: chex.Array  # (K, M) float32 the weight each policy was learned for
    mask: chex.Array  # (K,) bool the slot is filled


def empty(capacity: int, q_shape: Tuple[int, ...], n_objectives: int) -> CoverageSet:
    """A coverage set (SPEC 6) of ``capacity`` empty slots for tables of ``q_shape`` and
    ``n_objectives`` values."""
    validation.check_positive_int("capacity", capacity)
    validation.check_positive_int("n_objectives", n_objectives)
    for d in tuple(q_shape):
        validation.check_positive_int("q_shape entries", d)
    return CoverageSet(
        q=jnp.zeros((capacity,) + tuple(q_shape), jnp.float32),
        value=jnp.zeros((capacity, n_objectives), jnp.float32),
        weight=jnp.zeros((capacity, n_objectives), jnp.float32),
        mask=jnp.zeros((capacity,), bool),
    )


def scalarized(cs: CoverageSet, w: chex.Array) -> chex.Array:
    """(K,) ``w . value`` of every slot, -inf where empty: the policy values under linear
    scalarization (paper Definition 2.4), by which SPEC 7's start policy is chosen."""
    validation.check_preference("w", w, cs.value.shape[-1])
    return jnp.where(cs.mask, cs.value @ w, -jnp.inf)


def surface(cs: CoverageSet, w: chex.Array) -> chex.Array:
    """``V_S(w) = max_i w . v_i`` over the filled slots (-inf for an empty set): the
    scalarized-value surface that OLS's corner weights lie on (SPEC 6)."""
    return jnp.max(scalarized(cs, w))


def best(cs: CoverageSet, w: chex.Array) -> Tuple[chex.Array, chex.Array]:
    """The starting policy at ``w`` (SPEC 7): the slot with the highest ``w . value``.

    Returns:
        ``(q, slot)``: its table (zeros for an empty set) and its index (-1 for an empty set).
    """
    vals = scalarized(cs, w)
    slot = jnp.argmax(vals).astype(jnp.int32)
    some = jnp.any(cs.mask)
    return jnp.where(some, cs.q[slot], 0.0), jnp.where(some, slot, -1)
