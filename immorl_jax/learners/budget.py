"""A run's training budget, in episodes or in environment steps, split over the S-QL segments a
method runs (SPEC 7's step budget; morl-baselines' ``total_timesteps`` and
``timesteps_per_iteration``).

A method trains in a fixed number of segments: IM-MORL's proposals, OLS's solver calls,
TLO's preferences. With the paper's episode budget each segment runs a fixed number of
episodes. With ``step_budget=N`` the same segments share N environment steps: segment k of K
stops at exactly ``N // K`` steps (one more for the first ``N % K``), its last episode cut
short and its experience kept, so a run uses exactly N steps, as morl-baselines' iterations of
``timesteps_per_iteration`` steps do. N is traced: the segment's records are padded to a
number of rows that depends on N only through its power-of-two bucket (``bucket``), so
another N in the same bucket is the same program.

The epsilon schedule (``initial_epsilon``, ``epsilon_decay_steps``) runs on the run's step
clock: segment k's steps come after the ``offset`` steps of the segments before it, which the
step budget fixes in advance.
"""

from __future__ import annotations

import chex
import jax.numpy as jnp
from flax import struct

from immorl_jax.learners.loop import EpisodeStats
from immorl_jax.learners.qtable import NO_STEP_CAP, SQLHyperparams

# The largest step budget: float32 traced numbers hold every integer up to 2**24 exactly.
MAX_STEP_BUDGET = 2**24


def bucket(step_budget) -> int:
    """The power of two at or above ``step_budget`` (0 for the episode budget, ``None``): the
    static size a step-budgeted program is built for."""
    if step_budget is None:
        return 0
    return 1 << (int(step_budget) - 1).bit_length()


@struct.dataclass
class Plan:
    """How one run's training budget splits over its ``n_segments`` S-QL segments (traced
    numbers, static shape)."""

    hp: SQLHyperparams  # the run's S-QL numbers and epsilon schedule
    steps: chex.Array  # () int32: the step budget N (unused with the episode budget)
    n_segments: int = struct.field(pytree_node=False)
    rows: int = struct.field(pytree_node=False)  # episode rows of one segment's records
    capped: bool = struct.field(pytree_node=False)  # the budget is in steps

    def hp_of(self, index) -> SQLHyperparams:
        """Segment ``index``'s hyperparameters: its step cap and its place on the run's step
        clock (the epsilon schedule's), or the run's own with the episode budget."""
        if not self.capped:
            return self.hp
        index = jnp.asarray(index, jnp.int32)
        base, extra = self.steps // self.n_segments, self.steps % self.n_segments
        cap = base + (index < extra).astype(jnp.int32)
        offset = index * base + jnp.minimum(index, extra)
        return self.hp.replace(step_cap=cap, step_offset=offset)


def plan(run, numbers, n_segments: int, episodes_per_segment: int) -> Plan:
    """The ``Plan`` of a run (``run``: ``experiments.config.RunStatic``, ``numbers``: its
    ``RunNumbers``) whose training is ``n_segments`` segments of ``episodes_per_segment``
    episodes under the episode budget.

    With a step budget a segment's records hold ``ceil(bucket / n_segments)`` rows, at least
    its cap: every episode takes one step or more, so the cap always ends a segment before
    its rows run out.
    """
    hp = SQLHyperparams(alpha=numbers.alpha, epsilon=numbers.epsilon, gamma=numbers.gamma,
                        initial_epsilon=numbers.initial_epsilon, epsilon_decay_steps=numbers.epsilon_decay_steps,
                        step_offset=jnp.int32(0), step_cap=jnp.int32(NO_STEP_CAP))
    capped = bool(run.step_bucket)
    rows = -(-run.step_bucket // n_segments) if capped else episodes_per_segment
    steps = jnp.asarray(numbers.step_budget).astype(jnp.int32)
    return Plan(hp=hp, steps=steps, n_segments=n_segments, rows=rows, capped=capped)


def episode_plan(hp: SQLHyperparams, n_segments: int, episodes_per_segment: int) -> Plan:
    """The ``Plan`` of the episode budget alone: ``n_segments`` segments of
    ``episodes_per_segment`` episodes at ``hp`` (for a caller given hyperparameters, not a run's
    config)."""
    return Plan(hp=hp, steps=jnp.int32(0), n_segments=n_segments, rows=episodes_per_segment, capped=False)


def check_split(method: str, step_budget, n_segments: int, segments: str) -> None:
    """A step budget gives each of a method's ``n_segments`` segments one step or more (a
    ``ValueError`` naming the fields otherwise)."""
    if step_budget is not None and step_budget < n_segments:
        raise ValueError(
            f"step_budget ({step_budget}) must be at least the {n_segments} {segments} of method={method!r} "
            "it is split over (one step each or more); raise step_budget"
        )


def episode_mask(p: Plan, stats: EpisodeStats):
    """(rows,) bool: the rows a segment's statistics are taken over with a step budget: its
    finished episodes; if the cap cut its only episode short, that one (a segment's return must
    come from somewhere). None with the episode budget: every row."""
    if not p.capped:
        return None
    return jnp.where(jnp.any(stats.finished), stats.finished, stats.length > 0)


def mean_over_episodes(p: Plan, stats: EpisodeStats, x: chex.Array) -> chex.Array:
    """The mean of per-episode ``x`` (leading axis: rows) over the segment's episodes: all its
    rows with the episode budget, ``episode_mask``'s with the step budget."""
    mask = episode_mask(p, stats)
    if mask is None:
        return jnp.mean(x, axis=0)
    mask = mask.astype(x.dtype).reshape((-1,) + (1,) * (x.ndim - 1))
    return jnp.sum(x * mask, axis=0) / jnp.maximum(jnp.sum(mask, axis=0), 1.0)


def episodes_run(stats: EpisodeStats) -> chex.Array:
    """() int32: the episodes a segment finished (its cut one not counted)."""
    return jnp.sum(stats.finished.astype(jnp.int32))
