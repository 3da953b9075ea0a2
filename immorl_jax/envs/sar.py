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
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import validation
from immorl_jax.envs import dp
from immorl_jax.envs.base import N_ACTIONS, GridEnv, cells_of, parse_ascii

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

# The oracle's DP state (``dp_model``): cell * 2**N_VICTIMS + sum_i done_i * 2**i, where victim
# i is done once rescued or once its cell was entered after its death, unknown before.
# Outcomes of a move in the DP, and probability classes (type * (N_VICTIMS + 1) + unknowns).
_NONE_GOES_ON, _NONE_ENDS, _ALIVE_GOES_ON, _ALIVE_ENDS, _DEAD_GOES_ON, _DEAD_ENDS = range(6)
_N_TYPES = 6
_ZERO_CLASS = _N_TYPES * (N_VICTIMS + 1)


@struct.dataclass
class SARParams:
    """SAR's layout, death-time range and rewards as arrays (paper section 5.2.1; SPEC 2)."""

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
    """SAR's state: the cell, the rescued mask, the hidden death times, the step count and the end
    flags (SPEC 2)."""

    pos: chex.Array  # (2,) int32
    rescued: chex.Array  # (4,) bool
    death: chex.Array  # (4,) int32 step at which each victim dies
    t: chex.Array  # () int32
    terminated: chex.Array  # () bool
    truncated: chex.Array  # () bool


