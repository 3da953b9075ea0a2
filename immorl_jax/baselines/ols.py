"""Optimistic Linear Support, OLS (Roijers et al. 2014; paper section 3.1.2; SPEC section 6):
the corner-weight geometry.

OLS builds a convex coverage set by solving, one at a time, the single-objective problems at
the *corner weights* of the current set's scalarized-value surface
``V(w) = max_i w . v_i`` over the simplex. ``corner_weights`` is that geometry as a numpy helper
for notebooks and tests; ``corners``, ``improvement_bound``, ``select``, ``add`` and ``ols``
are the same steps in JAX with fixed shapes (a coverage set of ``capacity`` masked slots, a
history of ``n_iter`` solved weights), so a batch of seeds ``vmap``s; ``train`` runs OLS with
S-QL as its single-objective solver (SPEC 6).

The loop (Roijers et al. 2014, Algorithm 1, with a fixed budget of ``n_iter`` solver calls):

1. the first M calls solve the one-hot weights (the extrema, infinite priority);
2. afterwards the queue is the set of corner weights of the current set's surface that have
   not been solved yet, each with its optimistic improvement bound: the largest ``w . v`` a
   vector ``v`` could reach without beating the set's value at any solved weight (an LP,
   solved exactly by enumerating its vertices for M <= 3), minus the set's value at ``w``;
   the corner with the largest bound is popped; OLS stops when no bound exceeds epsilon;
3. the solver's policy joins the set when it improves its weight's value by more than
   epsilon, and vectors no longer on the surface at any corner leave it.

Decisions: the queue is recomputed from the current set at each step (equivalent to updating
Roijers' queue, with bounds that use every solved weight so far); a new policy that finds the
set full after pruning is not added (``full`` in the records). When the queue empties before
the budget does (on a front of few policies it can empty after the first few calls), what the
remaining calls do is ``remainder``:

- ``"stop"`` (Roijers et al.: OLS has converged): they run but change nothing, so the run's
  clock (and the non-stationary moves) goes on, and their episodes are not used;
- ``"refine"``: they re-solve the solved weights in turn (round robin, in the order they were
  solved), the solver warm-started from the set's policy at the weight, and the result joins
  the set by step 3's own rule (it must improve the weight's value by more than epsilon;
  vectors off the surface leave). So the whole budget becomes experience the set may keep,
  spent on the weights OLS found to matter, rather than on weights it has shown cannot improve
  the set; the paper-budget preset uses it (the comparison is then one of equal experience);
- ``"random"`` (``RANDOM``, for the multi-policy methods ``methods.mpmoql`` and ``gpi_ls``, as
  morl-baselines' ``MPMOQLearning`` does when ``LinearSupport`` returns no weight): a call whose
  queue is empty solves a uniform random weight, and the queue is recomputed at every call,
  so a policy found at a random weight can open new corners.

How a solver's policy joins the set is ``add_rule``: ``"improvement"`` (``IMPROVEMENT``, step 3,
``add``: OLS's own rule), or ``"linear-support"`` (``LINEAR_SUPPORT``, ``add_linear_support``:
morl-baselines' ``LinearSupport.add_solution``, which the multi-policy methods follow): it joins
unless another policy beats it at every weight solved so far, and a policy it ties or beats at
every solved weight where that policy was the best leaves, so a later, longer-trained policy of
the same value takes its place.

For M <= 3 objectives no LP or vertex-enumeration library is needed: a corner of the surface
is a point of the simplex where M of the hyperplanes ``u = w . v_i`` (value planes) and
``w_j = 0`` (simplex faces), at least one of them a value plane, meet and where ``u`` equals
``V(w)``. ``corner_weights`` enumerates those intersections and keeps the ones on the surface.
"""

from __future__ import annotations

import itertools
from typing import Callable, Optional, Tuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import choices, validation
from immorl_jax.baselines import coverage_set
from immorl_jax.baselines.coverage_set import CoverageSet
from immorl_jax.envs.base import GridEnv
from immorl_jax.learners import budget, engine, nonstationary, sql
from immorl_jax.preferences import uniform_preference

