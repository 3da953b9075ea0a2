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

The learner is vector Q-learning (S-QL's loop with a states x actions x objectives table,
``learners.sql``) that acts, and bootstraps its target, with this choice: ``train`` and
``evaluate`` for one agent; inside a bigger traced program, ``sql.make_rollout(env, n)`` called
with a ``TLOPreference`` (``preference(w, env.objective_bounds(params))``), which ``vmap``s to S-QL's
batch-level loop. A ``TLOPreference`` carries the rule into that loop.

Known behaviour on DST: from a zero table every preference settles on the nearest treasure,
as S-QL does; with an optimistic treasure value TLO finds the threshold-optimal policy when the
time threshold does not bind, but when it does (a large time weight) it still settles on the
nearest treasure: the thresholded time values of exploring actions fall below the threshold
early and those actions are not chosen again.
"""

from __future__ import annotations

from typing import Tuple

import chex
import jax.numpy as jnp
from flax import struct

from immorl_jax import validation
from immorl_jax.learners import sql
from immorl_jax.learners.sql import greedy_action


def ranking(w: chex.Array, objective_bounds) -> Tuple[chex.Array, chex.Array]:
    """The objective order and thresholds of preference ``w`` (M,) (SPEC 6).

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
    """(A, 2M - 1) keys of each action, most significant first: SPEC 6's action order (see the
    module docstring)."""
    ranked = q_s[:, order]  # (A, M) values of the objectives in rank order
    capped = jnp.minimum(ranked[:, :-1], thresholds[:-1])
    return jnp.concatenate([capped, ranked[:, -1:], ranked[:, :-1]], axis=1)


def best_actions(q_s: chex.Array, order: chex.Array, thresholds: chex.Array) -> chex.Array:
    """(A,) bool: the actions no other action beats in the TLO order (SPEC 6; ties stay
    together)."""
    chex.assert_rank(q_s, 2)
    keys = sort_keys(q_s, order, thresholds)
    alive = jnp.ones(q_s.shape[0], bool)
    for k in range(keys.shape[1]):  # 2M - 1 keys: a static, short unroll
        col = jnp.where(alive, keys[:, k], -jnp.inf)
        alive = alive & (col == jnp.max(col))
    return alive


def greedy_tlo_action(q_s: chex.Array, order: chex.Array, thresholds: chex.Array, u: chex.Array) -> chex.Array:
    """The TLO-greedy action of a state's (A, M) vector values (SPEC 6); ties broken by
    uniform ``u``."""
    best = best_actions(q_s, order, thresholds)
    return greedy_action(jnp.where(best, 0.0, -1.0), u)


@struct.dataclass
class TLOPreference:
    """A preference acted on with TLO's order (SPEC 6; the ``w`` that S-QL's loop is handed)."""

    weights: chex.Array  # (M,) the preference (its scalarized returns are still recorded)
    order: chex.Array  # (M,) int32 objectives by decreasing weight
    thresholds: chex.Array  # (M,) thresholds in rank order (the last unused)

    def greedy(self, q_s: chex.Array, u: chex.Array) -> chex.Array:
        chex.assert_rank(q_s, 2)  # TLO needs a vector row (actions x objectives)
        return greedy_tlo_action(q_s, self.order, self.thresholds, u)


def preference(w: chex.Array, objective_bounds) -> TLOPreference:
    """``w`` (M,) with its TLO ranking and thresholds (SPEC 6)."""
    validation.check_preference("w", w, len(objective_bounds[0]))
    order, thresholds = ranking(w, objective_bounds)
    return TLOPreference(weights=jnp.asarray(w, jnp.float32), order=order, thresholds=thresholds)


def _prepare(key, env, params, w, n_episodes, hp, normalize):
    sql.check_inputs(key, env, None)
    w = sql.prepare_preference(env, w, normalize)
    sql.check_run(env, w, n_episodes, hp, None, params)
    return w, preference(jnp.asarray(w, jnp.float32), env.objective_bounds(params))


def train(key, env, params, w, n_episodes: int, hp: sql.SQLHyperparams = sql.SQLHyperparams(), q_init=None,
          *, normalize: bool = False):
    """TLO Q-learning for one agent (SPEC 6): a vector Q-table, acting and bootstrapping by
    TLO's order.

    ``normalize=True`` divides ``w`` by its sum instead of requiring it to sum to 1.

    Returns:
        ``(q, stats)``: the (S, 4, M) table and per-episode ``sql.EpisodeStats`` (the
        scalarized return uses ``w``).
    """
    w, pref = _prepare(key, env, params, w, n_episodes, hp, normalize)
    q = sql.zero_q(env, "vector") if q_init is None else jnp.asarray(q_init, jnp.float32)
    sql.check_run(env, w, n_episodes, None, q)
    if q.ndim != 3:
        raise ValueError(f"q_init for TLO must be a vector table (states x actions x objectives), got shape {q.shape}")
    return sql.rollout(key, env, params, pref, q, sql.as_float32(hp), n_episodes)


def evaluate(key, env, params, q, w, n_episodes: int, *, normalize: bool = False):
    """Greedy TLO rollouts of a fixed vector table (no exploration, no update): the policy
    value of SPEC 6."""
    w, pref = _prepare(key, env, params, w, n_episodes, None, normalize)
    sql.check_run(env, w, n_episodes, None, q)
    return sql.rollout(key, env, params, pref, jnp.asarray(q, jnp.float32), sql.greedy_hyperparams(), n_episodes)[1]
