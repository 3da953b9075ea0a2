"""Scalarized tabular Q-learning, S-QL (paper Algorithm 1; SPEC section 3).

One agent, one preference ``w``: epsilon-greedy tabular Q-learning on the scalarized reward
``rho = w . r`` (Algorithm 1, line 9), from an initial Q-table (zeros, or a bootstrapped policy
as RFPB hands over, Algorithm 2 line 20). The loop is written for a batch of
agents (one agent is a batch of one); ``train_batch`` shards the batch over the host's devices,
and ``make_rollout`` gives a per-agent function that callers ``vmap`` over seeds, preferences
and layouts.

Termination stops bootstrapping; truncation at ``max_steps`` does not (the state was not
terminal).

The rooms: ``learners.qtable`` (the table, its action rule, the hyperparameters),
``learners.loop`` (the step loop and its lanes: how it is built, and why), ``learners.rollouts``
(S-QL inside larger traced programs) and this module, the checked entry points (``train``,
``evaluate``, ``train_batch``, ``evaluate_batch``). Every public name of the first three is
also a name of this module.
"""

from __future__ import annotations

import dataclasses
import fractions
import functools
from typing import Optional

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import host, parallel, validation
from immorl_jax.envs import base as envs_base
from immorl_jax.envs.base import GridEnv
from immorl_jax.learners import loop
from immorl_jax.learners.loop import BLOCK, LANES, EpisodeStats, check_actions, lane_count
from immorl_jax.learners.qtable import (
    Q_INITS,
    Q_KINDS,
    SQLHyperparams,
    action_values,
    as_float32,
    choose,
    epsilon_at,
    greedy_action,
    greedy_hyperparams,
    initial_q,
    is_budgeted,
    weights_of,
    zero_q,
)
from immorl_jax.learners.rollouts import make_rollout, make_rollouts

__all__ = [
    "BLOCK", "LANES", "Q_INITS", "Q_KINDS", "EpisodeStats", "LaneReport", "SQLHyperparams", "action_values",
    "as_float32", "check_actions", "check_hyperparams", "check_inputs", "check_run", "choose", "evaluate",
    "epsilon_at", "evaluate_batch", "greedy_action", "greedy_hyperparams", "initial_q", "is_budgeted", "lane_count", "make_rollout",
    "make_rollouts", "prepare_preference", "rollout", "train", "train_batch", "weights_of", "zero_q",
]


def check_hyperparams(hp: SQLHyperparams) -> None:
    """alpha, epsilon, gamma and initial_epsilon in [0, 1], the schedule's steps >= 0 and the step
    cap >= 1 (scalars, or arrays of a sweep); tracers pass."""
    if not isinstance(hp, SQLHyperparams):
        raise ValueError(f"hp must be an SQLHyperparams, got {type(hp).__name__}")
    for name in ("alpha", "epsilon", "gamma", "initial_epsilon"):
        validation.check_unit_interval(name, getattr(hp, name))
    validation.check_number("epsilon_decay_steps", hp.epsilon_decay_steps, low=0.0)
    validation.check_number("step_offset", hp.step_offset, low=0)
    validation.check_number("step_cap", hp.step_cap, low=1)


def check_inputs(key, env: GridEnv, params, hp: Optional[SQLHyperparams] = None, *, batch: bool = False) -> None:
    """The checks every entry point that runs S-QL makes on its key, env, params and
    hyperparameters (concrete values only: a traced caller checked its own)."""
    envs_base.check_inputs(env, key, params, batch=batch, params_batch=None)
    if hp is not None:
        check_hyperparams(hp)


def check_run(env: GridEnv, w, n_episodes, hp: Optional[SQLHyperparams] = None, q=None, params=None) -> None:
    """The checks of a one-agent S-QL run (``train``, ``evaluate``, ``learners.tlo``): env,
    params, hyperparameters, episode count, preference, and the initial table's shape."""
    check_inputs(None, env, params, hp)
    check_actions(env)
    validation.check_positive_int("n_episodes", n_episodes)
    validation.check_preference("w", w, env.n_objectives)
    if q is not None and validation.is_concrete(q):
        kind = "vector" if jnp.ndim(q) == 3 else "scalar"
        expected = zero_q(env, kind).shape
        if tuple(jnp.shape(q)) != expected:
            raise ValueError(
                f"q_init must have shape {expected} for env {env.name!r} "
                f"(states x actions{' x objectives' if kind == 'vector' else ''}), got {jnp.shape(q)}"
            )
        validation.check_finite("q_init", q)


@functools.partial(jax.jit, static_argnames=("env", "n_episodes", "budgeted"))
def _rollout_compiled(key, env, params, w, q, hp, n_episodes, budgeted):
    return loop.rollout_one(key, env, params, w, q, hp, n_episodes, budgeted)