TOLERANCE = 1e-9
REMAINDERS = ("stop", "refine")  # what the calls left after the queue empties do (see above)
RANDOM = "random"  # a third remainder, static only (the multi-policy methods'; see above)
IMPROVEMENT = "improvement"  # how a solver's policy joins the set (see above): OLS's rule,
LINEAR_SUPPORT = "linear-support"  # or morl-baselines' LinearSupport.add_solution
ADD_RULES = (IMPROVEMENT, LINEAR_SUPPORT)
CHOOSE_STREAM = 1  # a call's key folded with this: another weight selection's draws (GPI-LS's rollouts)
RANDOM_STREAM = 2  # and with this: the remainder's random weight (RANDOM)


def corner_weights(values) -> np.ndarray:
    """The corner weights of the upper surface of ``w -> max_i w . values[i]`` on the simplex
    (SPEC 6's OLS corner weights).

    Args:
        values: (n, M) value vectors (n >= 1, M >= 2), e.g. the coverage set's policy values.

    Returns:
        (k, M) float64 corner weights, duplicates removed, sorted lexicographically. The
        simplex vertices (the one-hot weights) are always corners.
    """
    v = np.asarray(values, np.float64)
    if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] < 2:
        raise ValueError(f"values must be an (n, M) array with n >= 1 and M >= 2, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values must be finite (no NaN or inf)")
    n, m = v.shape
    # Unknowns x = (w_1..w_M, u). Row i < n: value plane  w . v_i - u = 0;
    # row n + j: face  w_j = 0. The simplex row  sum(w) = 1  is always part of the system.
    planes = np.zeros((n + m, m + 1))
    planes[:n, :m], planes[:n, m] = v, -1.0
    planes[n:, :m] = np.eye(m)
    simplex = np.append(np.ones(m), 0.0)
    found = []
    for rows in itertools.combinations(range(n + m), m):
        if min(rows) >= n:  # faces only: u is left free
            continue
        a = np.vstack([planes[list(rows)], simplex])
        if abs(np.linalg.det(a)) < TOLERANCE:
            continue
        x = np.linalg.solve(a, np.append(np.zeros(m), 1.0))
        w, u = x[:m], x[m]
        if np.any(w < -1e-9):
            continue
        if u < np.max(v @ w) - 1e-9 * max(1.0, abs(u)):  # below the surface: not a corner
            continue
        found.append(np.clip(w, 0.0, 1.0) / np.clip(w, 0.0, 1.0).sum())
    unique = np.unique(np.round(np.array(found), 9), axis=0)
    return unique


# --------------------------------------------------------------------------- fixed-shape JAX
SOLVE_TOL = 1e-4  # relative tolerance of the float32 corner and vertex tests


def _combos(n: int, m: int, first_below: int) -> np.ndarray:
    """Static index table: the m-subsets of range(n) with at least one index < first_below."""
    rows = [c for c in itertools.combinations(range(n), m) if c[0] < first_below]
    return np.array(rows, np.int32).reshape(-1, m)


def _solve_all(a: chex.Array, b: chex.Array) -> Tuple[chex.Array, chex.Array]:
    """Solves the batch ``a x = b``; ``ok`` is False where a system is singular or ill-posed."""
    x = jnp.linalg.solve(a, b[..., None])[..., 0]
    resid = jnp.max(jnp.abs(jnp.einsum("cij,cj->ci", a, x) - b), axis=-1)
    scale = 1.0 + jnp.max(jnp.abs(b), axis=-1)
    ok = jnp.all(jnp.isfinite(x), axis=-1) & (resid <= SOLVE_TOL * scale)
    return jnp.where(ok[:, None], x, 0.0), ok


def corners(values: chex.Array, mask: chex.Array) -> Tuple[chex.Array, chex.Array]:
    """The candidate corner weights of the surface of the masked ``values`` (K, M), in JAX
    (SPEC 6).

    The same intersections as ``corner_weights`` with fixed shapes: every M-subset of the K
    value planes and M simplex faces with at least one value plane. Returns ``(w, valid)``:
    (C, M) weights and (C,) bool, valid where the subset meets in one point of the simplex on
    the surface (duplicates possible; invalid rows are zeros).
    """
    k, m = values.shape
    planes = jnp.concatenate([
        jnp.concatenate([values, -jnp.ones((k, 1))], axis=1),
        jnp.concatenate([jnp.eye(m), jnp.zeros((m, 1))], axis=1),
    ])  # (K + M, M + 1): w . v_i - u = 0, then w_j = 0
    usable = jnp.concatenate([mask, jnp.ones((m,), bool)])
    idx = _combos(k + m, m, k)
    simplex = jnp.broadcast_to(jnp.append(jnp.ones(m), 0.0), (idx.shape[0], 1, m + 1))
    a = jnp.concatenate([planes[idx], simplex], axis=1)
    b = jnp.broadcast_to(jnp.append(jnp.zeros(m), 1.0), (idx.shape[0], m + 1))
    x, ok = _solve_all(a, b)
    w, u = x[:, :m], x[:, m]
    on_simplex = jnp.all(w >= -SOLVE_TOL, axis=1)
    top = jnp.max(jnp.where(mask[None, :], w @ values.T, -jnp.inf), axis=1)
    on_surface = u >= top - SOLVE_TOL * (1.0 + jnp.abs(top))
    valid = ok & jnp.all(usable[idx], axis=1) & on_simplex & on_surface
    w = jnp.clip(w, 0.0, None)
    w = w / jnp.maximum(jnp.sum(w, axis=1, keepdims=True), 1e-12)
    return jnp.where(valid[:, None], w, 0.0), valid


