"""S-QL's Q-table, its action rule and its hyperparameters (paper Algorithm 1; SPEC section 3).

A table is ``(states, actions)`` (``q_kind="scalar"``) or ``(states, actions, objectives)``
(``"vector"``, acting greedily on ``w . Q(s, a)``: the same behaviour for a fixed ``w``, but it
knows each policy's vector value). Greedy actions break ties uniformly at random (a zero
Q-table must not always pick "up"). ``immorl_jax.learners.sql`` re-exports every name here.
"""

from __future__ import annotations

import dataclasses

import chex
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import choices
from immorl_jax.envs.base import GridEnv

Q_KINDS = ("scalar", "vector")
Q_INITS = ("zeros", "optimistic")


# A rollout with no step cap: the episode count alone ends it (the int32 maximum).
NO_STEP_CAP = 2**31 - 1
# The int fields of ``SQLHyperparams``: step counts, exact as int32 (float32 would round them).
_STEP_FIELDS = ("step_offset", "step_cap")


@struct.dataclass
class SQLHyperparams:
    """Traced S-QL hyperparameters (vmap over a stacked instance to sweep them).

    Defaults from SPEC section 3 (the paper leaves gamma unspecified). The last four are the
    budget in environment steps and the epsilon schedule (SPEC 7's step budget; morl-baselines'
    ``initial_epsilon``/``epsilon_decay_steps``): off by default, so a rollout runs its
    episodes at a constant epsilon.
    """

    alpha: chex.Array = 0.1  # learning rate
    epsilon: chex.Array = 0.1  # exploration rate of epsilon-greedy (the final one under a schedule)
    gamma: chex.Array = 0.99  # discount
    # epsilon decays linearly from initial_epsilon to epsilon over the run's first
    # epsilon_decay_steps environment steps (0: no schedule, epsilon throughout)
    initial_epsilon: chex.Array = 1.0
    epsilon_decay_steps: chex.Array = 0.0
    step_offset: chex.Array = 0  # int32: the run's environment steps before this rollout (the schedule's clock)
    step_cap: chex.Array = NO_STEP_CAP  # int32: the rollout stops after this many steps, mid-episode if need be


def as_float32(hp: SQLHyperparams) -> SQLHyperparams:
    """``hp`` as arrays: float32 numbers and int32 step counts. Python floats would trace as
    weak types and compile apart from float32 arrays."""
    return hp.replace(**{
        f.name: jnp.asarray(getattr(hp, f.name), jnp.int32 if f.name in _STEP_FIELDS else jnp.float32)
        for f in dataclasses.fields(hp)
    })


def epsilon_at(hp: SQLHyperparams, steps) -> chex.Array:
    """The exploration rate of the run's step ``hp.step_offset + steps`` (steps taken before
    it): morl-baselines' ``linearly_decaying_value`` (the Nature-DQN schedule, no warm-up),
    ``epsilon + (initial_epsilon - epsilon) * (D - t) / D`` clipped to the two ends, or
    ``epsilon`` itself without a schedule (``epsilon_decay_steps`` = 0)."""
    t = (hp.step_offset + steps).astype(jnp.float32)
    d = hp.epsilon_decay_steps
    lo, hi = jnp.minimum(hp.initial_epsilon, hp.epsilon), jnp.maximum(hp.initial_epsilon, hp.epsilon)
    decayed = jnp.clip(hp.epsilon + (hp.initial_epsilon - hp.epsilon) * (d - t) / jnp.maximum(d, 1.0), lo, hi)
    return jnp.where(d > 0, decayed, hp.epsilon)


def is_budgeted(hp: SQLHyperparams) -> bool:
    """Whether S-QL under ``hp`` needs the budgeted loop (``learners.loop.rollout_batch``'s
    ``budgeted``): a step cap or an epsilon schedule in some row; True for traced values."""
    try:
        cap, decay = np.asarray(hp.step_cap), np.asarray(hp.epsilon_decay_steps)
    except Exception:  # a tracer: it may hold either
        return True
    return bool(np.any(cap < NO_STEP_CAP) or np.any(decay > 0))


