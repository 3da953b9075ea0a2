"""The null method: no training at all (the reference row every score is measured from).

It trains nothing and starts every test preference from a fresh table (``q_init``), then keeps
learning with S-QL like every method does. What it holds is an empty coverage set, so its test
phase is the coverage-set methods' compiled program (``methods.ols.CoverageSetPlay``: an empty
set's start is a fresh table). It still lives on the run's clock: in the
non-stationary condition the objects make the moves that the other methods' training episodes
saw (``learners.nonstationary.advance``), so its test phase meets the same layouts, and the
comparison with the other methods of run *i* stays paired.

This module is also the worked example of ``docs/architecture.md``: a method is a ``Method``
subclass in one module plus one ``register`` call.
"""

from __future__ import annotations

import numpy as np
from flax import struct

from immorl_jax.baselines import coverage_set
from immorl_jax.learners import nonstationary, sql
from immorl_jax.methods.base import REFERENCE, Method, NoNumbers, NoStatic, Trained, run_streams
from immorl_jax.methods.ols import CoverageSetPlay


@struct.dataclass
class NullRecords:
    """The training period of a null run (leading axis: the move points inside it)."""

    moved: object  # (K,) int32 objects moved at each of the period's move points


class Null(Method):
    """No training: a fresh table at every test preference, the reference row (SPEC 7)."""

    name = "null"
    label = "null"
    doc = "no training: every test preference starts from a fresh table (the reference row)"
    order = 4
    colour = "tab:gray"
    role = REFERENCE
    Static = NoStatic
    Numbers = NoNumbers

    def train(self, key, env, clk, params, run, numbers) -> Trained:
        """Nothing learned; the objects still make the training period's moves (SPEC 7's paired runs)."""
        layout, _ = run_streams(env, key, params)
        layout, moved = nonstationary.advance(env, clk, layout, 0, run.n_episodes)
        held = coverage_set.empty(coverage_set.CAPACITY, sql.zero_q(env, run.q_kind).shape, env.n_objectives)
        return Trained(records=NullRecords(moved=moved), held=held, params=layout)

    def test_play(self, run) -> CoverageSetPlay:
        """An empty coverage set's test phase: a fresh table at every preference (SPEC 7)."""
        return CoverageSetPlay(run.q_kind)

    def start(self, env, run, params, held, w):
        """A fresh table (SPEC 7; ``CoverageSetPlay`` on the empty set)."""
        return self.test_play(run).start(env, run, params, held, w)

    def experience(self, run, train_records):
        seeds = np.shape(train_records.moved)[0]
        return {"learning": np.zeros(seeds, int), "evaluation": np.zeros(seeds, int)}
