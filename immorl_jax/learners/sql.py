"""Scalarized tabular Q-learning, S-QL (paper Algorithm 1; SPEC section 3).

One agent, one preference ``w``: epsilon-greedy tabular Q-learning on the scalarized reward
``rho = w . r`` (Algorithm 1, line 9), from an initial Q-table (zeros, or a bootstrapped policy
as RFPB hands over, Algorithm 2 line 20). The loop is written for a batch of
agents (one agent is a batch of one); ``train_batch`` shards the batch over the host's devices,
and ``make_rollout`` gives a per-agent function that callers ``vmap`` over seeds, preferences
and layouts.

How the loop is built, and why (the timings behind each choice are in ``benchmarks/README.md``):

- one step-level ``while_loop`` with auto-reset rather than a loop of episodes: under ``vmap``
  an episode loop waits each episode for the slowest agent, a step loop does not;
- the randomness of a block of ``BLOCK`` steps (exploration, tie-breaks, the env's own draws) is
  drawn with one ``jax.random.bits`` call, one ``uint32`` per agent decision and per env draw,
  and the env is stepped with ``step_from_uniforms``: a ``jax.random`` call per step, or six
  float draws per step, cost several times more on a CPU;
- the layout is turned into lookup tables once per rollout (``env.tables``);
- lanes: a batch of more agents than ``LANES`` steps ``LANES`` of them at a time, every
  agent's table in one ``(agents, states, 4)`` array and each lane holding an index into it; a
  lane whose agent has finished takes the next waiting agent at the end of a block, so the
  batch's time follows its agents' mean run length rather than its longest (on RG, where run
  lengths vary widely, lanes otherwise sit idle most of the time). An agent starts at a block
  boundary and draws its own stream, so its numbers are those of a lane of its own;
- a finished agent with no successor keeps stepping until the batch is done, but its updates
  are multiplied by zero and its records dropped, so no full-table ``select`` is paid.

Greedy actions break ties uniformly at random (a zero Q-table must not always pick "up").
Termination stops bootstrapping; truncation at ``max_steps`` does not (the state was not
terminal). ``q_kind="vector"`` keeps a states x actions x objectives table and acts greedily on
``w . Q(s, a)`` (same behaviour for a fixed ``w``, but it knows each policy's vector value).
"""

from __future__ import annotations

import fractions
import functools
from typing import Optional

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import choices, host, parallel, validation
from immorl_jax.envs import base as envs_base
from immorl_jax.envs.base import GridEnv

BLOCK = 32
Q_KINDS = ("scalar", "vector")
Q_INITS = ("zeros", "optimistic")


@struct.dataclass
class SQLHyperparams:
    """Traced S-QL hyperparameters (vmap over a stacked instance to sweep them).

    Defaults from SPEC section 3 (the paper leaves gamma unspecified).
    """

    alpha: chex.Array = 0.1  # learning rate
    epsilon: chex.Array = 0.1  # exploration rate of epsilon-greedy
    gamma: chex.Array = 0.99  # discount


@struct.dataclass
class EpisodeStats:
    """Per-episode records of one agent (leading axis: episodes): the vector and scalarized
    returns S-QL reports per episode (SPEC 3)."""

    vector_return: chex.Array  # (n_episodes, M) float32 undiscounted vector return
    scalar_return: chex.Array  # (n_episodes,) float32 ``w . vector_return``
    length: chex.Array  # (n_episodes,) int32 steps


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


def _words_per_step(env: GridEnv) -> int:
    # one word for the agent (explore, random action, tie-break), one per env uniform
    return 1 + env.n_step_uniforms + env.n_reset_uniforms


def _to_unit(bits: chex.Array, n_bits: int) -> chex.Array:
    """The top ``n_bits`` of uint32 ``bits`` as a float32 in [0, 1)."""
    return (bits >> (32 - n_bits)).astype(jnp.float32) * (1.0 / (1 << n_bits))


ACTION_BITS = 2  # bits of the step's random word that pick the random action


