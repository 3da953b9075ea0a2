"""The grid-world API shared by Deep Sea Treasure, Resource Gathering and Search and Rescue.

Paper section 5.2 describes three grid worlds with four one-cell moves; ``shared/SPEC.md`` section 2
fixes their details. Every env here is an immutable (hashable) dataclass holding only what sets
shapes and loop lengths (grid size, ``max_steps``, the layout mode); every number lives in a
``flax.struct`` params pytree, so layouts and reward magnitudes can be ``vmap``-ed and changed
mid-run without recompiling. The API, for every env::

    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated = env.step(key, state, action, params)

``reward`` is a float32 vector with one entry per objective in the paper's order. Actions follow
MO-Gymnasium: 0 up, 1 down, 2 left, 3 right. Moving off the grid or into a blocked cell leaves
the agent in place (the step still costs its time penalty). Stepping an episode that has already
ended is a no-op: the state is unchanged, the reward is zero and the end flags stay set.

Randomness: ``step``/``reset`` draw ``n_step_uniforms``/``n_reset_uniforms`` uniform numbers
from their key and call ``step_from_uniforms``/``reset_from_uniforms``. Learners call the
``*_from_uniforms`` forms with numbers drawn in blocks (much cheaper than one ``jax.random``
call per step on a CPU), and tests feed them the same draws a reference implementation makes.

Layouts: every object (a treasure, a resource, an enemy, a victim, a fire, an obstacle) is one
row of ``params.obj_pos``; its kind is fixed by its slot. Terrain that never moves (DST's rock)
is a boolean grid. ``immorl_jax.envs.layouts`` draws random layouts and relocates objects.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import ClassVar, Optional, Tuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import validation

N_ACTIONS = 4
ACTION_NAMES = ("up", "down", "left", "right")
# (row, col) deltas indexed by action code, as MO-Gymnasium's grid worlds.
MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int32)


def parse_ascii(rows: Tuple[str, ...]) -> np.ndarray:
    """Turns an ASCII map (row 0 first) into a (rows, cols) array of single characters (STYLE 1)."""
    width = {len(r) for r in rows}
    if len(width) != 1:
        raise ValueError(f"ASCII map rows must all have the same width, got widths {sorted(width)}")
    return np.array([list(r) for r in rows])


def cells_of(grid: np.ndarray, char: str) -> np.ndarray:
    """(n, 2) int32 positions of ``char`` in row-major order."""
    return np.argwhere(grid == char).astype(np.int32)


@struct.dataclass
class GridTables:
    """A layout as lookups (``env.tables(params)``), built from ``params`` by the move rules (SPEC 2).

    ``next_cell[cell * 4 + action]`` is the cell a move leads to (the same cell at an edge or
    in front of a blocked cell); ``slot[cell]`` is the object on a cell, ``n_objects`` for
    none. One gather each instead of comparing the agent with every object, which is cheaper
    in S-QL's batched loop (the timings are in ``benchmarks/README.md``).
    """

    next_cell: chex.Array  # (n_cells * 4,) int32
    slot: chex.Array  # (n_cells,) int32


@dataclasses.dataclass(frozen=True)
class GridEnv(abc.ABC):
    """Base class: the move/blocking mechanics and the public ``reset``/``step`` (SPEC 2).

    A new env is a frozen dataclass subclass (``rows``, ``cols`` and any other static field) and
    a builder ``build(**overrides) -> (env, params)`` registered by name
    (``immorl_jax.envs.register``). What a subclass provides:

    - class constants: ``name`` (its registered name), ``params_type`` (its params struct),
      ``objective_names`` (one per reward entry, in order), ``n_step_uniforms`` /
      ``n_reset_uniforms`` (the uniform draws a step / a reset uses), ``goal_slots`` (objects
      every layout draw keeps reachable from the start: random layouts and relocation need no
      other hook), ``blocking_slots`` (objects that block moves), ``stop_slots`` (objects that
      end the episode, so no path may pass through them), ``oracle_exact`` and
      ``oracle_bound_reason`` (below), ``min_coverage_set`` (the fewest coverage-set points a
      random layout may have; it needs a ``dp_model``), ``equal_steps`` (the step budget of the
      report's comparison at equal experience, or None);
    - the params, a ``flax.struct`` dataclass of arrays with at least ``obj_pos`` ((n, 2)
      int32 object cells, one row per object slot), ``terrain`` ((rows, cols) bool cells that
      never move and block) and ``start`` ((2,) int32 start cell): the move tables, layouts,
      relocation, renders and ``check_params`` read these;
    - the state, a ``flax.struct`` dataclass with at least ``pos`` ((2,) int32), ``t`` (()
      int32 steps taken), ``terminated`` and ``truncated`` (() bool), every leaf int32 or bool
      (the vector adapter packs states into int32);
    - the hooks: ``initial_state(u, params)`` (the start state from the reset uniforms),
      ``outcome(u, state, pos, slot, t, params) -> (state, reward, terminated)`` (what arriving
      at a cell does: ``step_from_uniforms`` has already applied the move and sets ``t`` and
      the end flags itself), ``obs(state)`` (an int32 vector ``[row, col, 0/1 flags...]``),
      ``state_index(obs)`` (the tabular index, 0 .. ``n_states - 1``), ``n_states`` and
      ``objective_bounds(params)`` (bounds of every episode return, every layout: they scale
      hypervolume, the optimistic initial Q, TLO's thresholds and the predictor's targets);
    - optionally ``random_objects(key, params)``, a random layout's object cells (default:
      each object on a distinct free cell drawn uniformly; RG guards a resource with its
      enemies), and ``dp_model(params) -> immorl_jax.envs.dp.DPModel``, the env's own finite
      model, for the oracle (``immorl_jax.oracle``) and so the normalized scores; an env without
      one runs every method and metric, and its results carry no oracle and no scores.

    ``oracle_exact``: whether the oracle's value (the optimum over every policy, the step
    count's included, on the ``dp_model``) is what a tabular learner on ``state_index`` can
    reach (DST, RG), or only an upper bound of it (SAR: the learner sees neither the step
    count nor the victims found dead). The report marks a bound, with
    ``oracle_bound_reason``.

    Attributes:
        rows, cols: grid size (static; sets shapes).
        max_steps: an episode is truncated after this many steps (static).
        layout: ``"canonical"`` (the paper's map for every run) or ``"random"`` (each run draws
            object positions from its key); see ``immorl_jax.envs.layouts``.

    The bounds of the objectives' returns are not attributes but functions of ``params``
    (``objective_bounds(params)``), since the rewards live there: change a reward in params and
    the hypervolume scaling, the optimistic initial Q, TLO's thresholds and the predictor's
    targets move with it.
    """

    rows: int
    cols: int
    max_steps: int = 100
    layout: str = "canonical"

    name: ClassVar[str] = "grid"
    params_type: ClassVar[type] = object  # the subclass's params struct
    objective_names: ClassVar[Tuple[str, ...]] = ()
    # The objective that pays -1 at every step (a step count), if any: a greedy rollout that
    # reaches ``max_steps`` without ending collects exactly -max_steps there (the report counts
    # such looping cells).
    time_objective: ClassVar[Optional[int]] = None
    n_step_uniforms: ClassVar[int] = 0
    n_reset_uniforms: ClassVar[int] = 0
    # Object slots (rows of params.obj_pos) that must stay reachable from the start, and those
    # that block movement. Both are index tuples fixed by the subclass's canonical map.
    goal_slots: ClassVar[Tuple[int, ...]] = ()
    blocking_slots: ClassVar[Tuple[int, ...]] = ()
    # Slots that end the episode when entered, so no path to another goal may pass through them.
    stop_slots: ClassVar[Tuple[int, ...]] = ()
    # Whether the oracle's value is a tabular learner's optimum (True) or only a bound of it,
    # and why it is a bound (the report prints it: "oracle (a bound: <reason>)").
    oracle_exact: ClassVar[bool] = True
    oracle_bound_reason: ClassVar[str] = ""
    # The fewest points a random layout's exact coverage set may have (SPEC 2: a layout with
    # one optimal policy for every preference cannot tell coverage sets apart): a draw with
    # fewer is redrawn from the run's key (``experiments.layouts.run_layouts``). 1 screens nothing.
    min_coverage_set: ClassVar[int] = 1
    # The step budget of the report's comparison at equal experience
    # (``experiments.reproduce.equal_experience_jobs``): IM-MORL's mean learning steps at the
    # paper's 2,500 episodes on this env, measured on the committed full run. None: no such run.
    equal_steps: ClassVar[Optional[int]] = None

    LAYOUTS: ClassVar[Tuple[str, ...]] = ("canonical", "random")

    def __post_init__(self):
        validation.check_positive_int("max_steps", self.max_steps)
        validation.check_choice("layout", self.layout, self.LAYOUTS)

    # ----------------------------------------------------------------- static description
    @property
    def n_objectives(self) -> int:
        """M, the reward vector's length: one entry per objective, in the paper's order (SPEC 2)."""
        return len(self.objective_names)

    @property
    def n_actions(self) -> int:
        """Actions (the Q-table's second axis); every grid world here has the four moves (SPEC 2)."""
        return N_ACTIONS

    @property
    def n_cells(self) -> int:
        return self.rows * self.cols

    @property
    @abc.abstractmethod
    def n_states(self) -> int:
        """Number of tabular states (the Q-table's first axis; SPEC 2)."""

    @abc.abstractmethod
    def objective_bounds(self, params) -> Tuple[chex.Array, chex.Array]:
        """``(lo, hi)``, two (M,) float32 arrays: bounds of each objective's undiscounted episode
        return under ``params`` (its rewards), valid for every layout this env can produce.

        Used to scale hypervolume (SPEC 7), for the optimistic initial Q (SPEC 3), TLO's
        thresholds (SPEC 6) and the predictor's targets (SPEC 5). Traceable: under ``vmap``
        over stacked params it gives per-row bounds.
        """

    def return_bounds(self, params) -> Tuple[chex.Array, chex.Array]:
        """Bounds of a scalarized episode return ``w . R`` valid for every ``w`` on the simplex.

        A convex combination of the objectives lies between the smallest lower bound and the
        largest upper bound. See ``scalar_return_bounds`` for the tighter bounds of one ``w``.
        """
        lo, hi = self.objective_bounds(params)
        return jnp.min(lo), jnp.max(hi)

    def scalar_return_bounds(self, w: chex.Array, params) -> Tuple[chex.Array, chex.Array]:
        """``(w . lo, w . hi)``: the bounds of the scalarized return ``w . R`` for this ``w``.

        The reward predictor scales its targets into [0, 1] with these (SPEC 5): the worst and
        best return the objective bounds allow under the preference, so that the targets of
        different preferences spread over [0, 1] instead of crowding into the narrow band that
        the preference-free ``return_bounds`` leave them.
        """
        lo, hi = self.objective_bounds(params)
        return jnp.dot(w, lo), jnp.dot(w, hi)

    # ----------------------------------------------------------------- public API
    def check_params(self, params, *, batch: bool = False) -> None:
        """Checks ``params`` are this env's (from ``make``, ``layouts``, or a stack of them with
        ``batch``): the right struct, and a layout of this grid's size. A ``ValueError``
        instead of a shape error from deep inside a traced program."""
        if not isinstance(params, self.params_type):
            raise ValueError(
                f"params must be the {self.params_type.__name__} of a {self.name!r} env "
                f"(immorl_jax.make({self.name!r}) returns them), got {type(params).__name__}"
            )
        terrain = jnp.shape(params.terrain)
        lead = terrain[:-2]
        if terrain[-2:] != (self.rows, self.cols) or len(lead) != int(batch):
            want = f"(n, {self.rows}, {self.cols})" if batch else f"({self.rows}, {self.cols})"
            raise ValueError(
                f"params.terrain must have shape {want} for this {self.rows} x {self.cols} "
                f"{self.name!r} env, got {terrain}; were the params made for another env?"
            )
        for f in dataclasses.fields(params):  # a NaN reward would spread silently through Q
            value = getattr(params, f.name)
            if jnp.issubdtype(jnp.result_type(value), jnp.floating):
                validation.check_finite(f"params.{f.name}", value)

    def reset(self, key: chex.PRNGKey, params):
        """Starts an episode (SPEC 2's API). Returns ``(obs, state)``."""
        u = jax.random.uniform(key, (max(self.n_reset_uniforms, 1),))
        return self.reset_from_uniforms(u, params)

    def step(self, key: chex.PRNGKey, state, action, params):
        """One move (SPEC 2's API). Returns ``(obs, state, reward, terminated, truncated)``.

        A concrete out-of-range action raises ``ValueError``; inside traced code an
        out-of-range action moves nowhere (it still costs the step), as XLA cannot raise.
        """
        validation.check_actions("action", action)
        u = jax.random.uniform(key, (max(self.n_step_uniforms, 1),))
        return self.step_from_uniforms(u, state, action, params)

    def reset_from_uniforms(self, u: chex.Array, params):
        """``reset`` with its randomness given as ``n_reset_uniforms`` numbers in [0, 1)."""
        state = self.initial_state(u, params)
        return self.obs(state), state

    def step_from_uniforms(self, u: chex.Array, state, action, params, tables=None):
        """``step`` with its randomness given as ``n_step_uniforms`` numbers in [0, 1): the move
        rules and the ``max_steps`` truncation of SPEC 2.

        ``tables`` is ``self.tables(params)``; pass it when stepping many times with the same
        params (a learner's loop) so the lookups are built once, not every step.
        """
        if tables is None:
            tables = self.tables(params)
        action = jnp.asarray(action, jnp.int32)
        cell = state.pos[0] * self.cols + state.pos[1]
        valid = (action >= 0) & (action < N_ACTIONS)
        nxt = tables.next_cell[cell * N_ACTIONS + jnp.clip(action, 0, N_ACTIONS - 1)]
        new_cell = jnp.where(valid, nxt, cell)
        pos = jnp.stack([new_cell // self.cols, new_cell % self.cols]).astype(jnp.int32)
        t = state.t + 1
        moved, reward, terminated = self.outcome(u, state, pos, tables.slot[new_cell], t, params)
        # As Gymnasium's TimeLimit: the step that reaches max_steps is truncated even when it
        # also terminates (learners bootstrap on ~terminated, so this changes no update).
        truncated = t >= self.max_steps
        moved = moved.replace(t=t, terminated=terminated, truncated=truncated)
        # An episode that already ended stays as it was until reset.
        ended = state.terminated | state.truncated
        new_state = jax.tree_util.tree_map(lambda old, new: jnp.where(ended, old, new), state, moved)
        reward = jnp.where(ended, jnp.zeros_like(reward), reward)
        return (
            self.obs(new_state),
            new_state,
            reward,
            new_state.terminated,
            new_state.truncated,
        )

    def tables(self, params) -> "GridTables":
        """The layout as two lookups, so a step is two gathers (see ``GridTables``; SPEC 2)."""
        n_obj = params.obj_pos.shape[0]
        blocked = self.blocked_grid(params)
        rows, cols = jnp.divmod(jnp.arange(self.n_cells, dtype=jnp.int32), self.cols)
        pos = jnp.stack([rows, cols], axis=-1)  # (cells, 2)
        target = pos[:, None, :] + jnp.asarray(MOVES)[None, :, :]  # (cells, 4, 2)
        inside = (
            (target[..., 0] >= 0)
            & (target[..., 0] < self.rows)
            & (target[..., 1] >= 0)
            & (target[..., 1] < self.cols)
        )
        r = jnp.clip(target[..., 0], 0, self.rows - 1)
        c = jnp.clip(target[..., 1], 0, self.cols - 1)
        stay = ~inside | blocked[r, c]
        next_cell = jnp.where(stay, (rows * self.cols + cols)[:, None], r * self.cols + c)
        obj_cell = params.obj_pos[:, 0] * self.cols + params.obj_pos[:, 1]
        slot = jnp.full((self.n_cells,), n_obj, jnp.int32).at[obj_cell].set(
            jnp.arange(n_obj, dtype=jnp.int32)
        )
        return GridTables(next_cell=next_cell.reshape(-1).astype(jnp.int32), slot=slot)

    # ----------------------------------------------------------------- helpers for subclasses
    def blocked_grid(self, params) -> chex.Array:
        """(rows, cols) bool map of the cells an agent cannot enter (SPEC 2: a move into one stays put)."""
        grid = params.terrain
        if self.blocking_slots:
            pos = params.obj_pos[jnp.asarray(self.blocking_slots)]
            grid = grid.at[pos[:, 0], pos[:, 1]].set(True)
        return grid

    def free_cells(self, params, occupied: chex.Array) -> chex.Array:
        """(rows * cols,) bool: the cells an object may move to (SPEC 2: not terrain, not the
        start, not ``occupied``)."""
        free = ~params.terrain & ~occupied
        free = free.at[params.start[0], params.start[1]].set(False)
        return free.reshape(-1)

    def random_objects(self, key: chex.PRNGKey, params) -> chex.Array:
        """(n_objects, 2) int32: a random layout's object cells (SPEC 2's ``layout="random"``):
        every object on a distinct free cell, drawn uniformly (values and kinds kept by slot).
        A subclass may place its objects by a rule of its own (RG: enemies guard a resource)."""
        free = self.free_cells(params, jnp.zeros_like(params.terrain))
        return draw_cells(key, free, params.obj_pos.shape[0], self.cols)

    # ----------------------------------------------------------------- hooks of a subclass
    @abc.abstractmethod
    def initial_state(self, u, params):
        """The start state, given the ``n_reset_uniforms`` reset uniforms ``u`` (at least one
        number, unused when the env draws none)."""

    @abc.abstractmethod
    def outcome(self, u, state, pos, slot, t, params):
        """Arriving at ``pos`` (the cell holding object ``slot``, or ``n_objects`` for none) on
        step ``t`` (the count after this step), with the step's uniforms ``u``.

        Returns ``(state, reward, terminated)``: the state after arriving (``pos`` set, and
        whatever the arrival changes; ``step_from_uniforms`` sets ``t`` and the end flags), the
        (M,) float32 reward vector and whether the episode ends here: each env's reward and end
        rules of SPEC 2.
        """

    @abc.abstractmethod
    def obs(self, state) -> chex.Array:
        """The int32 observation vector of a state."""

    @abc.abstractmethod
    def state_index(self, obs: chex.Array) -> chex.Array:
        """The tabular index (0..n_states-1) of an observation (SPEC 2)."""


def draw_cells(key: chex.PRNGKey, free_flat: chex.Array, n: int, cols: int) -> chex.Array:
    """``n`` distinct cells drawn uniformly from the free ones (``free_flat``: (rows * cols,)
    bool), as (n, 2) int32 ``[row, col]``."""
    p = free_flat.astype(jnp.float32)
    idx = jax.random.choice(key, free_flat.shape[0], (n,), replace=False, p=p / jnp.sum(p))
    return jnp.stack([idx // cols, idx % cols], axis=-1).astype(jnp.int32)


def check_inputs(env, key=None, params=None, *, batch: bool = False, params_batch: Optional[bool] = False) -> None:
    """The checks an entry point makes on its env, key (or, with ``batch``, 1-D keys) and params
    (with ``params_batch=None`` either one layout or a stack of them): concrete values only, a
    traced caller checked its own."""
    if not isinstance(env, GridEnv):
        raise ValueError(f"env must be an environment from immorl_jax.make, got {type(env).__name__}")
    if key is not None:
        validation.check_key("keys" if batch else "key", key, batch=batch)
    if params is not None and validation.is_concrete(params):
        stacked = jnp.ndim(getattr(params, "terrain", 0)) == 3 if params_batch is None else params_batch
        env.check_params(params, batch=stacked)
