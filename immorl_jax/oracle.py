"""Exact optimal values by finite-horizon dynamic programming (SPEC section 7, the "oracle").

For a preference ``w`` on the simplex and a layout (an env's ``params``) the oracle is the best
*expected undiscounted scalarized return* ``E[sum_t w . r_t]`` that a policy can reach within
the episode cap ``env.max_steps`` (an episode is truncated at ``t = max_steps``, as
``GridEnv.step_from_uniforms`` does). It is the reference of every normalized score (SPEC 7).

The DP runs on the model each env builds of itself, ``env.dp_model(params)`` (a
``immorl_jax.envs.dp.DPModel``): DP states ``s``, the four moves ``a``, outcomes ``k`` with
probabilities ``p_t(s, a, k)`` that may depend on the step count ``t``. Backwards over the
steps, with ``V_T = 0`` at ``T = max_steps`` (the truncation)::

    Q_t(s, a) = sum_k p_t(s, a, k) [w . r(s, a, k) + (1 - ends(s, a, k)) V_{t+1}(next(s, a, k))]
    V_t(s) = max_a Q_t(s, a)                    value = V_0(start)

one ``lax.scan`` over ``t``, vectorised over states, actions and outcomes. The policy that
takes ``argmax_a Q_t(s, a)`` after ``t`` steps in DP state ``s`` reaches the value: the optimum
over every policy, those that look at the step count included (near the cap a stationary
policy can fall short of it; on DST's and RG's canonical maps it does not).

- DST: DP states are the cells, one outcome per move (deterministic): exact.
- RG: DP states are the 100 tabular states (cell, has_gold, has_gem), two outcomes per move
  (attacked with probability ``attack_prob`` on an enemy cell, or not), either attack
  semantics: exact.
- SAR: the death times are hidden, so the DP works on what the agent can know: the step count
  (the DP's time index), the cell, and per victim whether it is done (rescued, or its cell
  entered after its death: it then gave nothing) or still unknown; 81 x 16 = 1,296 states a
  step. The belief over the death times is a function of the step count and the unknown
  victims, so this state is Markov, and the DP is exact for policies that see the step count
  and remember which victims' cells they entered (``SearchAndRescue.dp_model`` gives the
  derivation and the outcome probabilities; rescued and found-dead victims are lumped into one
  status because neither can reward or prolong an episode again). A tabular learner sees only its
  cell and rescued mask, so for it the figure is an upper **bound**, reached only by a policy
  that knows more than it does.

Beside the optimum, the same model gives (SPEC 7):

- ``random_value(s)``: the uniform random policy's exact value, the same backup with the mean
  over the moves in place of the max (the 0 of a cell score, where the oracle is its 1);
- ``coverage_set``: the exact convex coverage set of a layout over a weight grid
  (``weight_grid``), the distinct undominated vector values of the optimal policies, each
  evaluated with vector rewards (``_vector_value``).

Precision: rewards are the env's float32, probabilities and the backup float64 (the programs
are traced and run under ``jax.enable_x64``, a setting scoped to the call), so the values carry
no float32 accumulation error: a DST value is its closed form to float64 rounding, where a
float32 backup drifts from it step by step.
"""

from __future__ import annotations

import collections
import functools
import itertools

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import parallel, validation
from immorl_jax.envs import base as envs_base
from immorl_jax.envs.dp import DPModel

# Traces of the batched program, per env (a test checks that a second batch of the same size
# runs the same compiled program).
_TRACES: collections.Counter = collections.Counter()


@struct.dataclass
class DPPolicy:
    """The DP's time-indexed solution for one layout and preference (``optimal_policy``;
    SPEC 7's oracle).

    Numpy arrays. ``q[t, s, a]`` is the best expected scalarized return from DP state ``s``
    after ``t`` steps when the next move is ``a``; ``action[t, s]`` is its argmax (the lowest action among
    ties); ``start`` the DP state of the reset, so the optimum is ``q[0, start].max()``. DP
    states: the env's tabular state index for DST and RG; for SAR ``SearchAndRescue.dp_model``'s
    ``cell * 16 + done-mask`` (not the tabular index: its mask is of victims done, rescued or
    found dead). Entries of a ``(t, s)`` the episode cannot be in are 0.
    """

    q: chex.Array  # (max_steps, S, 4) float64
    action: chex.Array  # (max_steps, S) int32
    start: chex.Array  # () int32

    @property
    def value(self) -> np.ndarray:
        """(max_steps, S) float64: ``V_t(s) = max_a q[t, s, a]``."""
        return np.max(self.q, axis=-1)