def rollout(key, env, params, w, q, hp, n_episodes):
    """One agent's S-QL loop (Algorithm 1), jitted, unchecked: ``train``'s and ``evaluate``'s
    body (the budgeted loop where ``hp`` has a step cap or an epsilon schedule). Returns
    ``(q, stats)``."""
    with host.rng_mode():  # the same random streams as the batched programs
        return _rollout_compiled(key, env, params, w, q, hp, n_episodes, is_budgeted(hp))


def train(
    key: chex.PRNGKey,
    env: GridEnv,
    params,
    w: chex.Array,
    n_episodes: int,
    hp: SQLHyperparams = SQLHyperparams(),
    q_init: Optional[chex.Array] = None,
    q_kind: str = "scalar",
    *,
    normalize: bool = False,
):
    """Runs S-QL (Algorithm 1) for ``n_episodes`` episodes under preference ``w``.

    Args:
        key: PRNG key of this agent.
        env, params: from ``immorl_jax.make`` (``params`` may be a per-run layout).
        w: (M,) preference on the simplex.
        n_episodes: episodes to run (static: it sets the records' shape).
        hp: alpha, epsilon, gamma (traced).
        q_init: initial Q-table (bootstrapping); zeros when ``None``.
        q_kind: ``"scalar"`` (states x 4) or ``"vector"`` (states x 4 x M); ignored when
            ``q_init`` is given (its shape decides).
        normalize: divide ``w`` by its sum instead of requiring it to sum to 1.

    Returns:
        ``(q, stats)``: the learned table and the per-episode ``EpisodeStats``.
    """
    check_inputs(key, env, None)
    validation.check_choice("q_kind", q_kind, Q_KINDS)
    w = prepare_preference(env, w, normalize)
    check_run(env, w, n_episodes, hp, q_init, params)
    q = zero_q(env, q_kind) if q_init is None else jnp.asarray(q_init, jnp.float32)
    w = jnp.asarray(w, jnp.float32)
    return rollout(key, env, params, w, q, as_float32(hp), n_episodes)


def evaluate(key: chex.PRNGKey, env: GridEnv, params, q: chex.Array, w: chex.Array, n_episodes: int,
             *, normalize: bool = False):
    """Greedy rollouts of a fixed Q-table: ``n_episodes`` episodes, no exploration, no update.

    Returns:
        ``EpisodeStats``; ``stats.vector_return.mean(0)`` is the policy's value (SPEC 6).
    """
    check_inputs(key, env, None)
    w = prepare_preference(env, w, normalize)
    check_run(env, w, n_episodes, None, q, params)
    w = jnp.asarray(w, jnp.float32)
    return rollout(key, env, params, w, jnp.asarray(q, jnp.float32), greedy_hyperparams(), n_episodes)[1]


# ------------------------------------------------------------------------ batches of agents
@functools.lru_cache(maxsize=None)
def _batched(env: GridEnv, n_episodes: int, devices, lanes, budgeted: bool):
    def batch(keys, params, w, q, hp):
        n = keys.shape[0]  # this device's rows
        q, stats, blocks = loop.rollout_batch(keys, env, params, w, q, hp, n_episodes, lanes=lanes, budgeted=budgeted)
        # Per row, its slice's (blocks run, lanes, rows): what ``LaneReport`` counts.
        schedule = jnp.stack([blocks, jnp.int32(loop.lane_count(n, lanes)), jnp.int32(n)])
        return q, stats, jnp.broadcast_to(schedule, (n, 3))

    return parallel.sharded(batch, devices)


@struct.dataclass
class LaneReport:
    """How busy a batch's lanes were (``train_batch(..., report=True)``).

    ``utilisation``: the agents' steps over the lane-steps their devices ran, in (0, 1]: 1 when
    no lane ever waited (a padding row, when the batch does not split evenly over the devices,
    counts neither way).
    """

    utilisation: float
    steps: int  # the agents' env steps
    lane_steps: float  # lanes x blocks x BLOCK, summed over devices


def _report(stats: EpisodeStats, schedule) -> LaneReport:
    steps = int(np.sum(np.asarray(stats.length), dtype=np.int64))
    # Each row carries its device's lane-steps over its device's rows: the shares of a
    # device's rows add up to what it ran (exactly, as fractions).
    share = sum(fractions.Fraction(int(b) * int(l) * BLOCK, int(r)) for b, l, r in np.asarray(schedule, np.int64))
    return LaneReport(utilisation=float(steps / share), steps=steps, lane_steps=float(share))


def _check_lanes(lanes) -> None:
    if lanes is not None:
        validation.check_positive_int("lanes", lanes)