def check_actions(env: GridEnv) -> None:
    """S-QL draws its random action from ``ACTION_BITS`` bits, exactly uniform for 1, 2 or 4
    actions; another count is refused rather than drawn with a bias."""
    if env.n_actions not in (1, 2, 4):
        raise ValueError(
            f"env.n_actions must be 1, 2 or 4 for S-QL's random-action draw ({ACTION_BITS} random bits), "
            f"got {env.n_actions} for env {env.name!r}"
        )


def _agent_draws(word: chex.Array, n_actions: int):
    """Splits one random uint32 into (explore uniform, random action, tie-break uniform).

    Bits 31..16 give the exploration draw (epsilon resolved to 2**-16), bits 15..14 the random
    action (exactly uniform over 4, or over 2 or 1 by masking), bits 13..0 the tie-break
    (2**-14). One word per step instead of six floats: the generator's cost is most of a step
    on a CPU.
    """
    explore = _to_unit(word, 16)
    action = ((word >> 14) & (n_actions - 1)).astype(jnp.int32)
    tie = (word & 0x3FFF).astype(jnp.float32) * (1.0 / (1 << 14))
    return explore, action, tie


@struct.dataclass
class _Lanes:
    """The loop state of a batch's lanes: one row per lane, each running one agent at a time."""

    agent: chex.Array  # (L,) int32: the agent a lane runs; n (none) once no agent is left
    key: chex.PRNGKey  # (L,) the running agent's random stream
    state: object  # (L, ...) the env's state dataclass
    s: chex.Array  # (L,) int32 tabular state
    episode: chex.Array  # (L,) int32 episodes the agent has finished
    ret: chex.Array  # (L, M) return of the running episode
    length: chex.Array  # (L,) int32 steps of the running episode


@struct.dataclass
class _Loop:
    """The batch's loop state: its lanes, and every agent's table and records."""

    lanes: _Lanes
    q: chex.Array  # (n, S, 4) or (n, S, 4, M)
    out_ret: chex.Array  # (n, n_episodes, M)
    out_len: chex.Array  # (n, n_episodes)
    waiting: chex.Array  # () int32: the first agent no lane has taken yet
    blocks: chex.Array  # () int32: blocks run


@struct.dataclass
class _Agents:
    """A batch's inputs, one row per agent (``params`` and ``tables`` shared when ``shared``)."""

    keys: chex.PRNGKey
    params: object
    tables: object
    w: object
    hp: SQLHyperparams


def _start(key, env: GridEnv, params):
    """An agent's first state and stream (Algorithm 1, line 3)."""
    obs, state = env.reset(jax.random.fold_in(key, 0), params)
    return jax.random.fold_in(key, 1), state, env.state_index(obs)


def _per_row(x, like):
    """(L,) ``x`` shaped to broadcast against ``like`` (L, ...)."""
    return x.reshape(x.shape + (1,) * (like.ndim - 1))


def _where_rows(mask, a, b):
    """``a`` where the (L,) ``mask`` holds, else ``b``, leaf by leaf (rows of any rank)."""
    return jax.tree_util.tree_map(lambda a_, b_: jnp.where(_per_row(mask, a_), a_, b_), a, b)


def _rows(tree, index):
    """Row ``index`` (an (L,) array, clamped) of every leaf of ``tree``; ``index=None``: all rows."""
    if index is None:
        return tree
    n = jax.tree_util.tree_leaves(tree)[0].shape[0]
    i = jnp.minimum(index, n - 1)
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def _lane_inputs(agents: _Agents, index, shared: bool):
    """Each lane's agent's inputs (params, tables, w, hp); ``in_axes`` for ``vmap`` over lanes."""
    p, t = (agents.params, agents.tables) if shared else _rows((agents.params, agents.tables), index)
    return (p, t, _rows(agents.w, index), _rows(agents.hp, index)), (None if shared else 0, None if shared else 0, 0, 0)