def _backup(model: DPModel, w: chex.Array, horizon: int, keep_q: bool, rule: str = "optimal"):
    """The backward scan: ``(V_0 (S,), Q (horizon, S, A) or None)`` for one model; ``rule``
    ``"optimal"`` backs up ``max_a Q`` (the oracle), ``"random"`` the mean over the four moves
    (the uniform random policy's value, by policy evaluation on the same model)."""
    chex.assert_rank(w, 1)
    f64 = jnp.float64
    scalar = model.reward.astype(f64) @ w.astype(f64)  # (S, A, K)
    table = model.prob_table.astype(f64)
    last_row = table.shape[0] - 1
    n_s = model.n_states
    # An ending outcome continues into a sink state whose value is 0.
    nxt = jnp.where(model.ends, n_s, model.next_state)
    fixed = table[0][model.prob_class] if last_row == 0 else None  # time-independent: once

    def step(v_next, t):
        p = fixed if fixed is not None else table[jnp.minimum(t, last_row)][model.prob_class]  # (S, A, K)
        v_sink = jnp.concatenate([v_next, jnp.zeros((1,), f64)])
        q = jnp.sum(p * (scalar + v_sink[nxt]), axis=-1)  # (S, A)
        v = jnp.max(q, axis=-1) if rule == "optimal" else jnp.mean(q, axis=-1)
        return v, (q if keep_q else None)

    v0 = jnp.zeros((n_s,), f64)
    return jax.lax.scan(step, v0, jnp.arange(horizon, dtype=jnp.int32), reverse=True)


def _value(env, params, w, rule: str = "optimal"):
    """The optimum (or, ``rule="random"``, the uniform random policy's value) of one layout and
    preference (pure JAX; vmaps)."""
    model = env.dp_model(params)
    v0, _ = _backup(model, w, env.max_steps, keep_q=False, rule=rule)
    return v0[model.start]


@functools.lru_cache(maxsize=None)
def _batched(env, rule: str = "optimal"):
    def batch(params, w):  # the rows of one device
        _TRACES[env if rule == "optimal" else (env, rule)] += 1
        # One pair after the other: a vmap streams every pair's model through each of the
        # max_steps steps, past a CPU's caches, where one pair's model stays in them
        # (benchmarks/README.md, ``oracle_speed.py``).
        return jax.lax.map(lambda pw: _value(env, *pw, rule=rule), (params, w))

    if rule != "optimal":  # a program of its own, under a name of its own in XLA's logs
        batch.__name__ = batch.__qualname__ = f"{rule}_batch"
    return parallel.sharded(batch)


@functools.lru_cache(maxsize=None)
def _policy_program(env):
    def solve(params, w):
        model = env.dp_model(params)
        _, q = _backup(model, w, env.max_steps, keep_q=True)
        return DPPolicy(q=q, action=jnp.argmax(q, axis=-1).astype(jnp.int32), start=model.start)

    return jax.jit(solve)


def _check_env(env) -> None:
    envs_base.check_inputs(env)
    if not callable(getattr(env, "dp_model", None)):
        raise ValueError(
            f"env {env.name!r} has no dp_model(params): the oracle needs the env's own model "
            "(an immorl_jax.envs.dp.DPModel)"
        )


def _check_one(env, params, w) -> np.ndarray:
    _check_env(env)
    env.check_params(params)
    validation.check_preference("w", w, env.n_objectives)
    if np.ndim(w) != 1:
        raise ValueError(f"w must be one preference of shape ({env.n_objectives},), got shape {np.shape(w)}")
    return np.asarray(w, np.float64)


def _run_x64(program, params, w):
    # The backup in float64 (module docstring); the setting is scoped to this call, and the
    # program is always traced under it, so it is one cache entry.
    with jax.enable_x64(True):
        return jax.tree_util.tree_map(np.asarray, program(params, w))