def _lead(field: str, x, n: int, unbatched_ndim: int):
    """``x`` with a leading agent axis of size ``n`` (broadcast when it has none)."""
    x = jnp.asarray(x)
    if x.ndim == unbatched_ndim:
        return jnp.broadcast_to(x, (n,) + x.shape)
    if x.ndim != unbatched_ndim + 1 or x.shape[0] != n:
        raise ValueError(
            f"{field} must be shared (rank {unbatched_ndim}) or one per agent (leading axis of "
            f"{n}), got shape {x.shape}"
        )
    return x


def _batch_inputs(keys, env: GridEnv, params, w, q, hp: SQLHyperparams):
    n = keys.shape[0]
    if params.obj_pos.ndim == 2:  # one layout shared by every agent
        params = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), params)
    w = _lead("w", jnp.asarray(w, jnp.float32), n, 1)
    # A vector table ends in (actions, objectives); a scalar one in (states, actions).
    vector = q.ndim >= 3 and q.shape[-2:] == (env.n_actions, env.n_objectives)
    q = _lead("q_init", q, n, 3 if vector else 2)
    hp = as_float32(hp)
    hp = hp.replace(**{f.name: _lead(f.name, getattr(hp, f.name), n, 0) for f in dataclasses.fields(hp)})
    return keys, params, w, q, hp


def prepare_preference(env: GridEnv, w, normalize: bool):
    """``w`` divided by its sum with ``normalize`` (checked first), else ``w`` as given (the
    caller's ``check_run`` then requires it to sum to 1, paper Definition 2.3)."""
    validation.check_bool("normalize", normalize)
    return validation.check_preference("w", w, env.n_objectives, normalize=normalize) if normalize else w


def train_batch(
    keys: chex.PRNGKey,
    env: GridEnv,
    params,
    w: chex.Array,
    n_episodes: int,
    hp: SQLHyperparams = SQLHyperparams(),
    q_init: Optional[chex.Array] = None,
    q_kind: str = "scalar",
    devices="all",
    *,
    normalize: bool = False,
    lanes: Optional[int] = None,
    report: bool = False,
):
    """``train`` (Algorithm 1) for a batch of agents in one compiled program, sharded over
    ``devices`` (SPEC 1).

    Args:
        keys: (n,) PRNG keys, one per agent (seed).
        env: from ``immorl_jax.make``.
        params: one layout for all agents, or a batch with a leading axis of size n.
        w: (M,) shared preference or (n, M) one per agent.
        n_episodes: episodes per agent.
        hp: hyperparameters, each a scalar (shared) or an (n,) array (a sweep).
        q_init: initial table, shared or (n, ...); zeros when ``None``.
        q_kind: ``"scalar"`` or ``"vector"`` (when ``q_init`` is ``None``).
        devices: ``"all"`` local devices or a count; results do not depend on it.
        normalize: divide each preference by its sum instead of requiring it to sum to 1.
        lanes: agents stepped at a time per device (default ``LANES``): a lane whose agent has
            finished takes the next waiting one. Results do not depend on it; speed does.
        report: also return a ``LaneReport`` (lane utilisation).

    Returns:
        ``(q, stats)`` with a leading agent axis (``(q, stats, report)`` with ``report``).
    """
    check_inputs(keys, env, None, batch=True)
    validation.check_choice("q_kind", q_kind, Q_KINDS)
    w = prepare_preference(env, w, normalize)
    check_run(env, w, n_episodes, hp, None, params)
    q = zero_q(env, q_kind) if q_init is None else jnp.asarray(q_init, jnp.float32)
    _check_lanes(lanes)
    validation.check_bool("report", report)
    args = _batch_inputs(keys, env, params, w, q, hp)
    check_run(env, args[2], n_episodes, None, args[3][0])
    q, stats, schedule = _batched(env, n_episodes, _device_key(devices), lanes, is_budgeted(args[4]))(*args)
    return (q, stats, _report(stats, schedule)) if report else (q, stats)


def evaluate_batch(keys, env: GridEnv, params, q, w, n_episodes: int, devices="all", *, normalize: bool = False,
                   lanes: Optional[int] = None, report: bool = False):
    """``evaluate`` for a batch of agents (``q`` with a leading agent axis, or shared): greedy
    rollouts measuring policy values (SPEC 6). ``lanes`` and ``report`` as in ``train_batch``
    (returns ``(stats, report)`` with ``report``)."""
    check_inputs(keys, env, None, batch=True)
    w = prepare_preference(env, w, normalize)
    check_run(env, w, n_episodes, None, None, params)
    _check_lanes(lanes)
    validation.check_bool("report", report)
    args = _batch_inputs(keys, env, params, w, jnp.asarray(q, jnp.float32), greedy_hyperparams())
    check_run(env, args[2], n_episodes, None, args[3][0])
    _, stats, schedule = _batched(env, n_episodes, _device_key(devices), lanes, False)(*args)
    return (stats, _report(stats, schedule)) if report else stats


def _device_key(devices):
    # Normalise so "all" and the matching count share one compiled program.
    return len(parallel.resolve_devices(devices))