def _block(loop: _Loop, env: GridEnv, agents: _Agents, n_episodes: int, shared: bool, refill: bool) -> _Loop:
    """``BLOCK`` steps of every lane, with one draw of random bits per lane for all of them.

    Written at the batch level: every lane's Q row is gathered from, and its update scattered
    into, the one ``(n, S, 4)`` table array, indexed by the lane's agent (``refill``) or by the
    lane itself (one lane per agent). The per-agent arithmetic is the same either way.
    """
    n = agents.keys.shape[0]
    lanes = loop.lanes
    index = lanes.agent if refill else None
    (p, t, w, hp), axes = _lane_inputs(agents, index, shared)
    if refill:
        held = jnp.minimum(lanes.agent, n - 1)  # a lane without an agent reads the last one's rows
        row = lambda x, s: x[held, s]  # noqa: E731
    else:
        row = jax.vmap(lambda x, s: x[s])
    n_step_u = env.n_step_uniforms
    vector_q = loop.q.ndim == 4

    def act(q_s, w_, hp_, word, u_env, state, p_, t_):
        u_explore, a_random, u_tie = _agent_draws(word, env.n_actions)
        a = jnp.where(u_explore < hp_.epsilon, a_random, choose(q_s, w_, u_tie))
        return (a, u_tie) + tuple(env.step_from_uniforms(u_env, state, a, p_, t_))

    def td_of(q_s, q_n, a, u_tie, w_, hp_, r, terminated):
        # Algorithm 1, line 10; no bootstrap past a terminal state.
        keep = hp_.gamma * (1.0 - terminated.astype(jnp.float32))
        if vector_q:
            return r + keep * q_n[choose(q_n, w_, u_tie)] - q_s[a]
        return jnp.dot(weights_of(w_), r) + keep * jnp.max(q_n) - q_s[a]

    def one_step(carry, words):
        lanes, q = carry
        active = lanes.episode < n_episodes
        u_env = _to_unit(words[:, 1 : 1 + n_step_u], 24)
        u_reset = _to_unit(words[:, 1 + n_step_u :], 24)
        q_s = row(q, lanes.s)  # one gather serves the action choice and the update
        a, u_tie, obs, nstate, r, terminated, truncated = jax.vmap(act, in_axes=(0, 0, 0, 0, 0, 0) + axes[:2])(
            q_s, w, hp, words[:, 0], u_env, lanes.state, p, t
        )
        s_next = jax.vmap(env.state_index)(obs)
        td = jax.vmap(td_of)(q_s, row(q, s_next), a, u_tie, w, hp, r, terminated)
        # A finished agent's update is multiplied by zero rather than selected away (no table
        # copy); a lane without an agent (index n) writes nowhere.
        upd = _per_row(hp.alpha, td) * td * _per_row(active, td)  # vector tables: per objective
        if refill:
            q = q.at[lanes.agent, lanes.s, a].add(upd, mode="drop")
        else:
            q = q.at[jnp.arange(n), lanes.s, a].add(upd)
        ret = lanes.ret + r
        length = lanes.length + 1
        done = terminated | truncated
        # Where this step's finished episode goes (out of range, i.e. dropped, if none).
        slot = jnp.where(done & active, lanes.episode, n_episodes)
        # Auto-reset: the next episode starts from a fresh state.
        obs_r, state_r = jax.vmap(env.reset_from_uniforms, in_axes=(0, axes[0]))(u_reset, p)
        lanes = lanes.replace(
            state=_where_rows(done, state_r, nstate),
            s=jnp.where(done, jax.vmap(env.state_index)(obs_r), s_next),
            episode=lanes.episode + (done & active).astype(jnp.int32),
            ret=jnp.where(done[:, None], 0.0, ret),
            length=jnp.where(done, 0, length),
        )
        return (lanes, q), (slot, ret, length)

    key, sub = jax.vmap(jax.random.split, out_axes=1)(lanes.key)
    words = jax.vmap(lambda k: jax.random.bits(k, (BLOCK, _words_per_step(env)), dtype=jnp.uint32))(sub)
    (lanes, q), (slot, ret, length) = jax.lax.scan(
        one_step, (lanes.replace(key=key), loop.q), jnp.swapaxes(words, 0, 1)
    )
    # The block's finished episodes are written with one scatter rather than one per step.
    who = (lanes.agent if refill else jnp.arange(n))[None, :]
    loop = loop.replace(
        lanes=lanes,
        q=q,
        out_ret=loop.out_ret.at[who, slot].set(ret, mode="drop"),
        out_len=loop.out_len.at[who, slot].set(length, mode="drop"),
        blocks=loop.blocks + 1,
    )
    return _refill(loop, env, agents, n_episodes, shared) if refill else loop


