"""S-QL over a stretch of a run's episodes while the layout may move: the non-stationary
condition (paper section 5.1.2: "25% of [the objects] change their locations randomly every 100
episodes"; SPEC sections 2 and 7).

``segment`` runs S-QL (Algorithm 1) for some episodes of a run. Every ``relocate_every``
episodes of the run's clock (one clock from the run's first training episode through its test
phase) a ``relocate_fraction`` of the objects jump to free cells (``envs.layouts.relocate``).
The condition is a traced flag (``Clock.nonstationary``), so the stationary and non-stationary
runs of one (env, method) are one compiled program; the moves are drawn from a stream of the
run's key, so every method of run i meets the same sequence of layouts.

Decisions (SPEC 7 leaves them open): a move happens *before* the episode whose index is a
multiple of ``relocate_every`` (never before episode 0, nor at the negative episode numbers of a
warm-up played before the clock starts: IM-MORL's ``warmup_budget="outside"``); greedy rollouts that measure a
policy's value (OLS, TLO) do not advance the clock.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax.envs.base import GridEnv
from immorl_jax.envs.layouts import relocate
from immorl_jax.learners import sql

MOVES_STREAM = 0x6D6F7665  # "move": folded out of the run's key


@struct.dataclass
class Clock:
    """The non-stationary condition of one run (paper section 5.1.2, SPEC 2): where its
    relocation stream and flag live."""

    move_key: chex.PRNGKey  # the run's relocation stream (fold_in(run key, MOVES_STREAM))
    nonstationary: chex.Array  # () float32, 1.0 when objects move
    every: int = struct.field(pytree_node=False, default=100)
    fraction: float = struct.field(pytree_node=False, default=0.25)


def clock(run_key: chex.PRNGKey, nonstationary, static) -> Clock:
    """The run's ``Clock`` (SPEC 2's relocation every ``relocate_every`` episodes) from its
    key, the traced condition flag and the static config."""
    return Clock(
        move_key=jax.random.fold_in(run_key, MOVES_STREAM),
        nonstationary=jnp.asarray(nonstationary, jnp.float32),
        every=static.relocate_every,
        fraction=float(static.relocate_fraction),
    )


def _n_moved(before, after) -> chex.Array:
    return jnp.sum(jnp.any(before.obj_pos != after.obj_pos, axis=-1)).astype(jnp.int32)


def move_if_due(env: GridEnv, clk: Clock, params, episode: chex.Array, allowed=True):
    """The layout before run episode ``episode`` (unbatched), and how many objects moved: the
    move due there (SPEC 2) made, unless ``allowed`` (unbatched) is false."""

    def move():
        moved = relocate(env, jax.random.fold_in(clk.move_key, episode // clk.every), params, clk.fraction)
        # The condition is traced (it may differ per seed): a select, not a branch.
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(clk.nonstationary > 0, a, b), moved, params)
        return new, _n_moved(params, new)

    due = (episode % clk.every == 0) & (episode > 0)
    if allowed is not True:
        due = due & allowed
    # ``episode`` comes from scan counters shared by every seed, so under vmap this stays a
    # real branch: the flood fill of a move runs only at the 1-in-``every`` due points.
    return jax.lax.cond(due, move, lambda: (params, jnp.int32(0)))


def layout_at(env: GridEnv, clk: Clock, params, episode) -> object:
    """The layout run episode ``episode`` is played on when ``params`` was in force before it:
    the move due before it made, if one is (the same draw ``segment`` makes there). SPEC 7's
    "layout in force" of a zero-shot measure."""
    return move_if_due(env, clk, params, jnp.asarray(episode, jnp.int32))[0]


def chunk_size(clk: Clock, n_episodes: int) -> int:
    """The episodes ``segment`` runs between two possible moves (SPEC 2):
    ``gcd(n_episodes, every)``."""
    return math.gcd(n_episodes, clk.every)


def chunk_layouts(env: GridEnv, clk: Clock, params, first_episode, n_episodes: int) -> chex.Array:
    """(n_episodes // chunk_size, n_objects, 2) int32: the object cells of every chunk of a
    ``segment`` from ``first_episode`` with ``params`` in force before it, as ``segment`` meets
    them (the same moves, no learning). The oracle's layouts in force (SPEC 7, ``protocol``)."""
    size = chunk_size(clk, n_episodes)
    first_episode = jnp.asarray(first_episode, jnp.int32)

    def chunk(params, i):
        params, _ = move_if_due(env, clk, params, first_episode + i * size)
        return params, params.obj_pos

    return jax.lax.scan(chunk, params, jnp.arange(n_episodes // size))[1]


def segment(env: GridEnv, clk: Clock, key, params, w, q, hp: sql.SQLHyperparams, first_episode, n_episodes: int,
            capped: bool = False):
    """S-QL (Algorithm 1) for ``n_episodes`` starting at run episode ``first_episode``, objects
    moving as paper section 5.1.2 says (SPEC 2).

    ``capped``: a segment of a step budget (``learners.budget``): one rollout that stops at
    ``hp.step_cap`` steps, ``n_episodes`` its records' rows. The config allows a step budget in
    the stationary condition only, so no object moves.

    ``w`` is a weight vector or a ``learners.tlo.TLOPreference``. The episodes run in chunks
    of ``gcd(n_episodes, clk.every)``, the layout possibly moving before each chunk; callers
    start segments at multiples of ``n_episodes``, so every move point is a chunk start.

    Returns:
        ``(params, q, stats, moved)``: the layout after the segment, the learned table, the
        per-episode ``sql.EpisodeStats`` (``n_episodes`` rows) and the number of objects moved.
    """
    if capped:
        q, stats = sql.make_rollout(env, n_episodes, budgeted=True)(key, params, w, q, hp)
        return params, q, stats, jnp.int32(0)
    size = chunk_size(clk, n_episodes)
    n_chunks = n_episodes // size
    rollout = sql.make_rollout(env, size)
    first_episode = jnp.asarray(first_episode, jnp.int32)

    def chunk(carry, i):
        params, q, moved = carry
        params, n = move_if_due(env, clk, params, first_episode + i * size)
        # One chunk (IM-MORL's proposals) takes the key as given: the stationary draws are
        # then the same as S-QL's own.
        k = key if n_chunks == 1 else jax.random.fold_in(key, i)
        q, stats = rollout(k, params, w, q, hp)
        return (params, q, moved + n), stats

    (params, q, moved), stats = jax.lax.scan(chunk, (params, q, jnp.int32(0)), jnp.arange(n_chunks))
    stats = jax.tree_util.tree_map(lambda x: x.reshape((n_episodes,) + x.shape[2:]), stats)
    return params, q, stats, moved


def advance(env: GridEnv, clk: Clock, params, first_episode: int, n_episodes: int):
    """The layout after run episodes ``first_episode .. first_episode + n_episodes - 1`` pass with
    no learning: every move due in that stretch is made, in order, as ``segment`` makes it
    (the same draws, so the same layouts; SPEC 2). For a method that trains nothing
    (``methods.null``) and must still meet the layouts the other methods' training left.

    Returns:
        ``(params, moved)``: the layout after the stretch and the (K,) int32 objects moved at
        each of its K move points (K = 0 when none falls in it).
    """
    first_k = max(1, -(-first_episode // clk.every))  # the first multiple of every, past 0
    last_k = (first_episode + n_episodes - 1) // clk.every
    points = clk.every * jnp.arange(first_k, max(first_k, last_k + 1), dtype=jnp.int32)

    def one(params, episode):
        params, n = move_if_due(env, clk, params, episode)
        return params, n

    return jax.lax.scan(one, params, points)
