"""The finite-horizon model an env hands to the oracle (SPEC section 7): ``env.dp_model(params)``.

Each env builds its own ``DPModel`` in its own module, from its own step (``step_outcomes``
steps ``step_from_uniforms`` from constructed states), so ``immorl_jax.oracle`` knows nothing of
any env and adding an env never touches it: data flows env -> oracle, and this module imports
nothing from the oracle.

The model is a generic finite MDP over the DP's own state index ``s`` (the tabular state for
DST and RG; a state augmented with what the agent knows for SAR), four actions ``a`` and ``K``
outcomes ``k`` per ``(s, a)``. Probabilities may depend on the step count ``t`` (SAR's belief
about the hidden death times does): outcome ``k`` of ``(s, a)`` belongs to a probability class
``prob_class[s, a, k]``, and ``prob_table[min(t, P - 1), class]`` is its probability for a step
taken after ``t`` steps. The ``(P, C)`` table is small (P = 1 for a time-independent env, C a
handful of classes), so no ``T x S x A x K`` array is ever built.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax.envs.base import N_ACTIONS


@struct.dataclass
class DPModel:
    """A finite MDP for the oracle's finite-horizon dynamic programming (SPEC 7).

    The expected reward and continuation of action ``a`` in state ``s`` after ``t`` steps are
    ``sum_k p_t(s, a, k) [r(s, a, k) + (1 - ends(s, a, k)) V_{t+1}(next_state(s, a, k))]`` with
    ``p_t(s, a, k) = prob_table[min(t, P - 1), prob_class[s, a, k]]``. For every ``(t, s, a)``
    that can occur the probabilities sum to 1; rows of states that cannot occur at ``t`` may be
    all zero (their value is then 0).
    """

    next_state: chex.Array  # (S, A, K) int32 DP state after the outcome (unused where ends)
    reward: chex.Array  # (S, A, K, M) float32 reward vector of the step
    ends: chex.Array  # (S, A, K) bool: the outcome ends the episode (terminated)
    prob_class: chex.Array  # (S, A, K) int32 index into prob_table's second axis
    prob_table: chex.Array  # (P, C) probability_dtype(): row min(t, P-1) holds the classes' probabilities
    start: chex.Array  # () int32 DP state of the reset

    @property
    def n_states(self) -> int:
        """S, the number of DP states (the oracle's, SPEC 7)."""
        return self.next_state.shape[0]


def probability_dtype():
    """The float type of ``prob_table``: JAX's widest float, float64 under ``jax.enable_x64``
    (the oracle builds models under it) and float32 otherwise. float32 probabilities need not
    sum to 1 (RG's ``0.1f`` and ``1 - 0.1f`` fall 2e-8 short, an error the DP compounds over
    every step of the horizon); float64 ones do to 1e-16."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def step_outcomes(env, params, states, uniforms: chex.Array, index_of):
    """Every outcome of every action from constructed states, by the env's own step (SPEC 7's oracle).

    Args:
        env, params: the env and its layout.
        states: a pytree of env states with leading axes ``(S, A, K)`` (broadcast from fewer
            leading axes is the caller's job: ``jnp.broadcast_to``); the step from
            ``states[s, a, k]`` takes action ``a``. Constructed states must not have ended.
        uniforms: ``(S, A, K, n_step_uniforms)`` (at least one number) in [0, 1), the step's
            random numbers for each outcome.
        index_of: ``index_of(s, new_state, obs) -> int32``, the DP state after the step from DP
            state ``s`` (for DST and RG ``env.state_index(obs)``).

    Returns:
        ``(next_state (S, A, K) int32, reward (S, A, K, M) float32, ends (S, A, K) bool)``.
    """
    tables = env.tables(params)
    lead = uniforms.shape[:3]
    n = lead[0] * lead[1] * lead[2]
    flat = jax.tree_util.tree_map(lambda x: x.reshape((n,) + x.shape[3:]), states)
    s = jnp.repeat(jnp.arange(lead[0], dtype=jnp.int32), lead[1] * lead[2])
    a = jnp.tile(jnp.repeat(jnp.arange(N_ACTIONS, dtype=jnp.int32), lead[2]), lead[0])

    def one(s_, state, action, u):
        obs, new, reward, terminated, _ = env.step_from_uniforms(u, state, action, params, tables)
        return jnp.asarray(index_of(s_, new, obs), jnp.int32), reward, terminated

    nxt, reward, ends = jax.vmap(one)(s, flat, a, uniforms.reshape((n,) + uniforms.shape[3:]))
    return nxt.reshape(lead), reward.reshape(lead + reward.shape[1:]), ends.reshape(lead)
