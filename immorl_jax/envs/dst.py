"""Deep Sea Treasure (paper section 5.2.2; SPEC section 2; Vamplew et al. 2011).

Vamplew's original map: 11 rows x 10 columns, the submarine starts at (0, 0), treasure ``i``
sits at depth ``DEPTHS[i]`` of column ``i`` and the cells below a treasure are rock. Any treasure
ends the episode. With the concave values below the undiscounted Pareto front is
(value, -steps) with steps 1, 3, 5, 7, 8, 9, 13, 14, 17, 19: the same front as MO-Gymnasium's
``deep-sea-treasure-concave-v0``, whose map adds an empty 11th column (``columns=11``).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Tuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import validation
from immorl_jax.envs import dp
from immorl_jax.envs.base import N_ACTIONS, GridEnv

DEPTHS = (1, 2, 3, 4, 4, 4, 7, 7, 9, 10)
CONCAVE_VALUES = (1.0, 2.0, 3.0, 5.0, 8.0, 16.0, 24.0, 50.0, 74.0, 124.0)
CONVEX_VALUES = (0.7, 8.2, 11.5, 14.0, 15.1, 16.1, 19.6, 20.3, 22.4, 23.7)
VALUE_SETS = {"concave": CONCAVE_VALUES, "convex": CONVEX_VALUES}
ROWS = 11


@struct.dataclass
class DSTParams:
    """DST's layout and rewards as arrays (paper section 5.2.2; SPEC 2)."""

    obj_pos: chex.Array  # (10, 2) int32 treasure cells (row, col)
    values: chex.Array  # (10,) float32 treasure values, by slot
    terrain: chex.Array  # (11, cols) bool rock
    start: chex.Array  # (2,) int32 start cell
    time_penalty: chex.Array  # () float32 reward of every step on the time objective


@struct.dataclass
class DSTState:
    """DST's state: the submarine's cell, the step count and the end flags (paper section 5.2.2)."""

    pos: chex.Array  # (2,) int32
    t: chex.Array  # () int32 steps taken
    terminated: chex.Array  # () bool
    truncated: chex.Array  # () bool


