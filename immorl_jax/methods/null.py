"""The null method: no training at all (the reference row every score is measured from).

It trains nothing and starts every test preference from a fresh table (``q_init``), then keeps
learning with S-QL like every method does. It still lives on the run's clock: in the
non-stationary condition the objects make the moves that the other methods' training episodes
saw (``learners.nonstationary.advance``), so its test phase meets the same layouts, and the
comparison with the other methods of run *i* stays paired.

This module is also the worked example of ``docs/architecture.md``: a method is a ``Method``
subclass in one module plus one ``register`` call.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax.learners import nonstationary, sql
from immorl_jax.methods.base import REFERENCE, Method, NoNumbers, NoStatic, Trained, run_streams


@struct.dataclass
class NullRecords:
    """The training period of a null run (leading axis: the move points inside it)."""

    moved: object  # (K,) int32 objects moved at each of the period's move points


@struct.dataclass
class Nothing:
    """What the null method holds: nothing."""


class Null(Method):
    """No training: a fresh table at every test preference, the reference row (SPEC 7)."""

    name = "null"
    takes_step_budget = True  # it trains nothing, so a step budget leaves it as it is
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
        return Trained(records=NullRecords(moved=moved), held=Nothing(), params=layout)

    def start(self, env, run, params, held, w):
        """A fresh table (SPEC 7)."""
        return sql.initial_q(env, run.q_kind, w, run.q_init, params), jnp.int32(-1)

    def experience(self, run, train_records):
        seeds = np.shape(train_records.moved)[0]
        return {"learning": np.zeros(seeds, int), "evaluation": np.zeros(seeds, int)}

    def env_steps(self, run, train_records):
        return self.experience(run, train_records)  # no episode, no step