def _refill(loop: _Loop, env: GridEnv, agents: _Agents, n_episodes: int, shared: bool) -> _Loop:
    """Lanes whose agent has finished take the next waiting agents, in order, at a block's end.

    An agent starts at a block boundary and draws its own stream block by block, so its steps
    are those it would take in a lane of its own.
    """
    n = agents.keys.shape[0]
    lanes = loop.lanes
    free = (lanes.episode >= n_episodes) & (lanes.agent < n)
    rank = jnp.cumsum(free.astype(jnp.int32)) - 1
    agent = jnp.where(free, jnp.minimum(loop.waiting + rank, n), lanes.agent)
    started = free & (agent < n)
    (p, _, _, _), axes = _lane_inputs(agents, agent, shared)
    key, state, s = jax.vmap(lambda k, p_: _start(k, env, p_), in_axes=(0, axes[0]))(_rows(agents.keys, agent), p)
    fresh = lanes.replace(
        agent=agent, key=key, state=state, s=s, episode=jnp.zeros_like(lanes.episode),
        ret=jnp.zeros_like(lanes.ret), length=jnp.zeros_like(lanes.length),
    )
    lanes = _where_rows(started, fresh, lanes.replace(agent=agent))
    return loop.replace(lanes=lanes, waiting=jnp.minimum(loop.waiting + jnp.sum(free), n))


# Lanes per device: a batch of more agents than this runs them through this many lanes, a lane
# taking the next waiting agent when its own finishes (see ``_rollout_batch``). The value is
# chosen by ``benchmarks/sql_speed.py``.
LANES = 128


def lane_count(n_agents: int, lanes: Optional[int] = None) -> int:
    """The lanes a batch of ``n_agents`` (one device's rows) runs: ``lanes`` (default
    ``LANES``), at most one per agent."""
    return min(n_agents, LANES if lanes is None else lanes)


def _rollout_batch(keys, env: GridEnv, params, w, q, hp, n_episodes: int, shared: bool = False,
                   lanes: int | None = None):
    """S-QL for a batch of agents (``keys``, ``w``, ``q``, ``hp`` with a leading agent axis;
    ``params`` too unless ``shared``). Returns ``(q, stats, blocks)``.

    The loop over blocks is written at the batch level, with "any lane still running" as its
    condition, rather than as ``vmap`` of a per-agent loop: a ``vmap``-ed ``while_loop`` selects
    its whole carry (the Q-tables and per-episode records) between old and new values after
    every iteration, which cost more than the steps themselves.

    Lanes: with more agents than ``lanes`` (default ``LANES``), ``lanes`` rows step at a time
    and a lane whose agent has finished its episodes takes the next waiting agent, so the
    batch's time follows its agents' mean length, not its slowest. Each agent draws its own
    stream block by block, so its numbers are the same with or without lanes (tested).
    """
    n = keys.shape[0]
    n_lanes = lane_count(n, lanes)
    refill = n_lanes < n
    tables = env.tables(params) if shared else jax.vmap(env.tables)(params)
    agents = _Agents(keys=keys, params=params, tables=tables, w=w, hp=hp)
    first = jnp.arange(n_lanes)
    key, state, s = jax.vmap(lambda k, p_: _start(k, env, p_), in_axes=(0, None if shared else 0))(
        keys[:n_lanes], params if shared else _rows(params, first)
    )
    m = env.n_objectives
    loop = _Loop(
        lanes=_Lanes(
            agent=first.astype(jnp.int32), key=key, state=state, s=s, episode=jnp.zeros((n_lanes,), jnp.int32),
            ret=jnp.zeros((n_lanes, m), jnp.float32), length=jnp.zeros((n_lanes,), jnp.int32),
        ),
        q=q,
        out_ret=jnp.zeros((n, n_episodes, m), jnp.float32),
        out_len=jnp.zeros((n, n_episodes), jnp.int32),
        waiting=jnp.int32(n_lanes),
        blocks=jnp.int32(0),
    )
    loop = jax.lax.while_loop(
        lambda c: jnp.any((c.lanes.episode < n_episodes) & (c.lanes.agent < n)),
        lambda c: _block(c, env, agents, n_episodes, shared, refill),
        loop,
    )
    w_vec = weights_of(w)
    stats = EpisodeStats(
        vector_return=loop.out_ret, scalar_return=jnp.einsum("nem,nm->ne", loop.out_ret, w_vec), length=loop.out_len
    )
    return loop.q, stats, loop.blocks