@dataclasses.dataclass(frozen=True)
class DeepSeaTreasure(GridEnv):
    """Deep Sea Treasure (paper section 5.2.2; SPEC 2).

    - observation: int32 ``[row, col]`` (as MO-Gymnasium's); tabular index ``row * cols + col``.
    - action: 0 up, 1 down, 2 left, 3 right.
    - reward: float32 ``[time, treasure]`` = ``[-1, value of the treasure reached or 0]``.
    - termination: on reaching any treasure; truncation after ``max_steps``.
    """

    name: ClassVar[str] = "dst"
    params_type: ClassVar[type] = DSTParams
    objective_names: ClassVar[Tuple[str, ...]] = ("time", "treasure")
    time_objective: ClassVar[int] = 0  # -1 a step (SPEC 2)
    goal_slots: ClassVar[Tuple[int, ...]] = tuple(range(10))
    min_coverage_set: ClassVar[int] = 2  # SPEC 2: a random layout keeps a trade-off
    # IM-MORL's mean learning steps at 2,500 episodes in docs/results (73,558), rounded
    equal_steps: ClassVar[int] = 73_600
    stop_slots: ClassVar[Tuple[int, ...]] = tuple(range(10))

    @property
    def n_states(self) -> int:
        """One tabular state per cell (paper section 5.2.2: the state is ``(X, Y)``)."""
        return self.n_cells

    def objective_bounds(self, params):
        """time: between one step and ``max_steps`` steps of ``time_penalty`` (an episode has at
        least one step); treasure: from none (0) to the largest value (SPEC 2's rewards)."""
        tp = jnp.asarray(params.time_penalty, jnp.float32)
        longest = jnp.float32(self.max_steps) * tp
        lo = jnp.stack([jnp.minimum(tp, longest), jnp.float32(0.0)])
        hi = jnp.stack([jnp.maximum(tp, longest), jnp.max(params.values).astype(jnp.float32)])
        return lo, hi

    def initial_state(self, u, params):
        """The submarine at ``params.start``, (0, 0) on the canonical map (SPEC 2)."""
        return DSTState(
            pos=params.start,
            t=jnp.int32(0),
            terminated=jnp.bool_(False),
            truncated=jnp.bool_(False),
        )

    def outcome(self, u, state, pos, slot, t, params):
        """Every step costs ``time_penalty``; any treasure pays its value and ends the episode (SPEC 2)."""
        n_obj = params.values.shape[0]
        found = slot < n_obj
        treasure = jnp.where(found, params.values[jnp.minimum(slot, n_obj - 1)], 0.0)
        reward = jnp.stack([params.time_penalty, treasure]).astype(jnp.float32)
        return state.replace(pos=pos), reward, found

    def obs(self, state):
        """``[row, col]`` (paper section 5.2.2)."""
        return state.pos

    def state_index(self, obs):
        """``row * cols + col``, the tabular index (SPEC 2)."""
        return obs[0] * self.cols + obs[1]

    def dp_model(self, params) -> dp.DPModel:
        """The oracle's model (SPEC 7): DP states are the tabular states (cells), one outcome
        per move (DST is deterministic), built by stepping this env from every cell."""
        cells = jnp.arange(self.n_cells, dtype=jnp.int32)
        lead = (self.n_cells, N_ACTIONS, 1)
        _, start = self.reset_from_uniforms(jnp.zeros((1,)), params)
        states = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(x, lead + jnp.shape(x)),
            start.replace(pos=jnp.zeros((2,), jnp.int32)),
        )
        pos = jnp.stack([cells // self.cols, cells % self.cols], axis=-1)
        states = states.replace(pos=jnp.broadcast_to(pos[:, None, None, :], lead + (2,)))
        nxt, reward, ends = dp.step_outcomes(
            self, params, states, jnp.zeros(lead + (1,)), lambda s, new, obs: self.state_index(obs)
        )
        return dp.DPModel(
            next_state=nxt,
            reward=reward,
            ends=ends,
            prob_class=jnp.zeros(lead, jnp.int32),
            prob_table=jnp.ones((1, 1), dp.probability_dtype()),
            start=self.state_index(self.obs(start)).astype(jnp.int32),
        )


def build(
    *, columns: int = 10, values="concave", max_steps: int = 100, layout: str = "canonical"
):
    """The DST env and its canonical params (SPEC 2). See ``immorl_jax.make``."""
    if columns not in (10, 11):
        raise ValueError(f"columns must be 10 (Vamplew's map) or 11 (MO-Gymnasium's), got {columns!r}")
    if isinstance(values, str):
        values = VALUE_SETS[validation.check_choice("values", values, tuple(VALUE_SETS))]
    values = np.asarray(values, dtype=np.float32)
    if values.shape != (10,):
        raise ValueError(f"values must be 10 treasure values (one per column 0..9), got shape {values.shape}")
    validation.check_finite("values", values)
    if np.any(values <= 0):
        raise ValueError(f"values must be > 0 (a treasure ends the episode), got {values.tolist()}")
    terrain = np.zeros((ROWS, columns), dtype=bool)
    for col, depth in enumerate(DEPTHS):
        terrain[depth + 1 :, col] = True
    params = DSTParams(
        obj_pos=jnp.asarray([[d, c] for c, d in enumerate(DEPTHS)], dtype=jnp.int32),
        values=jnp.asarray(values),
        terrain=jnp.asarray(terrain),
        start=jnp.asarray([0, 0], dtype=jnp.int32),
        time_penalty=jnp.float32(-1.0),
    )
    env = DeepSeaTreasure(rows=ROWS, cols=columns, max_steps=max_steps, layout=layout)
    return env, params