def improvement_bound(
    w: chex.Array, solved_w: chex.Array, solved_value: chex.Array, solved_mask: chex.Array
) -> chex.Array:
    """The optimistic value at each weight of ``w`` (C, M) given the solved weights (N, M):
    SPEC 6's optimistic improvement bound, before the set's value is subtracted.

    ``max_v w . v`` subject to ``w_i . v <= solved_value[i]`` for every solved ``w_i``: the
    best any undiscovered policy could do at ``w`` without beating the set where the solver
    has already looked (Roijers et al. 2014, Theorem 8). The LP's maximum sits on a vertex of
    its feasible set, so the vertices (M-subsets of constraints met with equality, feasible
    for all) are enumerated. -inf where the LP has no vertex (fewer than M solved weights).
    """
    n, m = solved_w.shape
    idx = _combos(n, m, n)
    v, ok = _solve_all(solved_w[idx], solved_value[idx])
    slack = jnp.where(solved_mask[None, :], v @ solved_w.T - solved_value[None, :], -jnp.inf)
    feasible = ok & jnp.all(solved_mask[idx], axis=1) & jnp.all(
        slack <= SOLVE_TOL * (1.0 + jnp.abs(solved_value))[None, :], axis=1
    )
    return jnp.max(jnp.where(feasible[None, :], w @ v.T, -jnp.inf), axis=1)


@struct.dataclass
class OLSState:
    """OLS's loop state (SPEC 6): its coverage set, the weights solved so far, and whether the
    queue has emptied."""

    cs: CoverageSet
    solved_w: chex.Array  # (N, M) the weights handed to the solver so far
    solved_mask: chex.Array  # (N,) bool
    done: chex.Array  # () bool: the queue emptied (no corner's bound exceeds epsilon)


@struct.dataclass
class OLSRecords:
    """One row per OLS solver call (SPEC 6; leading axis: the ``n_iter`` calls)."""

    weight: chex.Array  # (N, M) the popped weight
    priority: chex.Array  # (N,) its improvement bound (inf for the extrema)
    active: chex.Array  # (N,) bool: OLS was still running (False once the queue emptied)
    refine: chex.Array  # (N,) bool: a call re-solving a solved weight (remainder="refine")
    random: chex.Array  # (N,) bool: a call at a uniform random weight (remainder="random")
    value: chex.Array  # (N, M) the solver's policy's vector value
    improvement: chex.Array  # (N,) w . value - V_S(w) before the call
    added: chex.Array  # (N,) bool: the policy joined the set
    full: chex.Array  # (N,) bool: it qualified but the set had no free slot
    info: object  # whatever the solver reports (S-QL: objects moved)
    # (N,) int32: the policies the weight selection measured before the call (GPI-LS: the GPI
    # policy at each corner, ``baselines.gpi``; OLS's own selection measures none) and the
    # environment steps of those rollouts
    evaluated: chex.Array
    select_steps: chex.Array
    # (N,) int32 environment steps of the call's S-QL episodes and of the greedy rollouts that
    # measured its policy (``train``'s solver; None for another solver)
    steps: chex.Array = None
    eval_steps: chex.Array = None
    episodes: chex.Array = None  # (N,) int32 of the call's S-QL episodes, those it finished


