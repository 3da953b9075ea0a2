"""Resource Gathering (paper section 5.2.3; SPEC section 2; Barrett & Narayanan 2008).

5 x 5 grid, MO-Gymnasium's layout: home (4, 2) is the start, gold at (0, 2), gem at (1, 4),
enemies at (1, 2) and (0, 3). Two objectives, in the paper's order: ``[resources, enemy]``.

Two attack semantics, chosen by the traced flag ``params.attack_ends_episode``:

- the paper's (default, ``False``): each step that ends on an enemy cell is attacked with
  probability ``attack_prob`` (0.1): enemy reward -1, the carried resources are lost, the agent
  is put back home and the episode goes on. Entering home while carrying something ends the
  episode with ``resources = number carried``.
- MO-Gymnasium's (``True``): an attack ends the episode where it happened; reaching home ends
  the episode whatever is carried (``resources`` = number carried, possibly 0).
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
from immorl_jax.envs.base import N_ACTIONS, GridEnv, draw_cells

SIZE = 5
HOME = (4, 2)
GOLD, GEM, ENEMY_1, ENEMY_2 = 0, 1, 2, 3
CANONICAL_OBJECTS = ((0, 2), (1, 4), (1, 2), (0, 3))  # gold, gem, enemy, enemy
# A random layout's guarded corner and the corner's two neighbours, where the enemies stand.
CORNERS = ((0, 0), (0, SIZE - 1), (SIZE - 1, 0), (SIZE - 1, SIZE - 1))
CORNER_GUARDS = (((0, 1), (1, 0)), ((0, SIZE - 2), (1, SIZE - 1)),
                 ((SIZE - 2, 0), (SIZE - 1, 1)), ((SIZE - 2, SIZE - 1), (SIZE - 1, SIZE - 2)))


@struct.dataclass
class RGParams:
    """RG's layout and attack rules as arrays (paper section 5.2.3; SPEC 2)."""

    obj_pos: chex.Array  # (4, 2) int32: gold, gem, enemy, enemy
    terrain: chex.Array  # (5, 5) bool, all False (nothing blocks in RG)
    start: chex.Array  # (2,) int32 home
    attack_prob: chex.Array  # () float32 chance of an attack on an enemy cell
    attack_ends_episode: chex.Array  # () bool: MO-Gymnasium's semantics when True


@struct.dataclass
class RGState:
    """RG's state: the cell, what is carried, the step count and the end flags (SPEC 2)."""

    pos: chex.Array  # (2,) int32
    has_gold: chex.Array  # () bool
    has_gem: chex.Array  # () bool
    t: chex.Array  # () int32
    terminated: chex.Array  # () bool
    truncated: chex.Array  # () bool


