"""One traced S-QL body for a sequence of segments whose settings are data (paper Algorithm 1).

A program that runs S-QL at several places of one stage (the test phase's zero-shot rollouts,
its adaptation episodes and its adapted rollouts) would otherwise trace, lower and compile the
step loop once per place (about 50 XLA kernels each, and its tracing and lowering; measured in
docs/speed.md). Here the places become the steps of one ``lax.scan``: each step's ``Segment``
says what to run (its key, layout, preference, table, hyperparameters, how many chunks of how
many episodes, whether objects may move and at which run episode it starts), and the caller's
``plan`` and ``after`` say how a segment follows from the ones before it. The loop inside is a counted rollout (``rollouts.make_rollout(...,
counted=True)``), so a greedy rollout of one episode and a segment of hundreds share it.

A segment runs in chunks, the layout possibly moving before each (SPEC 2), chunk ``i`` on
``fold_in(key, i)`` when the segment has more than one chunk (``fold``), else on ``key``; so its
numbers are bit for bit those of the inlined rollouts it replaced (tested in
``tests/test_engine.py``). ``learners.nonstationary.segment``, the one-segment call a method's
training makes, runs through it too.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple, Optional, Tuple

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax import choices
from immorl_jax.envs.base import GridEnv
from immorl_jax.learners import nonstationary, rollouts
from immorl_jax.learners.loop import EpisodeStats
from immorl_jax.learners.qtable import SQLHyperparams, as_float32, greedy_hyperparams


@dataclasses.dataclass(frozen=True)
class Shape:
    """The static shape every segment of one engine shares: at most ``chunks`` chunks of at
    most ``rows`` episodes each (a segment's own counts are traced); ``budgeted``: the loop
    honours each segment's step cap and epsilon schedule (``loop.rollout_batch``)."""

    rows: int
    chunks: int
    budgeted: bool = False


@struct.dataclass
class Segment:
    """One stretch of S-QL (traced data; ``Shape`` bounds its counts)."""

    key: chex.PRNGKey
    params: object  # the layout in force before it
    w: object  # what S-QL acts on (a weight vector or a TLO preference; with ``acting``, its argument)
    q: chex.Array  # the table it starts from
    hp: SQLHyperparams  # greedy (``qtable.greedy_hyperparams``) for a measurement
    first_episode: chex.Array  # () int32 the run episode its first chunk starts at (the clock)
    episodes: chex.Array  # () int32 episodes per chunk (at most ``Shape.rows``)
    chunks: chex.Array  # () int32 chunks (at most ``Shape.chunks``)
    moves: chex.Array  # () bool: objects may move before its chunks (not a measurement)
    fold: chex.Array  # () bool: chunk i draws from fold_in(key, i) (a segment of several chunks)


@struct.dataclass
class Ran:
    """What a segment leaves: the layout after it, the learned table, its records
    ((chunks, rows) ``EpisodeStats``, rows past its counts zeros) and the objects moved."""

    params: object
    q: chex.Array
    stats: EpisodeStats
    moved: chex.Array


def run_segment(env: GridEnv, clk: nonstationary.Clock, shape: Shape, seg: Segment,
                acting: Optional[Callable] = None) -> Ran:
    """One ``Segment`` through the counted rollout, chunk by chunk (SPEC 2's moves before a chunk
    whose first episode is due one, when ``seg.moves``). ``acting(w, params)``: what S-QL acts on
    at ``seg.w`` on a chunk's layout (``Method.acting``); None: ``seg.w`` itself."""
    rollout = rollouts.make_rollout(env, shape.rows, budgeted=shape.budgeted, counted=True)
    first = jnp.asarray(seg.first_episode, jnp.int32)

    def chunk(carry, i):
        params, q, moved = carry
        on = i < seg.chunks
        start = first + i * seg.episodes
        params, n = nonstationary.move_if_due(env, clk, params, start, seg.moves & on)
        key = jax.random.fold_in(seg.key, i)
        key = jnp.stack([seg.key, key])[jnp.where(seg.fold, 1, 0)]
        w = seg.w if acting is None else acting(seg.w, params)
        q, stats = rollout(key, params, w, q, seg.hp, jnp.where(on, seg.episodes, 0))
        return (params, q, moved + n), stats

    (params, q, moved), stats = jax.lax.scan(chunk, (seg.params, seg.q, jnp.int32(0)), jnp.arange(shape.chunks))
    return Ran(params=params, q=q, stats=stats, moved=moved)


def run(env: GridEnv, clk: nonstationary.Clock, shape: Shape, plan: Callable, after: Callable, carry,
        n_segments: int, acting: Optional[Callable] = None) -> Tuple[object, Ran]:
    """``n_segments`` segments through one traced ``run_segment``: at step ``i``,
    ``seg = plan(carry, i)``, then ``carry = after(carry, i, ran)`` (``acting``: ``run_segment``'s).

    Returns ``(carry, ran)``, ``ran`` stacked over the segments (leading axis ``n_segments``).
    """

    def step(carry, i):
        ran = run_segment(env, clk, shape, plan(carry, i), acting)
        return after(carry, i, ran), ran

    return jax.lax.scan(step, carry, jnp.arange(n_segments))


def rows_of(stats: EpisodeStats, chunks: int, episodes: int) -> EpisodeStats:
    """The first ``chunks`` x ``episodes`` records of a segment's (chunks, rows) stats, as one
    (chunks * episodes,) run of episodes (static counts: the caller's shape)."""
    return jax.tree_util.tree_map(
        lambda x: x[:chunks, :episodes].reshape((chunks * episodes,) + x.shape[2:]), stats)


class Measured(NamedTuple):
    """``learn_and_measure``'s result: the learning segment's layout after it, table, records
    (``n_episodes`` rows) and objects moved; its policy's greedy value and the steps taken."""

    params: object
    q: chex.Array
    stats: EpisodeStats
    moved: chex.Array
    value: chex.Array  # (M,) mean undiscounted vector return of the greedy rollouts
    eval_steps: chex.Array  # () int32 their environment steps


def learn_and_measure(env: GridEnv, clk: nonstationary.Clock, keys, params, w, q, hp: SQLHyperparams,
                      first_episode, n_episodes: int, eval_episodes: int, capped: bool = False) -> Measured:
    """S-QL for ``n_episodes`` at ``w`` from ``q`` (``nonstationary.segment``'s segment: run
    episode ``first_episode`` on, in chunks with moves; ``capped``: one stretch to ``hp``'s step
    cap, a step budget's), then the greedy value of the table it leaves from ``eval_episodes``
    rollouts on the layout then in force (SPEC 6's policy value, learning and exploration off):
    two segments of one engine. ``keys``: (learning key, measuring key)."""
    size = n_episodes if capped else nonstationary.chunk_size(clk, n_episodes)
    n_chunks = n_episodes // size
    shape = Shape(rows=max(size, eval_episodes), chunks=n_chunks, budgeted=capped)
    greedy = greedy_hyperparams()
    hps = (as_float32(hp), greedy)

    def plan(c, i):
        in_force, learned = c
        learning = i == 0
        return Segment(
            key=jnp.stack(keys)[i], params=in_force, w=w, q=jnp.where(learning, q, learned),
            hp=choices.where(learning, *hps),
            first_episode=jnp.asarray(first_episode, jnp.int32), episodes=jnp.where(learning, size, eval_episodes),
            chunks=jnp.where(learning, n_chunks, 1), moves=learning & (not capped), fold=learning & (n_chunks > 1),
        )

    def after(c, i, ran):
        return choices.where(i == 0, (ran.params, ran.q), c)

    (params, q), ran = run(env, clk, shape, plan, after, (params, q), 2)
    stats = rows_of(jax.tree_util.tree_map(lambda x: x[0], ran.stats), n_chunks, size)
    measured = jax.tree_util.tree_map(lambda x: x[1, 0, :eval_episodes], ran.stats)
    return Measured(params=params, q=q, stats=stats, moved=ran.moved[0],
                    value=jnp.mean(measured.vector_return, axis=0), eval_steps=jnp.sum(measured.length))
