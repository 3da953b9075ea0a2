"""Search and Rescue (paper section 5.2.1, new in the paper; SPEC section 2 fixes its details).

9 x 9 grid, start at (0, 0), 4 victims (``H``), 10 fires (``F``) and 10 obstacles (``O``)::

    S..O...FH
    ...O...F.
    .F...O...
    .F.O.O...
    ....FH...
    OO.F.O...
    .H.F.....
    ......OFF
    ......OFH

Objectives, in the paper's order: ``[victim, fire, time]``. Victim ``i`` dies at step
``xi_i ~ Uniform{death_min..death_max}`` (20..60), drawn at reset: arriving on it at step ``t``
rescues it (+3) iff ``t < xi_i`` and it was not rescued before. Each step that ends on a fire
cell costs -5 (entering it, or staying in it by bumping a wall); every step costs -1.
Obstacles block. The episode ends once every victim is rescued or dead, so no later than step
``death_max``.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Tuple

import chex
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import validation
from immorl_jax.envs.base import GridEnv, cells_of, parse_ascii

CANONICAL_MAP = (
    "S..O...FH",
    "...O...F.",
    ".F...O...",
    ".F.O.O...",
    "....FH...",
    "OO.F.O...",
    ".H.F.....",
    "......OFF",
    "......OFH",
)
N_VICTIMS, N_FIRES, N_OBSTACLES = 4, 10, 10
VICTIM_SLOTS = tuple(range(0, N_VICTIMS))
FIRE_SLOTS = tuple(range(N_VICTIMS, N_VICTIMS + N_FIRES))
OBSTACLE_SLOTS = tuple(range(N_VICTIMS + N_FIRES, N_VICTIMS + N_FIRES + N_OBSTACLES))


@struct.dataclass
class SARParams:
    obj_pos: chex.Array  # (24, 2) int32: 4 victims, 10 fires, 10 obstacles (row-major order)
    terrain: chex.Array  # (9, 9) bool, all False (obstacles are movable objects)
    start: chex.Array  # (2,) int32
    death_min: chex.Array  # () int32 earliest death step
    death_max: chex.Array  # () int32 latest death step
    victim_reward: chex.Array  # () float32, +3
    fire_penalty: chex.Array  # () float32, -5
    time_penalty: chex.Array  # () float32, -1


@struct.dataclass
class SARState:
    pos: chex.Array  # (2,) int32
    rescued: chex.Array  # (4,) bool
    death: chex.Array  # (4,) int32 step at which each victim dies
    t: chex.Array  # () int32
    terminated: chex.Array  # () bool
    truncated: chex.Array  # () bool


@dataclasses.dataclass(frozen=True)
class SearchAndRescue(GridEnv):
    """Search and Rescue.

    - observation: int32 ``[row, col, rescued_0, .., rescued_3]``; tabular index
      ``(row * 9 + col) * 16 + sum_i rescued_i * 2**i`` (1,296 states). Death times are hidden
      state, so the tabular problem is partially observable, as in the paper.
    - action: 0 up, 1 down, 2 left, 3 right.
    - reward: float32 ``[victim, fire, time]``.
    - randomness: four uniforms at reset (the death times); steps are deterministic.
    """

    name: ClassVar[str] = "sar"
    params_type: ClassVar[type] = SARParams
    objective_names: ClassVar[Tuple[str, ...]] = ("victim", "fire", "time")
    n_reset_uniforms: ClassVar[int] = N_VICTIMS
    goal_slots: ClassVar[Tuple[int, ...]] = VICTIM_SLOTS
    blocking_slots: ClassVar[Tuple[int, ...]] = OBSTACLE_SLOTS

    @property
    def n_states(self) -> int:
        return self.n_cells * 2**N_VICTIMS

    def objective_bounds(self, params):
        """victim: every victim rescued at best (``N_VICTIMS * victim_reward``), none at worst;
        fire: a fire step at every step of the longest episode at worst; time: the longest
        episode at worst, one step at best. Every victim is rescued or dead by step
        ``death_max``, so no episode is longer than ``min(max_steps, death_max)``."""
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        horizon = jnp.minimum(jnp.int32(self.max_steps), params.death_max).astype(jnp.float32)
        victims = jnp.float32(N_VICTIMS) * f32(params.victim_reward)
        fire, time = f32(params.fire_penalty), f32(params.time_penalty)
        lo = jnp.stack([jnp.minimum(victims, 0.0), horizon * jnp.minimum(fire, 0.0), horizon * jnp.minimum(time, 0.0)])
        # An episode has at least one step: a time penalty of -1 gives at best -1.
        best_time = jnp.where(time < 0, time, horizon * time)
        hi = jnp.stack([jnp.maximum(victims, 0.0), horizon * jnp.maximum(fire, 0.0), best_time])
        return lo, hi

    def _initial_state(self, u, params):
        span = (params.death_max - params.death_min + 1).astype(jnp.float32)
        death = params.death_min + jnp.floor(u[:N_VICTIMS] * span).astype(jnp.int32)
        return SARState(
            pos=params.start,
            rescued=jnp.zeros((N_VICTIMS,), dtype=bool),
            death=jnp.minimum(death, params.death_max),  # u < 1, but guard float rounding
            t=jnp.int32(0),
            terminated=jnp.bool_(False),
            truncated=jnp.bool_(False),
        )

    def _outcome(self, u, state, pos, slot, t, params):
        alive = t < state.death
        saved = (jnp.arange(N_VICTIMS) == slot) & alive & ~state.rescued
        rescued = state.rescued | saved
        in_fire = (slot >= N_VICTIMS) & (slot < N_VICTIMS + N_FIRES)
        reward = jnp.stack(
            [
                params.victim_reward * jnp.sum(saved),
                jnp.where(in_fire, params.fire_penalty, 0.0),
                params.time_penalty,
            ]
        ).astype(jnp.float32)
        terminated = jnp.all(rescued | (t >= state.death))
        return state.replace(pos=pos, rescued=rescued), reward, terminated

    def obs(self, state):
        return jnp.concatenate([state.pos, state.rescued.astype(jnp.int32)])

    def state_index(self, obs):
        mask = jnp.sum(obs[2:] * (2 ** jnp.arange(N_VICTIMS, dtype=jnp.int32)))
        return (obs[0] * self.cols + obs[1]) * 2**N_VICTIMS + mask


def canonical_objects() -> np.ndarray:
    """(24, 2) object cells of the canonical map: victims, fires, obstacles."""
    grid = parse_ascii(CANONICAL_MAP)
    return np.concatenate([cells_of(grid, "H"), cells_of(grid, "F"), cells_of(grid, "O")])


def build(
    *, death_min: int = 20, death_max: int = 60, max_steps: int = 100, layout: str = "canonical"
):
    """The SAR env and its canonical params. See ``immorl_jax.make``."""
    validation.check_positive_int("death_min", death_min)
    validation.check_positive_int("death_max", death_max)
    if death_max < death_min:
        raise ValueError(f"death_max must be >= death_min, got death_min={death_min}, death_max={death_max}")
    params = SARParams(
        obj_pos=jnp.asarray(canonical_objects(), dtype=jnp.int32),
        terrain=jnp.zeros((9, 9), dtype=bool),
        start=jnp.asarray([0, 0], dtype=jnp.int32),
        death_min=jnp.int32(death_min),
        death_max=jnp.int32(death_max),
        victim_reward=jnp.float32(3.0),
        fire_penalty=jnp.float32(-5.0),
        time_penalty=jnp.float32(-1.0),
    )
    env = SearchAndRescue(rows=9, cols=9, max_steps=max_steps, layout=layout)
    return env, params
