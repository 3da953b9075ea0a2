"""Scalarized tabular Q-learning, S-QL (paper Algorithm 1; SPEC section 3).

One agent, one preference ``w``: epsilon-greedy tabular Q-learning on the scalarized reward
``rho = w . r`` (Algorithm 1, line 9), from an initial Q-table (zeros, or a bootstrapped policy
as RFPB hands over, Algorithm 2 line 20). Everything here is written for one agent; callers
``vmap`` over seeds, preferences and layouts (``train_batch`` does it for seeds and shards the
batch over the host's devices).

How the loop is built, and why (measured on a 2-core CPU, see ``benchmarks/README.md``):

- one step-level ``while_loop`` with auto-reset rather than a loop of episodes: under ``vmap``
  an episode loop waits each episode for the slowest agent, a step loop does not;
- the randomness of a block of ``BLOCK`` steps (exploration, tie-breaks, the env's own draws) is
  drawn with one ``jax.random.bits`` call, one ``uint32`` per agent decision and per env draw,
  and the env is stepped with ``step_from_uniforms``: a ``jax.random`` call per step, or six
  float draws per step, cost several times more on a CPU;
- the layout is turned into lookup tables once per rollout (``env.tables``);
- a finished agent keeps stepping (``vmap`` runs the loop until every agent is done) but its
  updates are multiplied by zero and its records dropped, so no full-table ``select`` is paid.

Greedy actions break ties uniformly at random (a zero Q-table must not always pick "up").
Termination stops bootstrapping; truncation at ``max_steps`` does not (the state was not
terminal). ``q_kind="vector"`` keeps a states x actions x objectives table and acts greedily on
``w . Q(s, a)`` (same behaviour for a fixed ``w``, but it knows each policy's vector value).
"""

from __future__ import annotations

import functools
from typing import Optional

import chex
import jax
import jax.numpy as jnp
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
    """Per-episode records of one agent (leading axis: episodes)."""

    vector_return: chex.Array  # (n_episodes, M) float32 undiscounted vector return
    scalar_return: chex.Array  # (n_episodes,) float32 ``w . vector_return``
    length: chex.Array  # (n_episodes,) int32 steps


def zero_q(env: GridEnv, q_kind: str = "scalar") -> chex.Array:
    """The arbitrary initial Q of Algorithm 1, line 2: zeros of the right shape."""
    shape = (env.n_states, env.n_actions) + ((env.n_objectives,) if q_kind == "vector" else ())
    return jnp.zeros(shape, jnp.float32)


def initial_q(env: GridEnv, q_kind: str, w, mode: str = "zeros", params=None) -> chex.Array:
    """The "arbitrary" initial Q of Algorithm 1 for preference ``w``.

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
    """(A,) scalarized action values of one state's Q row (scalar or vector table)."""
    return q_s if q_s.ndim == 1 else q_s @ w