def _stack_one(params):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], params)


def optimal_value(env, params, w) -> float:
    """The oracle of one layout and preference (SPEC 7): the best expected undiscounted
    scalarized return within ``env.max_steps`` steps, by finite-horizon DP (module docstring).

    Exact for DST and RG; for SAR exact for policies that see the step count, so an upper
    bound on what a tabular learner can reach.

    Args:
        env: from ``immorl_jax.make``.
        params: one layout of that env (its ``params``, or a per-run layout).
        w: (M,) preference on the simplex.

    Returns:
        The value ``max E[sum_t w . r_t]`` (float).

    Raises:
        ValueError: an env that is not ours, params of another env, a ``w`` with the wrong
            number of entries, not finite, negative or not summing to 1.
    """
    w = _check_one(env, params, w)
    return float(_run_x64(_batched(env, "optimal"), _stack_one(params), w[None])[0])


def optimal_values(env, params, w) -> np.ndarray:
    """``optimal_value`` (SPEC 7's oracle) for a batch of (layout, preference) pairs in one
    compiled program.

    One compiled program per env and padded batch size (the next power of two, at least 8):
    other layouts or preferences of a batch of the same padded size run it again without
    recompiling. The batch is split over the local devices
    (``immorl_jax.parallel.sharded``; one XLA CPU device per core after
    ``immorl_jax.use_host_devices()``), and each device solves its pairs one after the other
    (``lax.map`` of the per-pair DP, which is pure JAX and ``vmap``s as well).

    Args:
        env: from ``immorl_jax.make``.
        params: a stack of n layouts (every leaf with a leading axis n, e.g.
            ``jax.tree_util.tree_map(lambda *x: jnp.stack(x), *layouts)``).
        w: (n, M) preferences on the simplex, row i for layout i.

    Returns:
        (n,) float64 optimal values.
    """
    return _values(env, params, w, "optimal")


def _values(env, params, w, rule: str) -> np.ndarray:
    _check_env(env)
    env.check_params(params, batch=True)
    validation.check_preference("w", w, env.n_objectives)
    n = int(jnp.shape(params.terrain)[0])
    if np.ndim(w) != 2 or np.shape(w)[0] != n:
        raise ValueError(
            f"w must have shape ({n}, {env.n_objectives}): one preference per layout of the "
            f"stack of {n}, got shape {np.shape(w)}"
        )
    # Batches are padded (repeating the last pair) to the next power of two, at least 8, so a
    # caller with batches of many sizes (one per results file) compiles a few programs, not one
    # per size; the padding is dropped.
    size = max(8, 1 << (n - 1).bit_length())
    # (on the host: padding device arrays would compile a program per leaf shape)
    pad = lambda x: np.concatenate([x, np.repeat(x[-1:], size - n, axis=0)])  # noqa: E731
    w64 = pad(np.asarray(w, np.float64))
    out = _run_x64(_batched(env, rule), jax.tree_util.tree_map(lambda x: pad(np.asarray(x)), params), w64)
    return np.asarray(out, dtype=np.float64)[:n]


def optimal_policy(env, params, w) -> DPPolicy:
    """The DP's time-indexed Q values and greedy actions for one layout and preference (the
    policy behind SPEC 7's oracle).

    For inspection and for following the optimal policy in the real env: after ``t`` steps in
    DP state ``s``, take ``action[t, s]``. For SAR the DP state needs the victims whose cells
    the policy has entered (``SearchAndRescue.dp_model``), and the value is a bound for
    tabular learners (see ``optimal_value``).

    Returns:
        A ``DPPolicy`` of numpy arrays: ``q`` (max_steps, S, 4) float64, ``action``
        (max_steps, S) int32, ``start`` (); S is the number of DP states (DST: 110 cells, RG:
        its 100 tabular states, SAR: 1,296 = 81 cells x 16 done-masks).
    """
    w = _check_one(env, params, w)
    return _run_x64(_policy_program(env), params, w)


# ------------------------------------------------------------------ the random reference


