"""S-QL's step loop (paper Algorithm 1, lines 3-12): a batch of agents, each on its own table and
preference, stepped block by block.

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

``rollout_batch`` is the loop; ``rollout_one`` is one agent as a batch of one. A budgeted loop
(static ``budgeted``) also stops each agent at its step cap, mid-episode, and decays epsilon on
the run's step clock (SPEC 7's step budget; ``learners.budget``).
``immorl_jax.learners.sql`` runs it checked and jitted, ``immorl_jax.learners.rollouts`` inside
larger traced programs.
"""

from __future__ import annotations

from typing import Optional

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax.envs.base import GridEnv
from immorl_jax.learners.qtable import SQLHyperparams, as_float32, choose, epsilon_at, weights_of

BLOCK = 32


@struct.dataclass
class EpisodeStats:
    """Per-episode records of one agent (leading axis: episodes): the vector and scalarized
    returns S-QL reports per episode (SPEC 3).

    A rollout with a step cap (``SQLHyperparams.step_cap``) may end before its episode count:
    its rows past the last episode are zeros, and the episode the cap cut short, if any, is the
    row after the last finished one, ``finished`` False (its steps count, its return is not an
    episode's). Without a cap every row is a finished episode.
    """

    vector_return: chex.Array  # (n_episodes, M) float32 undiscounted vector return
    scalar_return: chex.Array  # (n_episodes,) float32 ``w . vector_return``
    length: chex.Array  # (n_episodes,) int32 steps
    finished: chex.Array  # (n_episodes,) bool: the row is an episode that ended (not cut short, nor unused)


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
    steps: chex.Array  # (L,) int32 steps the running agent has taken in this rollout


@struct.dataclass
class _Loop:
    """The batch's loop state: its lanes, and every agent's table and records."""

    lanes: _Lanes
    q: chex.Array  # (n, S, 4) or (n, S, 4, M)
    out_ret: chex.Array  # (n, n_episodes, M)
    out_len: chex.Array  # (n, n_episodes)
    out_fin: chex.Array  # (n, n_episodes) bool: a finished episode (budgeted loops; else None)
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
    episodes: Optional[chex.Array] = None  # (n,) int32 each agent's episode count (counted loops; else the static one)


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


def _target(lanes: _Lanes, agents: _Agents, n_episodes: int, refill: bool):
    """The episodes each lane's agent runs: the static ``n_episodes``, or in a counted loop the
    agent's own traced count (at most ``n_episodes``, its records' rows)."""
    if agents.episodes is None:
        return n_episodes
    return _rows(agents.episodes, lanes.agent if refill else None)


def _finished(lanes: _Lanes, agents: _Agents, n_episodes: int, refill: bool, budgeted: bool) -> chex.Array:
    """(L,) bool: the lane's agent has run its episodes, or (``budgeted``) reached its step cap."""
    done = lanes.episode >= _target(lanes, agents, n_episodes, refill)
    if not budgeted:
        return done
    return done | (lanes.steps >= _rows(agents.hp.step_cap, lanes.agent if refill else None))