def greedy_action(values: chex.Array, u: chex.Array) -> chex.Array:
    """argmax of ``values`` (A,), ties broken uniformly by one uniform ``u`` in [0, 1)."""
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
    """The greedy action of one state's Q row under preference ``w``, ties broken by ``u``.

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
class _Carry:
    """The loop state of one agent."""

    key: chex.PRNGKey
    q: chex.Array  # (S, 4) or (S, 4, M)
    state: object  # the env's state dataclass
    s: chex.Array  # () int32 tabular state
    episode: chex.Array  # () int32 episodes finished
    ret: chex.Array  # (M,) return of the running episode
    length: chex.Array  # () int32 steps of the running episode
    out_ret: chex.Array  # (n_episodes, M)
    out_len: chex.Array  # (n_episodes,)


def _init(key, env: GridEnv, params, q, n_episodes: int) -> _Carry:
    obs, state = env.reset(jax.random.fold_in(key, 0), params)
    m = env.n_objectives
    return _Carry(
        key=jax.random.fold_in(key, 1),
        q=q,
        state=state,
        s=env.state_index(obs),
        episode=jnp.int32(0),
        ret=jnp.zeros((m,), jnp.float32),
        length=jnp.int32(0),
        out_ret=jnp.zeros((n_episodes, m), jnp.float32),
        out_len=jnp.zeros((n_episodes,), jnp.int32),
    )


def _block(c: _Carry, env: GridEnv, params, tables, w, hp: SQLHyperparams, n_episodes: int):
    """``BLOCK`` steps of one agent, with one draw of random bits for all of them.

    ``tables`` is ``env.tables(params)``, built once per rollout: the layout does not change
    during one.
    """
    n_step_u = env.n_step_uniforms
    vector_q = c.q.ndim == 3

    def one_step(c: _Carry, words):
        active = c.episode < n_episodes
        u_explore, a_random, u_tie = _agent_draws(words[0], env.n_actions)
        u_env = _to_unit(words[1 : 1 + n_step_u], 24)
        u_reset = _to_unit(words[1 + n_step_u :], 24)

        q = c.q
        q_s = q[c.s]  # one gather serves the action choice and the update
        a_greedy = choose(q_s, w, u_tie)
        a = jnp.where(u_explore < hp.epsilon, a_random, a_greedy)
        obs, nstate, r, terminated, truncated = env.step_from_uniforms(
            u_env, c.state, a, params, tables
        )
        s_next = env.state_index(obs)

        # Algorithm 1, line 10; no bootstrap past a terminal state. A finished agent's
        # update is multiplied by zero rather than selected away (no table copy).
        keep = hp.gamma * (1.0 - terminated.astype(jnp.float32))
        if vector_q:
            a_next = choose(q[s_next], w, u_tie)
            td = r + keep * q[s_next, a_next] - q_s[a]
        else:
            td = jnp.dot(weights_of(w), r) + keep * jnp.max(q[s_next]) - q_s[a]
        q = q.at[c.s, a].add(hp.alpha * td * active)

        ret = c.ret + r
        length = c.length + 1
        done = terminated | truncated
        # Where this step's finished episode goes (out of range, i.e. dropped, if none).
        slot = jnp.where(done & active, c.episode, n_episodes)
        # Auto-reset: the next episode starts from a fresh state.
        obs_r, state_r = env.reset_from_uniforms(u_reset, params)
        c = _Carry(
            key=c.key,
            q=q,
            state=jax.tree_util.tree_map(lambda a_, b_: jnp.where(done, a_, b_), state_r, nstate),
            s=jnp.where(done, env.state_index(obs_r), s_next),
            episode=c.episode + (done & active).astype(jnp.int32),
            ret=jnp.where(done, 0.0, ret),
            length=jnp.where(done, 0, length),
            out_ret=c.out_ret,
            out_len=c.out_len,
        )
        return c, (slot, ret, length)

    key, sub = jax.random.split(c.key)
    words = jax.random.bits(sub, (BLOCK, _words_per_step(env)), dtype=jnp.uint32)
    c, (slot, ret, length) = jax.lax.scan(one_step, c.replace(key=key), words)
    # The block's finished episodes are written with one scatter rather than one per step.
    return c.replace(
        out_ret=c.out_ret.at[slot].set(ret, mode="drop"),
        out_len=c.out_len.at[slot].set(length, mode="drop"),
    )


def _finish(c: _Carry, w):
    stats = EpisodeStats(vector_return=c.out_ret, scalar_return=c.out_ret @ weights_of(w), length=c.out_len)
    return c.q, stats


def _rollout(key, env: GridEnv, params, w, q, hp: SQLHyperparams, n_episodes: int):
    """One agent's loop: ``train``, and ``evaluate`` with alpha = epsilon = 0."""
    tables = env.tables(params)
    c = jax.lax.while_loop(
        lambda c: c.episode < n_episodes,
        lambda c: _block(c, env, params, tables, w, hp, n_episodes),
        _init(key, env, params, q, n_episodes),
    )
    return _finish(c, w)