def select(state: OLSState, it: chex.Array, epsilon: chex.Array):
    """The weight OLS solves at call ``it`` (SPEC 6: one-hot weights first, then the corner of
    highest priority): ``(w, priority, go)`` (``go``: the queue is not empty)."""
    m = state.solved_w.shape[1]
    extremum = it < m
    cw, valid = corners(state.cs.value, state.cs.mask)
    at_solved = jax.vmap(lambda x: coverage_set.surface(state.cs, x))(state.solved_w)
    optimistic = improvement_bound(cw, state.solved_w, at_solved, state.solved_mask)
    delta = optimistic - jax.vmap(lambda x: coverage_set.surface(state.cs, x))(cw)
    seen = jnp.any(
        jnp.all(jnp.abs(cw[:, None, :] - state.solved_w[None, :, :]) < 1e-5, axis=-1) & state.solved_mask[None, :],
        axis=1,
    )
    delta = jnp.where(valid & ~seen, delta, -jnp.inf)
    j = jnp.argmax(delta)
    w = jnp.where(extremum, jax.nn.one_hot(jnp.minimum(it, m - 1), m), cw[j])
    priority = jnp.where(extremum, jnp.inf, delta[j])
    return w, priority, extremum | (delta[j] > epsilon)


def _kept(cs: CoverageSet, w, q, value, keep) -> Tuple[CoverageSet, chex.Array]:
    """The set of the slots ``keep`` marks, the old ``capacity`` slots then the newcomer
    (``keep[-1]``), kept slots first; and whether the newcomer found a slot."""
    capacity = cs.mask.shape[0]
    order = jnp.argsort(~keep, stable=True)[:capacity]  # kept slots first, the newcomer last
    pick = lambda old, new: jnp.concatenate([old, new[None]])[order]  # noqa: E731
    new = CoverageSet(
        q=pick(cs.q, q.astype(cs.q.dtype)), value=pick(cs.value, value),
        weight=pick(cs.weight, w), mask=keep[order],
    )
    return new, keep[-1] & jnp.any(order == capacity)


def add(cs: CoverageSet, w, q, value, epsilon) -> Tuple[CoverageSet, chex.Array, chex.Array, chex.Array]:
    """Adds the policy found at ``w`` if it improves ``V_S(w)`` by more than ``epsilon``
    (SPEC 6).

    Then prunes every vector that is on the surface at no corner, or Pareto-dominated by
    another (Roijers et al.: vectors optimal for no weight leave the set). Returns
    ``(cs, added, full, improvement)``.
    """
    improvement = w @ value - coverage_set.surface(cs, w)
    qualifies = improvement > epsilon
    values = jnp.concatenate([cs.value, value[None]])
    mask = jnp.concatenate([cs.mask, qualifies[None]])
    cw, valid = corners(values, mask)
    scal = jnp.where(mask[None, :], cw @ values.T, -jnp.inf)
    top = jnp.max(scal, axis=1, keepdims=True)
    on = (scal >= top - SOLVE_TOL * (1.0 + jnp.abs(top))) & valid[:, None]
    # A vector Pareto-dominated by another can still touch the surface where both score the
    # same (a corner on the face where they differ only in objectives weighted 0); it is of
    # no use at any weight, so it goes too.
    geq = jnp.all(values[:, None, :] >= values[None, :, :], axis=-1)
    gt = jnp.any(values[:, None, :] > values[None, :, :], axis=-1)
    dominated = jnp.any(geq & gt & mask[:, None], axis=0)  # [i]: some filled j dominates i
    keep = jnp.any(on, axis=0) & mask & ~dominated
    new, added = _kept(cs, w, q, value, keep)
    return new, added, qualifies & ~added, improvement