def greedy_hyperparams(hp: SQLHyperparams = SQLHyperparams()) -> SQLHyperparams:
    """``hp`` with learning and exploration off (traced zeros, no schedule, no step cap), for
    the greedy rollouts that measure a policy's value (SPEC 6, SPEC 7's zero-shot): evaluation
    is the same program as training, so training and evaluating a configuration share one
    compilation."""
    hp = as_float32(hp)
    return hp.replace(alpha=jnp.zeros_like(hp.alpha), epsilon=jnp.zeros_like(hp.epsilon),
                      epsilon_decay_steps=jnp.zeros_like(hp.epsilon_decay_steps),
                      step_cap=jnp.full_like(hp.step_cap, NO_STEP_CAP))


def zero_q(env: GridEnv, q_kind: str = "scalar") -> chex.Array:
    """The arbitrary initial Q of Algorithm 1, line 2: zeros of the right shape."""
    shape = (env.n_states, env.n_actions) + ((env.n_objectives,) if q_kind == "vector" else ())
    return jnp.zeros(shape, jnp.float32)


def initial_q(env: GridEnv, q_kind: str, w, mode: str = "zeros", params=None) -> chex.Array:
    """The "arbitrary" initial Q of Algorithm 1 (line 2) for preference ``w`` (SPEC 3).

    ``"zeros"``, or ``"optimistic"``: every entry at the best return the env's objective
    bounds under ``params`` allow (``env.objective_bounds(params)``), ``w . hi`` for a scalar
    table and ``hi`` per objective for a vector one. Optimism makes epsilon-greedy S-QL try
    every action until its value is learned, where from zeros it settles on the first reward
    it meets (DST: the nearest treasure at every preference).

    ``mode`` may also be a traced index into ``Q_INITS`` (inside a compiled run:
    ``immorl_jax.choices``); both tables are then built and one selected.
    """
    q = zero_q(env, q_kind)
    optimistic = choices.is_(mode, Q_INITS, "optimistic")
    if optimistic is False:
        return q
    if params is None:
        raise ValueError("initial_q(mode='optimistic') needs params: the bounds come from the rewards in params")
    hi = jnp.asarray(env.objective_bounds(params)[1], jnp.float32)
    high = q + (hi if q_kind == "vector" else jnp.dot(weights_of(w), hi))
    return high if optimistic is True else jnp.where(optimistic, high, q)


def action_values(q_s: chex.Array, w: chex.Array) -> chex.Array:
    """(A,) scalarized action values of one state's Q row (scalar or vector table): a vector
    table is scalarized by ``w`` (SPEC 3, ``q_kind="vector"``)."""
    return q_s if q_s.ndim == 1 else q_s @ w


def greedy_action(values: chex.Array, u: chex.Array) -> chex.Array:
    """argmax of ``values`` (A,), ties broken uniformly by one uniform ``u`` in [0, 1): the
    greedy part of Algorithm 1's policy derived from Q (line 7)."""
    best = (values == jnp.max(values)).astype(jnp.int32)
    # Running count of tied actions, written out over the (static, small) action count: a
    # fusable elementwise chain where jnp.cumsum lowers to a separate reduce-window op in
    # every step of the loop.
    running, partial = best[0], [best[0]]
    for a in range(1, best.shape[0] - 1):
        running = running + best[a]
        partial.append(running)
    seen = jnp.stack(partial + [jnp.sum(best)]) if best.shape[0] > 1 else best
    rank = jnp.floor(u * seen[-1]).astype(jnp.int32)  # which of the tied actions
    pick = (best == 1) & (seen - 1 == rank)
    return jnp.argmax(pick).astype(jnp.int32)


def choose(q_s: chex.Array, w, u: chex.Array) -> chex.Array:
    """The greedy action of one state's Q row under preference ``w``, ties broken by ``u``
    (Algorithm 1, line 7; TLO's rule, SPEC 6).

    ``w`` is a weight vector (linear scalarization, Algorithm 1), or a preference object with
    its own action rule and ``weights`` (``learners.tlo.TLOPreference``: TLO's thresholded
    lexicographic order over a vector table). The rule is picked at trace time.
    """
    if hasattr(w, "greedy"):
        return w.greedy(q_s, u)
    return greedy_action(action_values(q_s, w), u)


def weights_of(w) -> chex.Array:
    """The weight vector of a preference (``w`` itself, or ``w.weights``)."""
    return getattr(w, "weights", w)