def _rollout_batch(keys, env: GridEnv, params, w, q, hp, n_episodes: int):
    """``_rollout`` for a batch (every argument with a leading agent axis).

    The loop over blocks is written at the batch level, with "any agent still running" as its
    condition, rather than as ``vmap`` of the per-agent loop: a ``vmap``-ed ``while_loop``
    selects its whole carry (the Q-tables and per-episode records) between old and new values
    after every iteration, which cost more than the steps themselves.
    """
    c = jax.vmap(lambda k, p, q_: _init(k, env, p, q_, n_episodes))(keys, params, q)
    tables = jax.vmap(env.tables)(params)
    block = jax.vmap(lambda c_, p, t, w_, h: _block(c_, env, p, t, w_, h, n_episodes))
    c = jax.lax.while_loop(
        lambda c: jnp.any(c.episode < n_episodes), lambda c: block(c, params, tables, w, hp), c
    )
    return jax.vmap(_finish)(c, w)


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
    with host.rng_mode():  # the same random streams as the batched programs
        return _rollout_compiled(key, env, params, w, q, hp, n_episodes)


def as_float32(hp: SQLHyperparams) -> SQLHyperparams:
    """``hp`` as float32 arrays: Python floats would trace as weak types and compile apart
    from float32 arrays."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), hp)


def greedy_hyperparams(hp: SQLHyperparams = SQLHyperparams()) -> SQLHyperparams:
    """``hp`` with learning and exploration off (traced zeros): evaluation is the same program
    as training, so training and evaluating a configuration share one compilation."""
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
def _batched(env: GridEnv, n_episodes: int, devices):
    def batch(keys, params, w, q, hp):
        return _rollout_batch(keys, env, params, w, q, hp, n_episodes)

    return parallel.sharded(batch, devices)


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
    caller's ``check_run`` then requires it to sum to 1)."""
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
):
    """``train`` for a batch of agents in one compiled program, sharded over ``devices``.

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

    Returns:
        ``(q, stats)`` with a leading agent axis.
    """
    check_inputs(keys, env, None, batch=True)
    validation.check_choice("q_kind", q_kind, Q_KINDS)
    w = prepare_preference(env, w, normalize)
    check_run(env, w, n_episodes, hp, None, params)
    q = zero_q(env, q_kind) if q_init is None else jnp.asarray(q_init, jnp.float32)
    args = _batch_inputs(keys, env, params, w, q, hp)
    check_run(env, args[2], n_episodes, None, args[3][0])
    return _batched(env, n_episodes, _device_key(devices))(*args)


def evaluate_batch(keys, env: GridEnv, params, q, w, n_episodes: int, devices="all", *, normalize: bool = False):
    """``evaluate`` for a batch of agents (``q`` with a leading agent axis, or shared)."""
    check_inputs(keys, env, None, batch=True)
    w = prepare_preference(env, w, normalize)
    check_run(env, w, n_episodes, None, None, params)
    args = _batch_inputs(keys, env, params, w, jnp.asarray(q, jnp.float32), greedy_hyperparams())
    check_run(env, args[2], n_episodes, None, args[3][0])
    return _batched(env, n_episodes, _device_key(devices))(*args)[1]


def _device_key(devices):
    # Normalise so "all" and the matching count share one compiled program.
    return len(parallel.resolve_devices(devices))


# ------------------------------------------------------------------------ inside larger programs
@functools.lru_cache(maxsize=None)
def make_rollout(env: GridEnv, n_episodes: int):
    """``rollout(key, params, w, q, hp) -> (q, stats)`` for use inside a traced program.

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

        key, params, w, q, hp = (
            jax.tree_util.tree_map(lead, arg, flags)
            for arg, flags in zip((key, params, w, q, hp), in_batched)
        )
        out = _rollout_batch(key, env, params, w, q, hp, n_episodes)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return rollout