def add_linear_support(cs: CoverageSet, w, q, value, solved_w, solved_mask
                       ) -> Tuple[CoverageSet, chex.Array, chex.Array, chex.Array]:
    """Adds the policy found at ``w`` as morl-baselines' ``LinearSupport.add_solution`` does (the
    multi-policy methods' rule, ``LINEAR_SUPPORT``), over the weights solved so far
    (``solved_w`` where ``solved_mask``) and ``w``: the policy joins unless the set's value
    beats it at every one of them; a member leaves when at no such weight it is the set's best
    and the newcomer strictly below it. So a newcomer of the same value as a member (the same
    path, a longer-trained table) replaces it. Ties are within ``SOLVE_TOL`` (theirs compares
    float64 values exactly). Returns ``(cs, added, full, improvement)``, as ``add``.
    """
    improvement = w @ value - coverage_set.surface(cs, w)
    weights = jnp.concatenate([solved_w, w[None]])
    seen = jnp.concatenate([solved_mask, jnp.ones((1,), bool)])
    scal = jnp.where(cs.mask[None, :], weights @ cs.value.T, -jnp.inf)  # (weights, slots)
    top = jnp.max(scal, axis=1)  # the set's value at each weight (-inf for an empty set)
    mine = weights @ value
    tol = SOLVE_TOL * (1.0 + jnp.abs(top))
    qualifies = jnp.any(seen & (mine >= top - tol))
    best_there = scal >= (top - tol)[:, None]
    below = mine[:, None] < scal - tol[:, None]
    stays = jnp.any(seen[:, None] & best_there & below, axis=0) & cs.mask
    keep = jnp.concatenate([jnp.where(qualifies, stays, cs.mask), qualifies[None]])
    new, added = _kept(cs, w, q, value, keep)
    return new, added, qualifies & ~added, improvement


def ols(key, solve: Callable, cs0: CoverageSet, n_iter: int, epsilon, carry, remainder: str = "stop",
        choose: Optional[Callable] = None, add_rule: str = IMPROVEMENT):
    """OLS (SPEC 6) for ``n_iter`` solver calls (one traced ``scan``).

    Args:
        solve: ``solve(key, it, w, cs, carry, refine) -> (q, value, carry, info)``: the
            single-objective solver at weight ``w`` (S-QL in ``train``; value iteration in the
            tests); ``refine`` (a traced bool) is True on a call that re-solves a solved weight.
        cs0: the empty coverage set (its capacity and table shape).
        carry: threaded through ``solve`` (S-QL: the env's layout).
        remainder: what the calls left once the queue empties do, ``REMAINDERS`` or ``RANDOM``
            (module doc).
        choose: another weight selection, ``choose(state, it, epsilon, key, carry) -> (w,
            priority, go, evaluated, steps)`` (GPI-LS's, ``baselines.gpi.gpi_ls_select``:
            ``evaluated`` policies measured in ``steps`` environment steps); None: OLS's own
            (``select``).
        add_rule: how a solver's policy joins the set, one of ``ADD_RULES`` (module doc).

    Returns:
        ``(state, carry, records)``.
    """
    validation.check_positive_int("n_iter", n_iter)
    validation.check_choice("add_rule", add_rule, ADD_RULES)
    validation.check_number("epsilon", epsilon, low=0.0)
    if isinstance(remainder, str):  # else a traced index into REMAINDERS (immorl_jax.choices)
        validation.check_choice("ols_remainder", remainder, REMAINDERS + (RANDOM,))
    randomizing = isinstance(remainder, str) and remainder == RANDOM
    refining = False if randomizing else choices.is_(remainder, REMAINDERS, "refine")
    m = cs0.value.shape[1]
    state = OLSState(
        cs=cs0, solved_w=jnp.zeros((n_iter, m), jnp.float32),
        solved_mask=jnp.zeros((n_iter,), bool), done=jnp.asarray(False),
    )

    def call(c, it):
        state, carry = c
        if choose is None:
            w, priority, go = select(state, it, epsilon)
            evaluated = select_steps = jnp.int32(0)
        else:
            k_choose = jax.random.fold_in(jax.random.fold_in(key, it), CHOOSE_STREAM)
            w, priority, go, evaluated, select_steps = choose(state, it, epsilon, k_choose, carry)
        # with RANDOM the queue is recomputed at every call (morl-baselines); else it stays empty
        active = go if randomizing else go & ~state.done
        refine = rand = jnp.asarray(False)
        if randomizing:
            rand = ~active
            k_random = jax.random.fold_in(jax.random.fold_in(key, it), RANDOM_STREAM)
            w = jnp.where(rand, uniform_preference(k_random, m), w)
        if refining is not False:
            # Calls are active until the first inactive one, so the solved weights fill slots
            # 0 .. n - 1 of solved_w and the refine calls start at call n: round robin over them.
            n = jnp.sum(state.solved_mask)
            refine = refining & ~active & (n > 0)
            w = jnp.where(refine, state.solved_w[(it - n) % jnp.maximum(n, 1)], w)
        # The solver runs even once OLS has stopped (its episodes keep the run's clock going,
        # and under vmap a branch would run anyway); with "stop" its result is then discarded.
        q, value, carry, info = solve(jax.random.fold_in(key, it), it, w, state.cs, carry, refine)
        if add_rule == LINEAR_SUPPORT:
            cs, added, full, improvement = add_linear_support(state.cs, w, q, value, state.solved_w,
                                                              state.solved_mask)
        else:
            cs, added, full, improvement = add(state.cs, w, q, value, epsilon)
        used = active | refine | rand
        cs = jax.tree_util.tree_map(lambda a, b: jnp.where(used, a, b), cs, state.cs)
        solved = active | rand  # a random weight is a solved weight too (its value bounds OLS's LP)
        state = OLSState(
            cs=cs,
            solved_w=state.solved_w.at[it].set(jnp.where(solved, w, 0.0)),
            solved_mask=state.solved_mask.at[it].set(solved),
            done=~active,
        )
        rec = OLSRecords(weight=w, priority=priority, active=active, refine=refine, random=rand, value=value,
                         improvement=improvement, added=added & used, full=full & used, info=info,
                         evaluated=jnp.where(solved, evaluated, 0),
                         select_steps=jnp.where(solved, select_steps, 0))
        return (state, carry), rec

    (state, carry), records = jax.lax.scan(call, (state, carry), jnp.arange(n_iter))
    return state, carry, records