def _rollout(key, env: GridEnv, params, w, q, hp: SQLHyperparams, n_episodes: int):
    """One agent's loop: ``train``, and ``evaluate`` with alpha = epsilon = 0 (a batch of one)."""
    one = lambda x: x[None]  # noqa: E731
    q, stats, _ = _rollout_batch(
        one(key), env, params, jax.tree_util.tree_map(one, w), one(q), jax.tree_util.tree_map(one, hp),
        n_episodes, shared=True,
    )
    return q[0], jax.tree_util.tree_map(lambda x: x[0], stats)


def check_hyperparams(hp: SQLHyperparams) -> None:
    """alpha, epsilon and gamma in [0, 1] (scalars, or arrays of a sweep); tracers pass."""
    if not isinstance(hp, SQLHyperparams):
        raise ValueError(f"hp must be an SQLHyperparams, got {type(hp).__name__}")
    for name in ("alpha", "epsilon", "gamma"):
        validation.check_unit_interval(name, getattr(hp, name))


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


@functools.partial(jax.jit, static_argnames=("env", "n_episodes"))
def _rollout_compiled(key, env, params, w, q, hp, n_episodes):
    return _rollout(key, env, params, w, q, hp, n_episodes)


def rollout(key, env, params, w, q, hp, n_episodes):
    """One agent's S-QL loop (Algorithm 1), jitted, unchecked: ``train``'s and ``evaluate``'s
    body. Returns ``(q, stats)``."""
    with host.rng_mode():  # the same random streams as the batched programs
        return _rollout_compiled(key, env, params, w, q, hp, n_episodes)