def random_value(env, params, w) -> float:
    """The uniform random policy's exact value for one layout and preference (SPEC 7's random
    reference, the 0 of every cell score): ``E[sum_t w . r_t]`` within ``env.max_steps``
    steps when every move is drawn uniformly from the four, by DP policy evaluation on the
    env's own model (``_backup`` with the mean over the moves in place of the max).

    Exact for every env, SAR included: the random policy looks at nothing, so what the DP
    state knows that a learner does not changes nothing. It is what a fresh table's greedy
    policy does, all its ties broken at random (the null method's zero-shot policy).

    Args and Raises: as ``optimal_value``.
    """
    w = _check_one(env, params, w)
    return float(_run_x64(_batched(env, "random"), _stack_one(params), w[None])[0])


def random_values(env, params, w) -> np.ndarray:
    """``random_value`` (SPEC 7's random reference) for a batch of (layout, preference)
    pairs in one compiled program, as ``optimal_values`` batches the oracle.

    Returns:
        (n,) float64 values.
    """
    return _values(env, params, w, "random")


# ------------------------------------------------------------------ the exact coverage set

# A weight with a zero entry leaves some objectives free: at w = (0, 1) every path to DST's
# last treasure is optimal, the longest included. Solving at a weight moved this far towards
# the uniform one breaks such ties towards the other objectives, so the policy taken is optimal
# at w and undominated (optimal for a weight with every entry positive).
TIE_BREAK = 1e-6
# Two vector values closer than this (relative to the objectives' ranges) are one point.
SAME_POINT = 1e-9


def _vector_value(model: DPModel, action: chex.Array, horizon: int) -> chex.Array:
    """``(M,)``: the vector value of the time-indexed policy ``action[t, s]`` from the start,
    by policy evaluation with the vector rewards on the same model (float64)."""
    f64 = jnp.float64
    reward = model.reward.astype(f64)  # (S, A, K, M)
    table = model.prob_table.astype(f64)
    last_row = table.shape[0] - 1
    n_s, m = model.n_states, reward.shape[-1]
    nxt = jnp.where(model.ends, n_s, model.next_state)
    rows = jnp.arange(n_s)

    def step(v_next, t):  # v_next: (S, M)
        a = action[t]  # (S,)
        p = table[jnp.minimum(t, last_row)][model.prob_class[rows, a]]  # (S, K)
        v_sink = jnp.concatenate([v_next, jnp.zeros((1, m), f64)])
        v = jnp.sum(p[..., None] * (reward[rows, a] + v_sink[nxt[rows, a]]), axis=1)  # (S, M)
        return v, None

    v0, _ = jax.lax.scan(step, jnp.zeros((n_s, m), f64), jnp.arange(horizon, dtype=jnp.int32), reverse=True)
    return v0[model.start]


def weight_grid(n_objectives: int, steps: int = 10) -> np.ndarray:
    """Every weight on the simplex whose entries are multiples of ``1 / steps``: 11 for two
    objectives, 66 for three (the default grid of ``coverage_set``; SPEC 7)."""
    n_objectives = validation.check_positive_int("n_objectives", n_objectives)
    steps = validation.check_positive_int("steps", steps)
    grid = [c for c in itertools.product(range(steps + 1), repeat=n_objectives) if sum(c) == steps]
    return np.asarray(grid, np.float64) / steps


def undominated(points) -> np.ndarray:
    """The distinct points of ``points`` ((n, M), maximising every objective) that no other
    point weakly dominates, in lexicographic order (SPEC 7: a coverage set's values)."""
    pts = validation.as_float_array("points", points)
    if pts.ndim != 2 or not len(pts):
        raise ValueError(f"points must be a non-empty (n, M) array, got shape {pts.shape}")
    scale = np.maximum(np.ptp(pts, axis=0), 1.0)
    tol = SAME_POINT * scale
    keep = []
    for i, p in enumerate(pts):
        if any(np.all(np.abs(p - pts[j]) <= tol) for j in keep):
            continue  # the same point again
        if any(np.all(q >= p - tol) and np.any(q > p + tol) for q in pts):
            continue  # dominated
        keep.append(i)
    return pts[sorted(keep, key=lambda i: tuple(pts[i]))]