@dataclasses.dataclass(frozen=True)
class ResourceGathering(GridEnv):
    """Resource Gathering (paper section 5.2.3; SPEC 2).

    - observation: int32 ``[row, col, has_gold, has_gem]`` (as MO-Gymnasium's); tabular index
      ``(row * 5 + col) * 4 + 2 * has_gold + has_gem`` (100 states).
    - action: 0 up, 1 down, 2 left, 3 right.
    - reward: float32 ``[resources, enemy]``; see the module docstring for when each is paid.
    - randomness: one uniform per step (the attack draw, used only on an enemy cell).
    """

    name: ClassVar[str] = "rg"
    params_type: ClassVar[type] = RGParams
    objective_names: ClassVar[Tuple[str, ...]] = ("resources", "enemy")
    n_step_uniforms: ClassVar[int] = 1
    goal_slots: ClassVar[Tuple[int, ...]] = (GOLD, GEM)
    min_coverage_set: ClassVar[int] = 2  # SPEC 2: a random layout keeps a trade-off
    # IM-MORL's mean learning steps at 2,500 episodes in docs/results (207,026), rounded
    equal_steps: ClassVar[int] = 207_000

    @property
    def n_states(self) -> int:
        """Cells x (has_gold, has_gem): SPEC 2's tabular state."""
        return self.n_cells * 4

    def objective_bounds(self, params):
        """resources: 0 to both (gold and gem); enemy: under the paper's semantics at most one
        attack a step (``-max_steps``), under MO-Gymnasium's the first attack ends the episode
        (-1). SPEC 2 gives both semantics."""
        worst_enemy = jnp.where(params.attack_ends_episode, jnp.float32(-1.0), -jnp.float32(self.max_steps))
        lo = jnp.stack([jnp.float32(0.0), worst_enemy])
        hi = jnp.asarray([2.0, 0.0], jnp.float32)
        return lo, hi

    def random_objects(self, key, params):
        """A random layout's cells (SPEC 2's ``layout="random"``; the rule is ours, in
        docs/decisions.md): one resource, gold or gem with even odds, in a corner drawn
        uniformly, the two enemies on that corner's two neighbours, so every route to it passes
        an enemy; the other resource on a free cell drawn uniformly.

        Why: RG has no time cost, so with a safe route to both resources one policy (collect
        both, never meet an enemy) is optimal at every preference. Uniform draws leave such a
        route in 99.4 % of layouts, as the canonical map does (``benchmarks/coverage_sets.py``);
        a guarded resource makes the agent choose between it and safety. Corners that touch
        the start are not drawn.
        """
        k_which, k_corner, k_other = jax.random.split(key, 3)
        corners = jnp.asarray(CORNERS, jnp.int32)  # (4, 2)
        guards = jnp.asarray(CORNER_GUARDS, jnp.int32)  # (4, 2, 2)
        cells = jnp.concatenate([corners[:, None], guards], axis=1)  # (4, 3, 2)
        usable = ~jnp.any(jnp.all(cells == params.start, axis=-1), axis=-1)
        c = jax.random.choice(k_corner, len(CORNERS), p=usable / jnp.sum(usable))
        corner, enemies = corners[c], guards[c]
        occupied = jnp.zeros_like(params.terrain).at[cells[c, :, 0], cells[c, :, 1]].set(True)
        other = draw_cells(k_other, self.free_cells(params, occupied), 1, self.cols)[0]
        gold_guarded = jax.random.bernoulli(k_which)
        gold = jnp.where(gold_guarded, corner, other)
        gem = jnp.where(gold_guarded, other, corner)
        return jnp.stack([gold, gem, enemies[0], enemies[1]]).astype(jnp.int32)

    def initial_state(self, u, params):
        """Home, carrying nothing (SPEC 2)."""
        return RGState(
            pos=params.start,
            has_gold=jnp.bool_(False),
            has_gem=jnp.bool_(False),
            t=jnp.int32(0),
            terminated=jnp.bool_(False),
            truncated=jnp.bool_(False),
        )

    def outcome(self, u, state, pos, slot, t, params):
        """SPEC 2's pick-up, attack and delivery rules (paper section 5.2.3), under either semantics."""
        gold = state.has_gold | (slot == GOLD)
        gem = state.has_gem | (slot == GEM)
        attacked = ((slot == ENEMY_1) | (slot == ENEMY_2)) & (u[0] < params.attack_prob)
        at_home = jnp.all(pos == params.start)
        carried = gold.astype(jnp.float32) + gem.astype(jnp.float32)
        mogym = params.attack_ends_episode

        # Paper: an attack empties the bag and sends the agent home; the episode goes on.
        lose = attacked & ~mogym
        pos = jnp.where(lose, params.start, pos)
        gold = gold & ~lose
        gem = gem & ~lose
        delivered = at_home & ~attacked & jnp.where(mogym, True, carried > 0)
        terminated = delivered | (attacked & mogym)
        reward = jnp.stack(
            [jnp.where(delivered, carried, 0.0), jnp.where(attacked, -1.0, 0.0)]
        ).astype(jnp.float32)
        new = state.replace(pos=pos, has_gold=gold, has_gem=gem)
        return new, reward, terminated

    def obs(self, state):
        """``[row, col, has_gold, has_gem]``, as MO-Gymnasium's (SPEC 2)."""
        return jnp.stack(
            [state.pos[0], state.pos[1], state.has_gold.astype(jnp.int32), state.has_gem.astype(jnp.int32)]
        )

    def state_index(self, obs):
        """The tabular index of ``(row, col, has_gold, has_gem)`` (SPEC 2)."""
        return (obs[0] * self.cols + obs[1]) * 4 + 2 * obs[2] + obs[3]

    def dp_model(self, params) -> dp.DPModel:
        """The oracle's model (SPEC 7): DP states are the 100 tabular states (cell, has_gold,
        has_gem); two outcomes per move, built by stepping this env with an attack draw of 0
        (attacked, when on an enemy cell; probability ``attack_prob``) and of just under 1 (not
        attacked; probability ``1 - attack_prob``). Off the enemy cells both outcomes coincide."""
        idx = jnp.arange(self.n_states, dtype=jnp.int32)
        cell, bag = idx // 4, idx % 4
        lead = (self.n_states, N_ACTIONS, 2)
        _, start = self.reset_from_uniforms(jnp.zeros((1,)), params)
        wide = lambda x: jnp.broadcast_to(x[:, None, None], lead + jnp.shape(x)[1:])  # noqa: E731
        states = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, lead + jnp.shape(x)), start)
        states = states.replace(
            pos=wide(jnp.stack([cell // self.cols, cell % self.cols], axis=-1)),
            has_gold=wide(bag // 2 == 1),
            has_gem=wide(bag % 2 == 1),
        )
        not_attacked = 1.0 - jnp.finfo(jnp.float32).epsneg  # the largest float32 below 1
        draws = jnp.asarray([0.0, not_attacked], jnp.float32)
        uniforms = jnp.broadcast_to(draws[None, None, :, None], lead + (1,))
        nxt, reward, ends = dp.step_outcomes(
            self, params, states, uniforms, lambda s, new, obs: self.state_index(obs)
        )
        p = jnp.asarray(params.attack_prob).astype(dp.probability_dtype())
        return dp.DPModel(
            next_state=nxt,
            reward=reward,
            ends=ends,
            prob_class=jnp.broadcast_to(jnp.arange(2, dtype=jnp.int32), lead),
            prob_table=jnp.stack([p, 1.0 - p])[None, :],
            start=self.state_index(self.obs(start)).astype(jnp.int32),
        )


def build(
    *,
    attack_ends_episode: bool = False,
    attack_prob: float = 0.1,
    max_steps: int = 100,
    layout: str = "canonical",
):
    """The RG env and its canonical params (SPEC 2). See ``immorl_jax.make``."""
    if not isinstance(attack_ends_episode, (bool, np.bool_)):
        raise ValueError(f"attack_ends_episode must be True or False, got {attack_ends_episode!r}")
    validation.check_unit_interval("attack_prob", attack_prob)
    params = RGParams(
        obj_pos=jnp.asarray(CANONICAL_OBJECTS, dtype=jnp.int32),
        terrain=jnp.zeros((SIZE, SIZE), dtype=bool),
        start=jnp.asarray(HOME, dtype=jnp.int32),
        attack_prob=jnp.float32(attack_prob),
        attack_ends_episode=jnp.bool_(attack_ends_episode),
    )
    env = ResourceGathering(rows=SIZE, cols=SIZE, max_steps=max_steps, layout=layout)
    return env, params
