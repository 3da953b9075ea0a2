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

from immorl_jax import choices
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
    # The layout after each move point 0..K of the run, made once (``with_moves``); None: each
    # move is made where it falls due.
    layouts: object = None


def clock(run_key: chex.PRNGKey, nonstationary, static) -> Clock:
    """The run's ``Clock`` (SPEC 2's relocation every ``relocate_every`` episodes) from its
    key, the traced condition flag and the static config."""
    return Clock(
        move_key=jax.random.fold_in(run_key, MOVES_STREAM),
        nonstationary=jnp.asarray(nonstationary, jnp.float32),
        every=static.relocate_every,
        fraction=float(static.relocate_fraction),
    )


def with_moves(env: GridEnv, clk: Clock, params, horizon: int) -> Clock:
    """``clk`` with every move of a run of ``horizon`` episodes made up front from its first
    layout ``params``: the move points ``every``, ``2 every``, ... below ``horizon``, each the
    draw ``move_if_due`` makes there (SPEC 2), one after the other.

    The moves depend on the run's key and first layout alone, never on what is learned, so they
    can be made before any episode. ``move_if_due`` then reads the layout in force from the
    table, and a program holds one copy of the relocation (a flood fill and a redraw loop, about
    80 XLA kernels) instead of one per place a move may fall due. Only episodes below ``horizon``
    may be asked for (a run's training and test phase: ``experiments.program``).
    """
    n_points = max(0, (horizon - 1) // clk.every)

    def one(p, k):
        new = _relocated(env, clk, p, k)
        return new, new

    _, after = jax.lax.scan(one, params, jnp.arange(1, n_points + 1, dtype=jnp.int32))
    table = jax.tree_util.tree_map(lambda first, rest: jnp.concatenate([first[None], rest]), params, after)
    return clk.replace(layouts=table)


def _relocated(env: GridEnv, clk: Clock, params, point):
    """The layout after move point ``point`` (the move before run episode ``point * every``)
    from the one in force before it."""
    moved = relocate(env, jax.random.fold_in(clk.move_key, point), params, clk.fraction)
    # The condition is traced (it may differ per seed): a select, not a branch.
    return choices.where(clk.nonstationary > 0, moved, params)


def _n_moved(before, after) -> chex.Array:
    return jnp.sum(jnp.any(before.obj_pos != after.obj_pos, axis=-1)).astype(jnp.int32)


def move_if_due(env: GridEnv, clk: Clock, params, episode: chex.Array, allowed=True):
    """The layout before run episode ``episode`` (unbatched), and how many objects moved: the
    move due there (SPEC 2) made, unless ``allowed`` (unbatched) is false. With the run's moves
    made up front (``with_moves``) the layout is read from its table."""
    due = (episode % clk.every == 0) & (episode > 0)
    if allowed is not True:
        due = due & allowed
    if clk.layouts is not None:
        last = jax.tree_util.tree_leaves(clk.layouts)[0].shape[0] - 1
        after = jax.tree_util.tree_map(lambda t: t[jnp.clip(episode // clk.every, 0, last)], clk.layouts)
        new = choices.where(due, after, params)
        return new, _n_moved(params, new)

    def move():
        new = _relocated(env, clk, params, episode // clk.every)
        return new, _n_moved(params, new)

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
    # The engine runs it (one implementation of a segment); it builds on this module's clock,
    # so it is imported here rather than at the top.
    from immorl_jax.learners import engine

    size = n_episodes if capped else chunk_size(clk, n_episodes)
    n_chunks = n_episodes // size
    seg = engine.Segment(
        key=key, params=params, w=w, q=q, hp=hp, first_episode=jnp.asarray(first_episode, jnp.int32),
        episodes=jnp.int32(size), chunks=jnp.int32(n_chunks), moves=jnp.bool_(not capped),
        fold=jnp.bool_(n_chunks > 1),
    )
    ran = engine.run_segment(env, clk, engine.Shape(rows=size, chunks=n_chunks, budgeted=capped), seg)
    return ran.params, ran.q, engine.rows_of(ran.stats, n_chunks, size), ran.moved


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
