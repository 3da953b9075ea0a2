"""Per-run layouts and the non-stationary relocation (paper section 5.1.2; SPEC section 2).

The paper's 15 runs "differ in the distribution of objects"; in its non-stationary condition
"25% of them change their locations randomly every 100 episodes". Both are pure functions of
``(key, params)`` here, so they ``vmap`` over runs and run inside a compiled training loop.

Every draw keeps every goal (treasure, resource, victim) reachable from the start: a flood fill
checks the candidate layout and a rejected one is drawn again, up to ``MAX_TRIES`` times; in the
(practically impossible) case that every try fails, the layout given is kept unchanged.

A run's first layout also keeps its env's trade-off (SPEC 2): that screen needs the oracle, a
layer above the envs, so it lives in ``immorl_jax.experiments.layouts.run_layouts``.
Non-stationary moves (``relocate``) are not screened: the world is meant to change under the
learner.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp

from immorl_jax import validation
from immorl_jax.envs.base import GridEnv, check_inputs, draw_cells

MAX_TRIES = 64
RELOCATE_FRACTION = 0.25
# A run key is split in this many streams; the first draws the layout (methods.base.run_streams).
RUN_STREAMS = 4


def reachable_cells(env: GridEnv, params) -> chex.Array:
    """(rows, cols) bool: cells reachable from the start without entering a stop cell (SPEC 2's flood fill).

    A flood fill over the four moves, iterated until nothing changes. A stop cell (a DST
    treasure) can be reached but not passed through, so it is never expanded.
    """
    blocked = env.blocked_grid(params)
    stop = jnp.zeros_like(blocked)
    if env.stop_slots:
        pos = params.obj_pos[jnp.asarray(env.stop_slots)]
        stop = stop.at[pos[:, 0], pos[:, 1]].set(True)
    seed = jnp.zeros_like(blocked).at[params.start[0], params.start[1]].set(True)

    def grow(reach):
        expand = reach & ~stop
        nbr = jnp.zeros_like(reach)
        nbr = nbr.at[1:, :].set(nbr[1:, :] | expand[:-1, :])
        nbr = nbr.at[:-1, :].set(nbr[:-1, :] | expand[1:, :])
        nbr = nbr.at[:, 1:].set(nbr[:, 1:] | expand[:, :-1])
        nbr = nbr.at[:, :-1].set(nbr[:, :-1] | expand[:, 1:])
        return reach | (nbr & ~blocked)

    def cond(carry):
        reach, prev = carry
        return jnp.any(reach != prev)

    def body(carry):
        reach, _ = carry
        return grow(reach), reach

    reach, _ = jax.lax.while_loop(cond, body, (grow(seed), seed))
    return reach


def goals_reachable(env: GridEnv, params) -> chex.Array:
    """True when every goal object can be reached from the start (always, for an env without
    goal slots): SPEC 2's test that a layout is solvable."""
    if not env.goal_slots:
        return jnp.bool_(True)
    reach = reachable_cells(env, params)
    goals = params.obj_pos[jnp.asarray(env.goal_slots)]
    return jnp.all(reach[goals[:, 0], goals[:, 1]])


def _retry(env: GridEnv, key, params, propose):
    """Draws ``propose(key, params)`` until its goals are reachable; else keeps ``params``."""

    def cond(carry):
        tries, ok, _ = carry
        return (~ok) & (tries < MAX_TRIES)

    def body(carry):
        tries, _, _ = carry
        cand = propose(jax.random.fold_in(key, tries), params)
        return tries + 1, goals_reachable(env, cand), cand.obj_pos

    init = (jnp.int32(0), jnp.bool_(False), params.obj_pos)
    _, ok, obj_pos = jax.lax.while_loop(cond, body, init)
    return params.replace(obj_pos=jnp.where(ok, obj_pos, params.obj_pos))


def random_layout(env: GridEnv, key: chex.PRNGKey, params):
    """A random draw of the objects' cells (``env.random_objects``: by default each on a
    uniformly drawn free cell; values and kinds kept by slot), redrawn until every goal is
    reachable: SPEC 2's ``layout="random"``, the paper's runs that "differ in the distribution of
    objects" (section 5.1.2). ``experiments.layouts.run_layouts`` also screens the draw for a trade-off."""
    check_inputs(env, key, params)

    def propose(k, p):
        return p.replace(obj_pos=env.random_objects(k, p))

    return _retry(env, key, params, propose)


def relocate(env: GridEnv, key: chex.PRNGKey, params, fraction: float = RELOCATE_FRACTION):
    """The non-stationary move: ``ceil(fraction * n_objects)`` objects jump to free cells.

    The objects are drawn uniformly without replacement; each lands on a distinct cell that
    held no object before the move (SPEC section 2).
    """
    check_inputs(env, key, params)
    # static: it sets how many objects move, so it is a Python number, never traced
    validation.check_number("fraction", fraction, low=0.0, high=1.0, low_open=True, scalar=True)
    n = params.obj_pos.shape[0]
    n_move = math.ceil(fraction * n)

    def propose(k, p):
        k_which, k_where = jax.random.split(k)
        which = jax.random.permutation(k_which, n)[:n_move]
        occupied = jnp.zeros_like(p.terrain).at[p.obj_pos[:, 0], p.obj_pos[:, 1]].set(True)
        cells = draw_cells(k_where, env.free_cells(p, occupied), n_move, env.cols)
        return p.replace(obj_pos=p.obj_pos.at[which].set(cells))

    return _retry(env, key, params, propose)


def initial_layout(env: GridEnv, key: chex.PRNGKey, params):
    """A run's layout: ``params`` for ``layout="canonical"``, a random draw for ``"random"`` (SPEC 2)."""
    if env.layout == "random":
        return random_layout(env, key, params)
    return params


def run_layout_key(run_key: chex.PRNGKey) -> chex.PRNGKey:
    """The layout's stream of a run key (the first of its ``RUN_STREAMS``; SPEC 7: every method
    of run i draws the same layout)."""
    return jax.random.split(run_key, RUN_STREAMS)[0]