def train(key, env: GridEnv, clk: nonstationary.Clock, params, hp: sql.SQLHyperparams, epsilon, *,
          n_calls: int, episodes_per_weight: int, eval_episodes: int, capacity: int,
          q_kind: str = "scalar", q_init: str = "zeros", warm_start: bool = False, remainder: str = "stop",
          choose: Optional[Callable] = None, plan: Optional[budget.Plan] = None,
          add_rule: str = IMPROVEMENT):
    """OLS training with S-QL as its solver (SPEC 6), one seed, traced.

    ``n_calls`` solver calls, each S-QL for ``episodes_per_weight`` episodes of the run's
    clock at the popped weight, from a fresh ``q_init`` table of ``q_kind`` (or, with
    ``warm_start`` and on a ``remainder="refine"`` call, from the set's best policy there), its
    policy's value the mean return of ``eval_episodes`` greedy rollouts; a coverage set of
    ``capacity`` slots. ``choose``: another weight selection than OLS's (``ols``'s argument;
    GPI-LS's, ``baselines.gpi``), its ``carry`` the layout in force; ``add_rule``: ``ols``'s
    (``ADD_RULES``). ``plan``: the run's budget
    over the ``n_calls`` calls (``learners.budget``; a step budget caps each call's steps), or
    None for ``episodes_per_weight`` episodes each at ``hp`` (``budget.episode_plan``).

    Returns:
        ``(cs, params, records)``: the coverage set, the layout after training, ``OLSRecords``
        (``info``: objects moved during each call's episodes; ``steps``, ``eval_steps``: the
        environment steps of its S-QL episodes and of its policy's measurement).
    """
    sql.check_inputs(key, env, params, hp)
    validation.check_number("ols_epsilon", epsilon, low=0.0)
    per = episodes_per_weight
    q_shape = sql.zero_q(env, q_kind).shape
    plan = budget.episode_plan(hp, n_calls, per) if plan is None else plan

    def solve(k, it, w, cs, params, refine):
        k_sql, k_eval = jax.random.split(k)
        fresh = sql.initial_q(env, q_kind, w, q_init, params)
        q0, slot = coverage_set.best(cs, w)
        if warm_start:
            q0 = jnp.where(slot >= 0, q0, fresh)
        elif choices.is_(remainder, REMAINDERS, "refine") is not False:
            q0 = jnp.where(refine & (slot >= 0), q0, fresh)
        else:
            q0 = fresh
        ran = engine.learn_and_measure(env, clk, (k_sql, k_eval), params, w, q0, plan.hp_of(it), it * per,
                                       plan.rows, eval_episodes, plan.capped)
        return ran.q, ran.value, ran.params, (ran.moved, jnp.sum(ran.stats.length), ran.eval_steps,
                                              budget.episodes_run(ran.stats))

    cs0 = coverage_set.empty(capacity, q_shape, env.n_objectives)
    state, params, records = ols(key, solve, cs0, n_calls, epsilon, params, remainder, choose, add_rule)
    moved, steps, eval_steps, episodes = records.info
    return state.cs, params, records.replace(info=moved, steps=steps, eval_steps=eval_steps, episodes=episodes)
