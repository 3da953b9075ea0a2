"""Generalized policy improvement (GPI) over a coverage set of vector Q-tables, and GPI-LS's
choice of the next weight (Barreto et al. 2017, "Successor features for transfer in
reinforcement learning", Theorem 1; Alegre et al. 2022, "Optimistic linear support and
successor features as a basis for optimal policy transfer", section 4; Alegre et al. 2023,
"Sample-efficient multi-objective learning via generalized policy improvement
prioritization", section 4.1, Eq. 5).

Given policies ``pi_1 .. pi_K`` with vector action values ``Q_i(s, a)`` (M objectives), the
GPI policy at a weight ``w`` acts by ``argmax_a max_i w . Q_i(s, a)``; it is at least as good
at ``w`` as every ``pi_i`` (Barreto et al. 2017, Theorem 1). ``gpi_table`` writes it as one
vector table, so the library's S-QL and greedy rollouts run it unchanged: zero-shot at a test
preference is GPI's policy, and adaptation continues from GPI's table.

GPI-LS (Alegre et al. 2023) orders OLS's corner weights by the improvement GPI already makes
there: at each corner ``w_c`` the GPI policy is measured (greedy rollouts, as morl-baselines'
``LinearSupport.next_weight`` does for GPI-LS), and a corner's priority is the best of
those GPI values at ``w_c`` minus the set's value ``V_S(w_c)``. Where GPI already beats the set,
a new policy trained there has the most to add. Unlike OLS it may solve a weight again.
"""

from __future__ import annotations

from typing import Callable

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax.baselines import coverage_set
from immorl_jax.baselines import ols as ols_algorithm
from immorl_jax.baselines.coverage_set import CoverageSet
from immorl_jax.learners import sql

DUPLICATE = 1e-5  # corners closer than this (max abs difference) are the same weight


def gpi_table(q: chex.Array, mask: chex.Array, w: chex.Array) -> chex.Array:
    """GPI's policy at ``w`` as one vector table (Barreto et al. 2017, Theorem 1).

    Args:
        q: (K, S, A, M) the set's vector tables.
        mask: (K,) bool, the filled slots.
        w: (M,) the weight.

    Returns:
        (S, A, M): at every ``(s, a)`` the vector ``Q_i(s, a)`` of the filled slot ``i`` with the
        highest ``w . Q_i(s, a)``, so ``w`` times it is ``max_i w . Q_i(s, a)`` and its greedy
        action at ``w`` is GPI's. Zeros for an empty set.
    """
    scal = jnp.where(mask[:, None, None], jnp.einsum("ksam,m->ksa", q, w), -jnp.inf)
    best = jnp.argmax(scal, axis=0)  # (S, A): the slot GPI follows after (s, a)
    table = jnp.take_along_axis(q, best[None, :, :, None], axis=0)[0]
    return jnp.where(jnp.any(mask), table, 0.0)


def distinct(w: chex.Array, valid: chex.Array) -> chex.Array:
    """(C,) bool: ``valid`` and no earlier valid row of ``w`` (C, M) is the same weight (OLS's
    candidate corners repeat where more than M planes meet)."""
    same = jnp.all(jnp.abs(w[:, None, :] - w[None, :, :]) < DUPLICATE, axis=-1)
    earlier = jnp.tril(same & valid[None, :] & valid[:, None], k=-1)
    return valid & ~jnp.any(earlier, axis=1)


@struct.dataclass
class Corners:
    """The corners GPI-LS measured at one call (fixed size ``n``; ``valid`` marks the used rows)."""

    weight: chex.Array  # (n, M) corner weights of the set's surface
    valid: chex.Array  # (n,) bool a distinct corner
    value: chex.Array  # (n, M) the GPI policy's mean greedy vector return at each
    steps: chex.Array  # (n,) int32 the environment steps of its rollouts


def measure_corners(key, rollouts: Callable, params, cs: CoverageSet, n: int) -> Corners:
    """The GPI policy's value at (up to) ``n`` distinct corner weights of the set's surface
    (Alegre et al. 2023, section 4.1: GPI's value at each corner of the CCS).

    ``rollouts`` is ``sql.make_rollouts(env, eval_episodes)``; each corner's GPI table is
    rolled out greedily (learning and exploration off, ``sql.greedy_hyperparams``), as OLS
    measures a new policy (SPEC 6). Corners past the first ``n`` distinct ones are left out.
    """
    cw, valid = ols_algorithm.corners(cs.value, cs.mask)
    valid = distinct(cw, valid)
    n = min(n, cw.shape[0])
    order = jnp.argsort(~valid, stable=True)[:n]  # distinct corners first, in their order
    cw, valid = cw[order], valid[order]
    tables = jax.vmap(lambda w: gpi_table(cs.q, cs.mask, w))(cw)
    _, stats = rollouts(jax.random.split(key, n), params, cw, tables, sql.greedy_hyperparams())
    return Corners(weight=cw, valid=valid, value=jnp.mean(stats.vector_return, axis=1),
                   steps=jnp.sum(stats.length, axis=1))


def priority(corners: Corners, cs: CoverageSet) -> chex.Array:
    """(n,) GPI-LS's priority of each corner (Alegre et al. 2023, Eq. 5; morl-baselines'
    ``gpi_ls_priority``): ``max_c' w_c . v_GPI(w_c') - V_S(w_c)``, the best value a measured GPI
    policy reaches at ``w_c`` above the set's; -inf for rows that are not a corner."""
    at = jnp.where(corners.valid[None, :], corners.weight @ corners.value.T, -jnp.inf)  # [c, c']
    surface = jax.vmap(lambda w: coverage_set.surface(cs, w))(corners.weight)
    return jnp.where(corners.valid, jnp.max(at, axis=1) - surface, -jnp.inf)


def gpi_ls_select(rollouts: Callable, n_corners: int) -> Callable:
    """GPI-LS's weight selection for ``baselines.ols.ols`` (Alegre et al. 2023, Algorithm 1):
    ``select(state, it, epsilon, key, params) -> (w, priority, go, evaluated, steps)``.

    The first M calls solve the one-hot weights (as OLS); afterwards the corner of highest GPI
    priority, which may be one solved before; the queue is empty when no priority exceeds
    ``epsilon``. ``evaluated`` is the number of corners whose GPI policy was measured (each
    ``eval_episodes`` greedy rollouts, counted as evaluation experience), ``steps`` the
    environment steps of those rollouts.
    """

    def select(state: ols_algorithm.OLSState, it, epsilon, key, params):
        m = state.solved_w.shape[1]
        extremum = it < m
        found = measure_corners(key, rollouts, params, state.cs, n_corners)
        delta = priority(found, state.cs)
        j = jnp.argmax(delta)
        w = jnp.where(extremum, jax.nn.one_hot(jnp.minimum(it, m - 1), m), found.weight[j])
        prio = jnp.where(extremum, jnp.inf, delta[j])
        evaluated = jnp.where(extremum, 0, jnp.sum(found.valid)).astype(jnp.int32)
        steps = jnp.where(extremum, 0, jnp.sum(jnp.where(found.valid, found.steps, 0))).astype(jnp.int32)
        return w, prio, extremum | (delta[j] > epsilon), evaluated, steps

    return select