def _block(loop: _Loop, env: GridEnv, agents: _Agents, n_episodes: int, shared: bool, refill: bool,
           budgeted: bool) -> _Loop:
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
    target = _target(lanes, agents, n_episodes, refill)  # a lane's agent is the same all block

    def act(q_s, w_, hp_, steps, word, u_env, state, p_, t_):
        u_explore, a_random, u_tie = _agent_draws(word, env.n_actions)
        epsilon = epsilon_at(hp_, steps) if budgeted else hp_.epsilon
        a = jnp.where(u_explore < epsilon, a_random, choose(q_s, w_, u_tie))
        return (a, u_tie) + tuple(env.step_from_uniforms(u_env, state, a, p_, t_))

    def td_of(q_s, q_n, a, u_tie, w_, hp_, r, terminated):
        # Algorithm 1, line 10; no bootstrap past a terminal state.
        keep = hp_.gamma * (1.0 - terminated.astype(jnp.float32))
        if vector_q:
            return r + keep * q_n[choose(q_n, w_, u_tie)] - q_s[a]
        return jnp.dot(weights_of(w_), r) + keep * jnp.max(q_n) - q_s[a]

    def one_step(carry, words):
        lanes, q = carry
        active = lanes.episode < target
        if budgeted:
            active = active & (lanes.steps < hp.step_cap)
        u_env = _to_unit(words[:, 1 : 1 + n_step_u], 24)
        u_reset = _to_unit(words[:, 1 + n_step_u :], 24)
        q_s = row(q, lanes.s)  # one gather serves the action choice and the update
        a, u_tie, obs, nstate, r, terminated, truncated = jax.vmap(act, in_axes=(0, 0, 0, 0, 0, 0, 0) + axes[:2])(
            q_s, w, hp, lanes.steps, words[:, 0], u_env, lanes.state, p, t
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
        written = done & active
        steps = lanes.steps
        if budgeted:
            steps = steps + active.astype(jnp.int32)
            # The step cap cuts the running episode short: its row is written, not finished.
            written = written | (active & ~done & (steps >= hp.step_cap))
        # Where this step's finished (or cut) episode goes (out of range, i.e. dropped, if none).
        slot = jnp.where(written, lanes.episode, n_episodes)
        # Auto-reset: the next episode starts from a fresh state.
        obs_r, state_r = jax.vmap(env.reset_from_uniforms, in_axes=(0, axes[0]))(u_reset, p)
        lanes = lanes.replace(
            state=_where_rows(done, state_r, nstate),
            s=jnp.where(done, jax.vmap(env.state_index)(obs_r), s_next),
            episode=lanes.episode + (done & active).astype(jnp.int32),
            ret=jnp.where(done[:, None], 0.0, ret),
            length=jnp.where(done, 0, length),
            steps=steps,
        )
        return (lanes, q), (slot, ret, length, done if budgeted else None)

    key, sub = jax.vmap(jax.random.split, out_axes=1)(lanes.key)
    words = jax.vmap(lambda k: jax.random.bits(k, (BLOCK, _words_per_step(env)), dtype=jnp.uint32))(sub)
    (lanes, q), (slot, ret, length, done) = jax.lax.scan(
        one_step, (lanes.replace(key=key), loop.q), jnp.swapaxes(words, 0, 1)
    )
    # The block's finished episodes are written with one scatter rather than one per step.
    who = (lanes.agent if refill else jnp.arange(n))[None, :]
    loop = loop.replace(
        lanes=lanes,
        q=q,
        out_ret=loop.out_ret.at[who, slot].set(ret, mode="drop"),
        out_len=loop.out_len.at[who, slot].set(length, mode="drop"),
        out_fin=loop.out_fin.at[who, slot].set(done, mode="drop") if budgeted else None,
        blocks=loop.blocks + 1,
    )
    return _refill(loop, env, agents, n_episodes, shared, budgeted) if refill else loop


def _refill(loop: _Loop, env: GridEnv, agents: _Agents, n_episodes: int, shared: bool, budgeted: bool) -> _Loop:
    """Lanes whose agent has finished take the next waiting agents, in order, at a block's end.

    An agent starts at a block boundary and draws its own stream block by block, so its steps
    are those it would take in a lane of its own.
    """
    n = agents.keys.shape[0]
    lanes = loop.lanes
    free = _finished(lanes, agents, n_episodes, True, budgeted) & (lanes.agent < n)
    rank = jnp.cumsum(free.astype(jnp.int32)) - 1
    agent = jnp.where(free, jnp.minimum(loop.waiting + rank, n), lanes.agent)
    started = free & (agent < n)
    (p, _, _, _), axes = _lane_inputs(agents, agent, shared)
    key, state, s = jax.vmap(lambda k, p_: _start(k, env, p_), in_axes=(0, axes[0]))(_rows(agents.keys, agent), p)
    fresh = lanes.replace(
        agent=agent, key=key, state=state, s=s, episode=jnp.zeros_like(lanes.episode),
        ret=jnp.zeros_like(lanes.ret), length=jnp.zeros_like(lanes.length), steps=jnp.zeros_like(lanes.steps),
    )
    lanes = _where_rows(started, fresh, lanes.replace(agent=agent))
    return loop.replace(lanes=lanes, waiting=jnp.minimum(loop.waiting + jnp.sum(free), n))


# Lanes per device: a batch of more agents than this runs them through this many lanes, a lane
# taking the next waiting agent when its own finishes (see ``rollout_batch``). The value is
# chosen by ``benchmarks/sql_speed.py``.
LANES = 128


def lane_count(n_agents: int, lanes: Optional[int] = None) -> int:
    """The lanes a batch of ``n_agents`` (one device's rows) runs: ``lanes`` (default
    ``LANES``), at most one per agent."""
    return min(n_agents, LANES if lanes is None else lanes)


def rollout_batch(keys, env: GridEnv, params, w, q, hp, n_episodes: int, shared: bool = False,
                   lanes: int | None = None, budgeted: bool = False, episodes=None):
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

    ``budgeted`` (static): the loop reads ``hp.step_cap`` and the epsilon schedule
    (``qtable.epsilon_at``); without it they are not traced at all, so a loop on the episode
    budget pays nothing for them (``qtable.is_budgeted`` says which a concrete ``hp`` needs).

    ``episodes`` (a counted loop): each agent's own episode count, an (n,) traced int32 of at most
    ``n_episodes``, which is then the records' rows; rows past an agent's count stay zeros. So
    one traced loop serves segments of different lengths (``learners.engine``).
    """
    n = keys.shape[0]
    n_lanes = lane_count(n, lanes)
    refill = n_lanes < n
    # every field one row per agent (a default left as a Python number is shared)
    hp = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)[1:] if jnp.ndim(x) else (n,)),
                                as_float32(hp))
    tables = env.tables(params) if shared else jax.vmap(env.tables)(params)
    if episodes is not None:
        episodes = jnp.broadcast_to(jnp.asarray(episodes, jnp.int32), (n,))
    agents = _Agents(keys=keys, params=params, tables=tables, w=w, hp=hp, episodes=episodes)
    first = jnp.arange(n_lanes)
    key, state, s = jax.vmap(lambda k, p_: _start(k, env, p_), in_axes=(0, None if shared else 0))(
        keys[:n_lanes], params if shared else _rows(params, first)
    )
    m = env.n_objectives
    loop = _Loop(
        lanes=_Lanes(
            agent=first.astype(jnp.int32), key=key, state=state, s=s, episode=jnp.zeros((n_lanes,), jnp.int32),
            ret=jnp.zeros((n_lanes, m), jnp.float32), length=jnp.zeros((n_lanes,), jnp.int32),
            steps=jnp.zeros((n_lanes,), jnp.int32),
        ),
        q=q,
        out_ret=jnp.zeros((n, n_episodes, m), jnp.float32),
        out_len=jnp.zeros((n, n_episodes), jnp.int32),
        out_fin=jnp.zeros((n, n_episodes), bool) if budgeted else None,
        waiting=jnp.int32(n_lanes),
        blocks=jnp.int32(0),
    )
    loop = jax.lax.while_loop(
        lambda c: jnp.any(~_finished(c.lanes, agents, n_episodes, refill, budgeted) & (c.lanes.agent < n)),
        lambda c: _block(c, env, agents, n_episodes, shared, refill, budgeted),
        loop,
    )
    w_vec = weights_of(w)
    stats = EpisodeStats(
        vector_return=loop.out_ret, scalar_return=jnp.einsum("nem,nm->ne", loop.out_ret, w_vec), length=loop.out_len,
        # without a budget every row is an episode that ended (the loop ran them all)
        finished=loop.out_fin if budgeted else _counted_rows(n, n_episodes, episodes),
    )
    return loop.q, stats, loop.blocks


def _counted_rows(n: int, n_episodes: int, episodes) -> chex.Array:
    """(n, n_episodes) bool: the rows that hold an episode of an unbudgeted loop: every row, or in
    a counted loop each agent's first ``episodes`` rows."""
    if episodes is None:
        return jnp.ones((n, n_episodes), bool)
    return jnp.arange(n_episodes)[None, :] < episodes[:, None]


def rollout_one(key, env: GridEnv, params, w, q, hp: SQLHyperparams, n_episodes: int, budgeted: bool = False,
                episodes=None):
    """One agent's loop: ``train``, and ``evaluate`` with alpha = epsilon = 0 (a batch of one);
    ``episodes``: its traced episode count (a counted loop, ``rollout_batch``)."""
    one = lambda x: x[None]  # noqa: E731
    q, stats, _ = rollout_batch(
        one(key), env, params, jax.tree_util.tree_map(one, w), one(q), jax.tree_util.tree_map(one, as_float32(hp)),
        n_episodes, shared=True, budgeted=budgeted, episodes=None if episodes is None else one(episodes),
    )
    return q[0], jax.tree_util.tree_map(lambda x: x[0], stats)