def coverage_set(env, params, weights=None) -> np.ndarray:
    """The exact convex coverage set of one layout over a weight grid (SPEC 2 and 7): the
    distinct, undominated vector values of the DP-optimal policies at ``weights``.

    At each weight the oracle's time-indexed optimal policy (``optimal_policy``) is evaluated
    with vector rewards on the same model (policy evaluation, float64). Ties between optimal
    policies (a weight with a zero entry leaves objectives free) are broken towards the other
    objectives (``TIE_BREAK``), so every returned vector is undominated and its scalarized
    value at its weight is the oracle's. Linear weights reach only the convex hull's vertices:
    on DST's concave front, its two ends. For SAR the vectors are those of policies that see
    the step count (``optimal_value``: a bound for tabular learners).

    Args:
        env: from ``immorl_jax.make`` (with a ``dp_model``).
        params: one layout of that env.
        weights: (n, M) weights on the simplex; default ``weight_grid(M)`` (11 weights for two
            objectives, 66 for three).

    Returns:
        (k, M) float64: the coverage set's value vectors, in lexicographic order.

    Raises:
        ValueError: an env without a model, params of another env, or ``weights`` that is not
            an (n, M) array of preferences on the simplex with M the env's objectives.
    """
    _check_env(env)
    env.check_params(params)
    return coverage_sets(env, _stack_one(params), _grid_of(env, weights))[0]


@functools.lru_cache(maxsize=None)
def _vectors_program(env):
    def batch(params, weights):  # (n, ...) layouts, (n, k, M) weights: (n, k, M) vector values
        def one(pw):
            p, ws = pw
            model = env.dp_model(p)
            m = ws.shape[-1]

            def at(w):
                w_tie = (1.0 - TIE_BREAK) * w + TIE_BREAK / m
                _, q = _backup(model, w_tie, env.max_steps, keep_q=True)
                return _vector_value(model, jnp.argmax(q, axis=-1), env.max_steps)

            return jax.lax.map(at, ws)

        return jax.lax.map(one, (params, weights))

    batch.__name__ = batch.__qualname__ = "coverage_batch"
    return parallel.sharded(batch)


def _grid_of(env, weights) -> np.ndarray:
    m = env.n_objectives
    if isinstance(weights, str):
        validation.check_choice("weights", weights, ("extremes",))
        return np.eye(m)
    arr = weight_grid(m) if weights is None else validation.as_float_array("weights", weights)
    if arr.ndim != 2 or arr.shape[-1] != m or not len(arr):
        raise ValueError(f"weights must be an (n, {m}) array: one weight per row, {m} objectives for "
                         f"{env.name!r}, got shape {arr.shape}")
    validation.check_preference("weights", arr, m)
    return arr


def coverage_sets(env, params, weights=None) -> list:
    """``coverage_set`` (SPEC 2 and 7) of each layout of a stack of n layouts, in one compiled
    program per env and padded batch size (split over the local devices): a list of n (k_i, M)
    float64 arrays.

    ``weights`` as ``coverage_set``'s (default ``weight_grid(M)``), shared by every layout, or
    ``"extremes"``: only the M one-hot weights (each tie-broken as in ``coverage_set``). Their
    set has at least 2 points exactly when the coverage set over any grid has: a layout has one
    point exactly when one policy maximises every objective at once, and the one-hot optima
    are then that policy's vector. So a screen for a trade-off costs M DP solves a layout, not
    a grid's (``experiments.layouts.run_layouts``).
    """
    _check_env(env)
    env.check_params(params, batch=True)
    arr = _grid_of(env, weights)
    n = int(np.shape(params.obj_pos)[0])
    size = max(8, 1 << (n - 1).bit_length())  # padded as _values pads, for few programs
    pad = lambda x: np.concatenate([x, np.repeat(x[-1:], size - n, axis=0)])  # noqa: E731
    stack = jax.tree_util.tree_map(lambda x: pad(np.asarray(x)), params)
    ws = np.broadcast_to(np.asarray(arr, np.float64), (size, *arr.shape))
    vectors = _run_x64(_vectors_program(env), stack, ws)[:n]
    return [undominated(v) for v in vectors]


def coverage_set_sizes(env, params, weights=None) -> np.ndarray:
    """(n,) int: the number of points of each layout's coverage set (``coverage_sets``, same
    arguments; SPEC 2's screen of random layouts)."""
    return np.array([len(c) for c in coverage_sets(env, params, weights)], np.int64)