def as_float32(hp: SQLHyperparams) -> SQLHyperparams:
    """``hp`` as float32 arrays: Python floats would trace as weak types and compile apart
    from float32 arrays."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), hp)


def greedy_hyperparams(hp: SQLHyperparams = SQLHyperparams()) -> SQLHyperparams:
    """``hp`` with learning and exploration off (traced zeros), for the greedy rollouts that
    measure a policy's value (SPEC 6, SPEC 7's zero-shot): evaluation is the same program as
    training, so training and evaluating a configuration share one compilation."""
    hp = as_float32(hp)
    return hp.replace(alpha=jnp.zeros_like(hp.alpha), epsilon=jnp.zeros_like(hp.epsilon))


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
def _batched(env: GridEnv, n_episodes: int, devices, lanes):
    def batch(keys, params, w, q, hp):
        n = keys.shape[0]  # this device's rows
        q, stats, blocks = _rollout_batch(keys, env, params, w, q, hp, n_episodes, lanes=lanes)
        # Per row, its slice's (blocks run, lanes, rows): what ``LaneReport`` counts.
        schedule = jnp.stack([blocks, jnp.int32(lane_count(n, lanes)), jnp.int32(n)])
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
    hp = SQLHyperparams(
        **{f: _lead(f, jnp.asarray(getattr(hp, f), jnp.float32), n, 0) for f in ("alpha", "epsilon", "gamma")}
    )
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
    q, stats, schedule = _batched(env, n_episodes, _device_key(devices), lanes)(*args)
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
    _, stats, schedule = _batched(env, n_episodes, _device_key(devices), lanes)(*args)
    return (stats, _report(stats, schedule)) if report else stats


def _device_key(devices):
    # Normalise so "all" and the matching count share one compiled program.
    return len(parallel.resolve_devices(devices))


# ------------------------------------------------------------------------ inside larger programs
@functools.lru_cache(maxsize=None)
def make_rollout(env: GridEnv, n_episodes: int):
    """``rollout(key, params, w, q, hp) -> (q, stats)``, S-QL (Algorithm 1) for use inside a
    traced program.

    The unchecked, unjitted S-QL loop of one agent (``train``'s body, evaluation with
    ``greedy_hyperparams``), for callers that run S-QL as one stage of a bigger traced
    program (the IM-MORL proposal loop, OLS, the test protocol). Under ``vmap`` it does not
    become a ``vmap``-ed ``while_loop`` (which re-selects the whole carry, Q-tables included,
    between old and new values at every iteration) but the batch-level loop of ``train_batch``,
    through ``jax.custom_batching.custom_vmap``. Results are the same either way (tested).
    """

    @jax.custom_batching.custom_vmap
    def rollout(key, params, w, q, hp):
        return _rollout(key, env, params, w, q, hp, n_episodes)

    @rollout.def_vmap
    def _rule(axis_size, in_batched, key, params, w, q, hp):
        def lead(x, batched):
            return x if batched else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x))

        # A layout shared by the batch stays unbatched: its tables are built once.
        shared = not any(jax.tree_util.tree_leaves(in_batched[1]))
        key, w, q, hp = (
            jax.tree_util.tree_map(lead, arg, flags)
            for arg, flags in zip((key, w, q, hp), in_batched[:1] + in_batched[2:])
        )
        if not shared:
            params = jax.tree_util.tree_map(lead, params, in_batched[1])
        out = _rollout_batch(key, env, params, w, q, hp, n_episodes, shared=shared)[:2]
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return rollout


@functools.lru_cache(maxsize=None)
def make_rollouts(env: GridEnv, n_episodes: int):
    """``rollouts(keys, params, w, q, hp) -> (q, stats)``: ``make_rollout`` for a batch of
    agents on one layout, e.g. the policies of a set measured at once (``baselines.gpi``).

    ``keys``, ``w`` and ``q`` carry a leading agent axis; ``params`` and ``hp`` are the batch's.
    Under ``vmap`` (over seeds) the seeds' agents join one batch-level loop, agents x seeds
    rows, as ``make_rollout``'s agents do, instead of a ``vmap``-ed loop of loops.
    """

    def per_agent(x, n):
        return jnp.broadcast_to(x, (n,) + jnp.shape(x))

    @jax.custom_batching.custom_vmap
    def rollouts(keys, params, w, q, hp):
        n = keys.shape[0]
        hp = jax.tree_util.tree_map(lambda x: per_agent(x, n), hp)
        return _rollout_batch(keys, env, params, w, q, hp, n_episodes, shared=True)[:2]

    @rollouts.def_vmap
    def _rule(axis_size, in_batched, keys, params, w, q, hp):
        def lead(x, batched):
            return x if batched else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x))

        keys, w, q = (lead(x, b) for x, b in zip((keys, w, q), (in_batched[0], in_batched[2], in_batched[3])))
        n = keys.shape[1]
        flat = lambda x: x.reshape((axis_size * n,) + x.shape[2:])  # noqa: E731  (seed, agent) -> row
        hp = jax.tree_util.tree_map(lambda x, b: flat(per_agent(lead(x, b), n).swapaxes(0, 1)), hp, in_batched[4])
        shared = not any(jax.tree_util.tree_leaves(in_batched[1]))
        if not shared:  # each seed's layout, repeated for its agents
            params = jax.tree_util.tree_map(lambda x, b: flat(per_agent(lead(x, b), n).swapaxes(0, 1)),
                                            params, in_batched[1])
        q_out, stats = _rollout_batch(flat(keys), env, params, flat(w), flat(q), hp, n_episodes, shared=shared)[:2]
        unflat = lambda x: x.reshape((axis_size, n) + x.shape[1:])  # noqa: E731
        out = (unflat(q_out), jax.tree_util.tree_map(unflat, stats))
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return rollouts
