"""Thresholded lexicographic ordering, TLO (Gabor et al. 1998; Vamplew's ``TLO.compare``; paper
section 3.1.2; SPEC section 6): the action choice.

TLO turns a preference into a lexicographic order over vector action values: the objectives
are ranked by their weight (largest first, ties by index); every objective but the last gets a
threshold ``lo + w * (hi - lo)`` from the env's objective bounds, above which more of it is
worth nothing. Action ``a`` beats ``b`` on the first of these keys that differs:

1. the thresholded values ``min(Q[o_k], t_k)`` of the ranked objectives but the last, in rank
   order;
2. the last-ranked objective's raw value;
3. the raw values of the other objectives, in rank order.

This module holds that choice as pure, fixed-shape functions; the TLO learner (vector
Q-learning acting with it, issue 4) is not built yet.
"""

from __future__ import annotations

from typing import Tuple

import chex
import jax.numpy as jnp

from immorl_jax.learners.sql import greedy_action


def ranking(w: chex.Array, objective_bounds) -> Tuple[chex.Array, chex.Array]:
    """The objective order and thresholds of preference ``w`` (M,).

    Returns:
        ``(order, thresholds)``: (M,) int32 objectives by decreasing weight (a stable sort, so
        equal weights keep index order) and (M,) float32 thresholds ``lo + w (hi - lo)`` of the
        objectives *in that order* (the last one is unused).
    """
    lo, hi = (jnp.asarray(b, jnp.float32) for b in objective_bounds)
    w = jnp.asarray(w, jnp.float32)
    order = jnp.argsort(-w, stable=True).astype(jnp.int32)
    thresholds = (lo + w * (hi - lo))[order]
    return order, thresholds


def sort_keys(q_s: chex.Array, order: chex.Array, thresholds: chex.Array) -> chex.Array:
    """(A, 2M - 1) keys of each action, most significant first (see the module docstring)."""
    ranked = q_s[:, order]  # (A, M) values of the objectives in rank order
    capped = jnp.minimum(ranked[:, :-1], thresholds[:-1])
    return jnp.concatenate([capped, ranked[:, -1:], ranked[:, :-1]], axis=1)


def best_actions(q_s: chex.Array, order: chex.Array, thresholds: chex.Array) -> chex.Array:
    """(A,) bool: the actions no other action beats in the TLO order (ties stay together)."""
    chex.assert_rank(q_s, 2)
    keys = sort_keys(q_s, order, thresholds)
    alive = jnp.ones(q_s.shape[0], bool)
    for k in range(keys.shape[1]):  # 2M - 1 keys: a static, short unroll
        col = jnp.where(alive, keys[:, k], -jnp.inf)
        alive = alive & (col == jnp.max(col))
    return alive


def greedy_tlo_action(q_s: chex.Array, order: chex.Array, thresholds: chex.Array, u: chex.Array) -> chex.Array:
    """The TLO-greedy action of a state's (A, M) vector values; ties broken by uniform ``u``."""
    best = best_actions(q_s, order, thresholds)
    return greedy_action(jnp.where(best, 0.0, -1.0), u)