@dataclasses.dataclass(frozen=True)
class SearchAndRescue(GridEnv):
    """Search and Rescue (paper section 5.2.1; SPEC 2).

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
    time_objective: ClassVar[int] = 2  # -1 a step (SPEC 2)
    n_reset_uniforms: ClassVar[int] = N_VICTIMS
    goal_slots: ClassVar[Tuple[int, ...]] = VICTIM_SLOTS
    min_coverage_set: ClassVar[int] = 2  # SPEC 2: a random layout keeps a trade-off
    # IM-MORL's mean learning steps at 2,500 episodes in docs/results (115,821), rounded
    equal_steps: ClassVar[int] = 115_800
    blocking_slots: ClassVar[Tuple[int, ...]] = OBSTACLE_SLOTS
    # The oracle (``dp_model``) sees the step count and the victims found dead; a tabular
    # learner sees its cell and rescued mask only, so for it the oracle is an upper bound.
    oracle_exact: ClassVar[bool] = False
    oracle_bound_reason: ClassVar[str] = "it sees the step count"

    @property
    def n_states(self) -> int:
        """Cells x rescued-victims masks: SPEC 2's tabular state."""
        return self.n_cells * 2**N_VICTIMS

    def objective_bounds(self, params):
        """victim: every victim rescued at best (``N_VICTIMS * victim_reward``), none at worst;
        fire: a fire step at every step of the longest episode at worst; time: the longest
        episode at worst, one step at best. Every victim is rescued or dead by step
        ``death_max``, so no episode is longer than ``min(max_steps, death_max)`` (SPEC 2)."""
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        horizon = jnp.minimum(jnp.int32(self.max_steps), params.death_max).astype(jnp.float32)
        victims = jnp.float32(N_VICTIMS) * f32(params.victim_reward)
        fire, time = f32(params.fire_penalty), f32(params.time_penalty)
        lo = jnp.stack([jnp.minimum(victims, 0.0), horizon * jnp.minimum(fire, 0.0), horizon * jnp.minimum(time, 0.0)])
        # An episode has at least one step: a time penalty of -1 gives at best -1.
        best_time = jnp.where(time < 0, time, horizon * time)
        hi = jnp.stack([jnp.maximum(victims, 0.0), horizon * jnp.maximum(fire, 0.0), best_time])
        return lo, hi

    def initial_state(self, u, params):
        """The start cell, and each victim's death time ``xi_i ~ Uniform{death_min..death_max}``
        drawn from the reset uniforms (SPEC 2; paper section 5.2.1)."""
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

    def outcome(self, u, state, pos, slot, t, params):
        """SPEC 2's rewards (a living, not yet rescued victim, a fire, every step) and its end:
        every victim rescued or dead."""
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
        """``[row, col, rescued_0, .., rescued_3]`` (SPEC 2)."""
        return jnp.concatenate([state.pos, state.rescued.astype(jnp.int32)])

    def state_index(self, obs):
        """The tabular index of ``(row, col, rescued mask)`` (SPEC 2)."""
        mask = jnp.sum(obs[2:] * (2 ** jnp.arange(N_VICTIMS, dtype=jnp.int32)))
        return (obs[0] * self.cols + obs[1]) * 2**N_VICTIMS + mask

    def dp_model(self, params) -> dp.DPModel:
        """The oracle's model (SPEC 7): the step count and what the agent knows of the victims.

        DP state ``cell * 16 + sum_i done_i * 2**i`` (1,296 states; with the DP's time index,
        the step count). Victim ``i`` is *done* once rescued or once its cell was entered when it
        was already dead (it then gave nothing), *unknown* before. Why this is Markov, and
        exact:

        Let ``F(s) = P(xi <= s)`` for ``xi ~ Uniform{death_min..death_max}``. Victim ``i`` is
        alive at the step that brings the count to ``t`` iff ``t < xi_i``, and an episode goes
        on after step ``t`` iff some victim is neither rescued nor ``t >= xi_i``. A rescued
        victim had ``xi > t_rescue`` and one entered dead ``xi <= t_entered``; neither can
        give a reward again nor keep the episode going, so the two are one status ("done",
        from the agent's view as from the env's). The episode going on after step ``t`` says
        exactly ``max_{i in K} xi_i > t`` of the set ``K`` of unknown victims (earlier steps
        going on are implied). The death times are independent, so given the history the
        ``xi`` of ``K`` are iid conditioned on ``max_K xi > t``: the belief depends only on
        ``(t, K)``. With ``k = |K|``, ``F0 = F(t)``, ``F1 = F(t + 1)`` and ``D = 1 - F0**k``
        (the chance the episode is alive before the step), a step from ``t`` to ``t + 1``:

        - entering no unknown victim's cell: goes on w.p. ``(1 - F1**k) / D``, ends otherwise
          (every victim of ``K`` died at ``t + 1``): ``(F1**k - F0**k) / D``;
        - entering unknown victim ``v``'s cell: ``v`` alive (rescued, ``victim_reward``) and
          the others of ``K`` not all dead, so it goes on: ``(1 - F1)(1 - F1**(k-1)) / D``;
          alive and then over: ``(1 - F1) F1**(k-1) / D``; ``v`` dead (done, no reward) and
          it goes on: ``F1 (1 - F1**(k-1)) / D``; dead and over: ``(F1**k - F0**k) / D``.

        These sum to 1. ``D = 0`` (``k = 0``, or ``t >= death_max``) is a state the episode has
        already left: every probability is 0 there. Rewards, moves and end flags come from this
        env's own step, from constructed states: done victims rescued, unknown ones with a
        death time that realises the outcome (0 for dead, a time past the horizon for alive).
        """
        n_s, n_k = self.n_cells * 2**N_VICTIMS, 4
        lead = (n_s, N_ACTIONS, n_k)
        tables = self.tables(params)
        idx = jnp.arange(n_s, dtype=jnp.int32)
        cell = idx // 2**N_VICTIMS
        bits = 2 ** jnp.arange(N_VICTIMS, dtype=jnp.int32)
        done = (idx[:, None] // bits) % 2 == 1  # (S, N_VICTIMS)
        n_unknown = jnp.sum(~done, axis=-1)  # (S,)
        # Whether each move enters an unknown victim's cell, and whose: (S, A).
        target = tables.next_cell[cell[:, None] * N_ACTIONS + jnp.arange(N_ACTIONS)]
        slot = tables.slot[target]
        is_victim = slot < N_VICTIMS
        v = jnp.where(is_victim, slot, 0)
        enters = is_victim & ~jnp.take_along_axis(done, v, axis=-1)

        # Outcome k: bit 0 the others of K all dead (it ends), bit 1 the entered victim dead.
        k = jnp.arange(n_k)
        others_dead, entered_dead = k % 2 == 1, k // 2 == 1
        # Off an unknown victim's cell every unknown victim follows bit 0.
        is_v = (jnp.arange(N_VICTIMS) == v[..., None, None]) & enters[..., None, None]  # (S, A, 1, N_VICTIMS)
        alive = jnp.where(is_v, ~entered_dead[:, None], ~others_dead[:, None])  # (S, A, K, N_VICTIMS)
        later = jnp.int32(self.max_steps) + 2  # a death after the horizon: alive throughout
        death = jnp.where(~done[:, None, None, :] & alive, later, 0).astype(jnp.int32)
        _, start = self.reset_from_uniforms(jnp.zeros((N_VICTIMS,)), params)
        states = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, lead + jnp.shape(x)), start)
        states = states.replace(
            pos=jnp.broadcast_to(
                jnp.stack([cell // self.cols, cell % self.cols], -1)[:, None, None], lead + (2,)
            ),
            rescued=jnp.broadcast_to(done[:, None, None], lead + (N_VICTIMS,)),
            death=death,
            t=jnp.zeros(lead, jnp.int32),
        )
        victims = params.obj_pos[jnp.asarray(VICTIM_SLOTS)]

        def index_of(s, new, obs):
            entered = jnp.all(victims == new.pos, axis=-1)  # rescued now, or found dead
            now_done = ((s // bits) % 2 == 1) | new.rescued | entered
            cell_new = new.pos[0] * self.cols + new.pos[1]
            return cell_new * 2**N_VICTIMS + jnp.sum(jnp.where(now_done, bits, 0))

        nxt, reward, ends = dp.step_outcomes(self, params, states, jnp.zeros(lead + (1,)), index_of)

        types_in = jnp.asarray([_ALIVE_GOES_ON, _ALIVE_ENDS, _DEAD_GOES_ON, _DEAD_ENDS])
        types_out = jnp.asarray([_NONE_GOES_ON, _NONE_ENDS, -1, -1])
        kind = jnp.where(enters[..., None], types_in, types_out)  # (S, A, K)
        prob_class = jnp.where(kind < 0, _ZERO_CLASS, kind * (N_VICTIMS + 1) + n_unknown[:, None, None])
        return dp.DPModel(
            next_state=nxt,
            reward=reward,
            ends=ends,
            prob_class=prob_class.astype(jnp.int32),
            prob_table=self.dp_probabilities(params),
            start=(start.pos[0] * self.cols + start.pos[1]) * 2**N_VICTIMS,
        )

    def dp_probabilities(self, params) -> chex.Array:
        """(max_steps, 31) of ``dp.probability_dtype()``: row ``t`` holds the probability of
        each outcome class of a step from ``t`` to ``t + 1`` (``dp_model``'s formulas; class
        ``type * 5 + k`` for ``k`` unknown victims, the last class 0). For the oracle (SPEC 7)."""
        real = dp.probability_dtype()
        span = (params.death_max - params.death_min + 1).astype(real)

        def cdf(s):  # P(xi <= s) for xi ~ Uniform{death_min..death_max}
            count = jnp.clip(s - params.death_min + 1, 0, params.death_max - params.death_min + 1)
            # exactly 1 from death_max on (XLA may divide by a reciprocal: 41 / 41 < 1), so
            # the states the episode has left are exactly those with a zero denominator
            return jnp.where(s >= params.death_max, 1.0, count.astype(real) / span).astype(real)

        def powers(f):  # (T,) -> (T, N_VICTIMS + 1): f**0 .. f**N_VICTIMS, by multiplications
            return jnp.stack([f**j for j in range(N_VICTIMS + 1)], axis=-1)

        t = jnp.arange(self.max_steps, dtype=jnp.int32)
        f0, f1 = cdf(t), cdf(t + 1)
        f0k, f1k = powers(f0), powers(f1)  # F(t)**k, F(t+1)**k for k = 0..N_VICTIMS
        some = jnp.arange(N_VICTIMS + 1) >= 1  # k >= 1: some victim unknown
        # F(t+1)**(k-1): the other unknown victims all dead at t + 1 (unused for k = 0)
        others_dead = jnp.concatenate([jnp.ones_like(f1k[:, :1]), f1k[:, :-1]], axis=-1)
        before = 1.0 - f0k
        f1 = f1[:, None]
        num = jnp.stack(
            [
                1.0 - f1k,  # _NONE_GOES_ON
                f1k - f0k,  # _NONE_ENDS
                (1.0 - f1) * (1.0 - others_dead),  # _ALIVE_GOES_ON
                (1.0 - f1) * others_dead,  # _ALIVE_ENDS
                f1 * (1.0 - others_dead),  # _DEAD_GOES_ON
                f1k - f0k,  # _DEAD_ENDS
            ],
            axis=1,
        )  # (T, types, k)
        ok = (before > 0) & some
        p = jnp.where(ok[:, None, :], num / jnp.where(ok, before, 1.0)[:, None, :], 0.0)
        p = p.reshape(self.max_steps, _N_TYPES * (N_VICTIMS + 1))
        return jnp.concatenate([p, jnp.zeros((self.max_steps, 1), real)], axis=1)


def canonical_objects() -> np.ndarray:
    """(24, 2) object cells of SPEC 2's canonical map: victims, fires, obstacles."""
    grid = parse_ascii(CANONICAL_MAP)
    return np.concatenate([cells_of(grid, "H"), cells_of(grid, "F"), cells_of(grid, "O")])


def build(
    *, death_min: int = 20, death_max: int = 60, max_steps: int = 100, layout: str = "canonical"
):
    """The SAR env and its canonical params (SPEC 2). See ``immorl_jax.make``."""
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
