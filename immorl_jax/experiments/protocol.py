"""The train/test protocol shared by every method (paper section 5.1.2; SPEC section 7).

- ``test_preferences``: the ten uniform test preferences: by default one fixed set for every
  run and method, drawn once from ``test_preference_seed`` (SPEC 7: the paper's DST spread of
  +-2.8 is only possible with one set); with ``test_preference_draw="per-run"`` drawn from a
  stream of each *run's* key. The moves come from the run's key too, so every method of run i
  meets the same preferences and the same sequence of layouts.
- ``test_phase``: at each test preference the method picks its starting policy (``start``),
  and two measures are taken (SPEC 7):

  * **zero-shot**: the greedy value of that starting policy (``eval_episodes`` rollouts,
    epsilon 0, no learning) on the layout in force: what the coverage set itself is worth;
  * **adaptation**: the paper's ``test_episodes_per_preference`` episodes of continued S-QL
    from it; the method may update what it holds afterwards (``finish``: IM-MORL's bank keeps
    committing; OLS and TLO keep their coverage set frozen). S-QL runs on the run's clock
    (``learners.engine``: the zero-shot, adaptation and adapted rollouts are three segments of
    one traced loop), so the non-stationary condition's moves go on through the test phase;
  * **adapted**: the greedy value of the table those episodes leave (``eval_episodes``
    rollouts, epsilon 0, no learning, as zero-shot) on the layout in force when they end: what
    adaptation reached, on the scale of the oracle (the paper's median over epsilon-greedy
    episodes can never reach the greedy optimum).

  The zero-shot and adapted rollouts draw from streams of their own and do not advance the
  run's clock, so the adaptation episodes are those of a run without them.
- ``score``: the test phase's metrics per run (SPEC 7): the sum over the test preferences of
  the median scalarized episode return (Tables 5 and 7), the hypervolume of the mean vector
  returns scaled by the env's objective bounds (moocore; Tables 6 and 8), and the expected
  utility of those points over a uniform weight grid (as morl-baselines reports it; the paper
  has none).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, Dict, NamedTuple, Tuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import choices, metrics, parallel
from immorl_jax.envs.base import GridEnv
from immorl_jax.experiments.config import TEST_PREFERENCE_DRAWS
from immorl_jax.learners import engine, nonstationary, sql
from immorl_jax.learners.nonstationary import Clock
from immorl_jax.preferences import uniform_preference

# Streams folded out of a run's key (as learners.nonstationary.MOVES_STREAM), so that every
# method of a run sees the same test preferences.
TEST_PREFS_STREAM = 0x74657374  # "test"
TEST_LOOP_STREAM = 0x6C6F6F70  # "loop"
ZERO_SHOT_STREAM = 0x7A65726F  # "zero"
ADAPTED_STREAM = 0x61647074  # "adpt"


def test_preferences(run_key: chex.PRNGKey, n: int, n_objectives: int, draw: str = "per-run",
                     seed: int = 0) -> chex.Array:
    """(n, M) uniform test preferences (paper section 5.1.2, SPEC 7): with ``draw="fixed"``
    the one set drawn from ``seed``
    (the same for every run), with ``"per-run"`` the set of this run's key (the same for every
    method of the run). ``draw`` may be a traced index into ``TEST_PREFERENCE_DRAWS`` (inside a
    compiled run: ``immorl_jax.choices``): both sets are drawn and one selected."""
    def draw_from(base):
        keys = jax.random.split(jax.random.fold_in(base, TEST_PREFS_STREAM), n)
        return jax.vmap(lambda k: uniform_preference(k, n_objectives))(keys)

    fixed = choices.is_(draw, TEST_PREFERENCE_DRAWS, "fixed")
    if isinstance(fixed, bool):
        return draw_from(jax.random.key(seed) if fixed else run_key)
    return jnp.where(fixed, draw_from(jax.random.key(seed)), draw_from(run_key))


def fixed_test_preferences(n_objectives: int, n: int = 10, seed: int = 2018) -> np.ndarray:
    """The fixed set of test preferences (SPEC 7, ``test_preference_draw="fixed"``), as numpy: the
    numbers every run's program draws (under the library's PRNG mode, ``host.rng_mode``)."""
    from immorl_jax import host

    with host.rng_mode():
        return np.asarray(test_preferences(None, n, n_objectives, "fixed", seed))


@struct.dataclass
class TestRecords:
    """The test phase of one run (SPEC 7; leading axis: test preferences; seeds in front when
    batched)."""

    preference: chex.Array  # (T, M) the test preferences
    source: chex.Array  # (T,) int32 the starting policy (bank region or coverage-set slot; -1 fresh)
    scalar_return: chex.Array  # (T, E) undiscounted scalarized return of every test episode
    vector_return: chex.Array  # (T, M) mean vector return over the preference's episodes
    moved: chex.Array  # (T,) int32 objects moved during the preference's episodes
    zero_shot: chex.Array  # (T,) mean undiscounted scalarized return of the start policy's greedy rollouts
    zero_shot_vector: chex.Array  # (T, M) their mean vector return
    layout: chex.Array  # (T, n_objects, 2) int32 object cells the preference's first episode is played on
    adapted: chex.Array  # (T,) mean undiscounted scalarized return of the adapted table's greedy rollouts
    adapted_vector: chex.Array  # (T, M) their mean vector return
    adapted_layout: chex.Array  # (T, n_objects, 2) int32 object cells in force when the preference's episodes end


def test_phase(
    env: GridEnv,
    clk: Clock,
    run_key: chex.PRNGKey,
    params,
    held,
    start: Callable,
    finish: Callable,
    hp: sql.SQLHyperparams,
    static,
    acting: Callable = lambda w, params: w,
) -> Tuple[object, object, TestRecords]:
    """The test phase (SPEC 7) after ``static.n_episodes`` training episodes.

    Args:
        held: what the method holds (IM-MORL: its region bank; OLS, TLO: the coverage set).
        start: ``start(held, w, params) -> (q_init, source)``, the method's starting policy at
            ``w`` on the layout ``params`` in force.
        acting: ``acting(w, params)``, what the rollouts and S-QL act on at ``w``
            (``Method.acting``: ``w``, or TLO's thresholded rule).
        finish: ``finish(held, w, q, returns, params) -> held`` after the preference's
            episodes (``params``: the layout in force at their end).

    Returns:
        ``(params, held, records)``: the final layout, what the method holds at the end, and
        the ``TestRecords``.
    """
    prefs = test_preferences(run_key, static.test_preferences, env.n_objectives,
                             static.test_preference_draw, static.test_preference_seed)
    n_test = static.test_episodes_per_preference
    loop_key = jax.random.fold_in(run_key, TEST_LOOP_STREAM)
    zero_key = jax.random.fold_in(run_key, ZERO_SHOT_STREAM)
    adapted_key = jax.random.fold_in(run_key, ADAPTED_STREAM)
    # The zero-shot rollouts, the adaptation episodes and the adapted rollouts of a preference
    # are three segments of one traced S-QL body (``learners.engine``), not three inlined loops.
    n_eval = static.eval_episodes
    size = nonstationary.chunk_size(clk, n_test)
    n_chunks = n_test // size
    shape = engine.Shape(rows=max(size, n_eval), chunks=n_chunks)
    learn_hp, greedy_hp = sql.as_float32(hp), sql.greedy_hyperparams(hp)
    ZERO, ADAPT, ADAPTED = range(3)

    def one(carry, t):
        params, held = carry
        w = prefs[t]
        q0, source = start(held, w, params)
        first_episode = static.n_episodes + t * n_test
        keys = jnp.stack([jax.random.fold_in(k, t) for k in (zero_key, loop_key, adapted_key)])

        def plan(c, stage):
            in_force, adapted_q = c
            learning = stage == ADAPT
            # The zero-shot rollouts are played on the layout the preference's first episode is
            # played on: the move due before it is made (not kept: the adaptation segment makes
            # the same move itself, the same draw). The adapted ones on the layout in force when
            # the adaptation episodes end: no move.
            return engine.Segment(
                key=keys[stage], params=in_force, w=w, q=jnp.where(stage == ADAPTED, adapted_q, q0),
                hp=choices.where(learning, learn_hp, greedy_hp), first_episode=first_episode,
                episodes=jnp.where(learning, size, n_eval), chunks=jnp.where(learning, n_chunks, 1),
                moves=stage != ADAPTED, fold=learning & (n_chunks > 1),
            )

        def after(c, stage, ran):
            # the adaptation segment's layout and table; the greedy rollouts leave both alone
            return choices.where(stage == ADAPT, (ran.params, ran.q), c)

        (params, q), ran = engine.run(env, clk, shape, plan, after, (params, q0), 3, acting)
        zero, adapted = (jax.tree_util.tree_map(lambda x: x[i, 0, :n_eval], ran.stats) for i in (ZERO, ADAPTED))
        stats = engine.rows_of(jax.tree_util.tree_map(lambda x: x[ADAPT], ran.stats), n_chunks, size)
        first = jax.tree_util.tree_map(lambda x: x[ZERO], ran.params)
        held = finish(held, w, q, stats.scalar_return, params)
        rec = TestRecords(
            preference=w, source=source, scalar_return=stats.scalar_return,
            vector_return=jnp.mean(stats.vector_return, axis=0), moved=ran.moved[ADAPT],
            zero_shot=jnp.mean(zero.scalar_return), zero_shot_vector=jnp.mean(zero.vector_return, axis=0),
            layout=first.obj_pos, adapted=jnp.mean(adapted.scalar_return),
            adapted_vector=jnp.mean(adapted.vector_return, axis=0), adapted_layout=params.obj_pos,
        )
        return (params, held), rec

    (params, held), records = jax.lax.scan(one, (params, held), jnp.arange(static.test_preferences))
    return params, held, records


EU_DIVISIONS = 10  # expected utility over simplex_grid(M, 10): 11 weights for M=2, 66 for M=3
EARLY_EPISODES = 25  # adaptation's early measure: the mean of a preference's first 25 episodes (SPEC 7)


class RunTest(NamedTuple):
    """One run's test phase as a SPEC 7 metric reads it (numpy, float64)."""

    returns: np.ndarray  # (T, E) scalarized return of every test episode
    points: np.ndarray  # (T, M) mean vector return per test preference
    zero_shot: np.ndarray  # (T,) the start policies' greedy values
    objective_bounds: Tuple[np.ndarray, np.ndarray]  # env.objective_bounds(params)
    n_objectives: int


@dataclasses.dataclass(frozen=True)
class TestMetric:
    """A metric of the test phase (SPEC 7): ``fn(run: RunTest) -> float`` for one run;
    ``label`` is how tables print it."""

    label: str
    fn: Callable[[RunTest], float]


def early_adaptation(returns: np.ndarray) -> np.ndarray:
    """(T,) the mean scalarized return of each preference's first ``EARLY_EPISODES`` episodes:
    SPEC 7's early measure of adaptation."""
    return np.mean(returns[..., :EARLY_EPISODES], axis=-1)


# The test phase's metrics, in table order: a new one is a function (in ``metrics``) and an
# entry here. Every result then carries it per seed, with its mean and std.
TEST_METRICS: Dict[str, TestMetric] = {
    "sum_of_medians": TestMetric("sum of median rewards", lambda r: float(metrics.sum_of_medians(r.returns))),
    "hypervolume": TestMetric("hypervolume", lambda r: metrics.hypervolume(r.points, r.objective_bounds)),
    "expected_utility": TestMetric(
        "expected utility", lambda r: metrics.expected_utility(r.points, metrics.simplex_grid(r.n_objectives, EU_DIVISIONS))),
    # SPEC 7's two measures of what a method starts each test preference from: the greedy value
    # of the start policy (zero-shot), and the first 25 episodes of continued learning from it.
    "zero_shot": TestMetric("zero-shot sum", lambda r: float(np.sum(r.zero_shot))),
    "early_adaptation": TestMetric("first-25 sum", lambda r: float(np.sum(early_adaptation(r.returns)))),
}
METRICS = tuple(TEST_METRICS)


def score(test: TestRecords, objective_bounds, n_objectives: int) -> Dict[str, np.ndarray]:
    """The test phase's metrics per run from ``TestRecords`` (numpy, leading seed axis): the
    measures of paper Tables 5-8 and SPEC 7.

    ``objective_bounds`` is ``env.objective_bounds(params)`` for the run's rewards. Returns each
    of ``TEST_METRICS`` as a (seeds,) array and, per test preference ((seeds, T)),
    ``"per_preference_median"``, ``"per_preference_early"`` (first 25 episodes' mean) and
    ``"per_preference_zero_shot"``.
    """
    returns = np.asarray(test.scalar_return, np.float64)
    points = np.asarray(test.vector_return, np.float64)
    zero = np.asarray(test.zero_shot, np.float64)
    bounds = tuple(np.asarray(b, np.float64) for b in objective_bounds)
    runs = [RunTest(r, p, z, bounds, n_objectives) for r, p, z in zip(returns, points, zero)]
    out = {name: np.array([m.fn(run) for run in runs]) for name, m in TEST_METRICS.items()}
    out["per_preference_median"] = np.median(returns, axis=-1)
    out["per_preference_early"] = early_adaptation(returns)
    out["per_preference_zero_shot"] = zero
    return out


# ------------------------------------------------------------------ the oracle of a test phase
class _ClockFields(NamedTuple):
    """The fields of a run's static config that its clock and test phase's length depend on:
    the layouts program's key, so every method of the same runs shares one program."""

    n_episodes: int
    test_episodes_per_preference: int
    relocate_every: int
    relocate_fraction: float


@functools.lru_cache(maxsize=None)
def _layouts_program(env: GridEnv, static: _ClockFields):
    """``f(keys, params, layouts, nonstationary) -> (seeds, T, C, n_objects, 2)``: the object
    cells of every chunk of every test preference, replayed from the recorded first layouts
    with the run's own moves (``learners.nonstationary.chunk_layouts``)."""
    n_test = static.test_episodes_per_preference

    def one_run(key, params, layouts, flag):
        clk = nonstationary.clock(key, flag, static)
        size = nonstationary.chunk_size(clk, n_test)

        def one_pref(t, first):
            if n_test == size:
                return first[None]
            rest = nonstationary.chunk_layouts(
                env, clk, params.replace(obj_pos=first), static.n_episodes + t * n_test + size, n_test - size)
            return jnp.concatenate([first[None], rest])

        return jax.vmap(one_pref)(jnp.arange(layouts.shape[0]), layouts)

    return jax.jit(jax.vmap(one_run, in_axes=(0, None, 0, None)))


_ORACLE_MEMO: Dict[tuple, float] = {}  # (rule, env, layout, w) -> value: every method of a run shares them


def oracle_values(env: GridEnv, params, keys, config, test: TestRecords) -> Dict[str, np.ndarray]:
    """The exact references (SPEC 7, ``immorl_jax.oracle``) at every test preference of a batch
    of runs.

    ``test`` holds the runs' ``TestRecords`` (numpy, leading seed axis), ``keys`` their run
    keys. Returns (seeds, T) float64 arrays: ``"zero_shot"``, the optimum of the layout the
    preference's first episode is played on (what a zero-shot value is scored against);
    ``"adaptation"``, the mean over the preference's episodes of the optimum of the layout in
    force at each (non-stationary: recomputed after each move; stationary: the same number);
    ``"adapted"``, the optimum of the layout in force when the preference's episodes end (what
    the adapted greedy value is scored against); ``"random_zero_shot"`` and
    ``"random_adapted"``, the uniform random policy's exact value on those two layouts
    (``oracle.random_values``: the 0 of a cell score, where the oracle is its 1). Values already
    computed in this process (another method of the same runs) are reused, and a batch solved
    by an earlier run is read from the cache (``immorl_jax.oracle_store``).
    """
    from immorl_jax import host, oracle_store

    static = _ClockFields(*(getattr(config, f) for f in _ClockFields._fields))
    flag = jnp.float32(config.condition == "non-stationary")
    with host.rng_mode():  # the moves drawn as the run's program drew them
        layouts = np.asarray(_layouts_program(env, static)(keys, params, np.asarray(test.layout), flag))
    prefs = np.asarray(test.preference, np.float32)
    s, t, c = layouts.shape[:3]
    chunks = layouts.reshape(s * t * c, *layouts.shape[3:])
    ends = np.asarray(test.adapted_layout).reshape(s * t, *layouts.shape[3:])
    # rows: every chunk's layout, then each preference's layout at its episodes' end
    flat = np.concatenate([chunks, ends])
    ws = np.concatenate([np.broadcast_to(prefs[:, :, None, :], (s, t, c, prefs.shape[-1])).reshape(s * t * c, -1),
                         prefs.reshape(s * t, -1)])
    # everything of params but the object cells: rewards, death times, attack odds, ...
    tag = (env, b"".join(np.asarray(getattr(params, f.name)).tobytes()
                          for f in dataclasses.fields(params) if f.name != "obj_pos"))

    def solve(rule, rows_of):
        keys_of = [(rule, tag, flat[i].tobytes(), ws[i].tobytes()) for i in rows_of]
        todo = list(dict.fromkeys(k for k in keys_of if k not in _ORACLE_MEMO))
        if todo:
            index = {k: i for k, i in zip(keys_of, rows_of)}
            rows = [index[k] for k in todo]
            # built on the host (device broadcasts would compile a program per leaf shape)
            stack = parallel.broadcast_host(params, len(rows)).replace(obj_pos=flat[rows])
            _ORACLE_MEMO.update(zip(todo, oracle_store.values(rule, env, stack, ws[rows].astype(np.float64)).tolist()))
        return np.array([_ORACLE_MEMO[k] for k in keys_of], np.float64)

    n_chunks = s * t * c
    first = [i for i in range(n_chunks) if i % c == 0]  # each preference's zero-shot layout
    last = list(range(n_chunks, n_chunks + s * t))  # each preference's layout at its episodes' end
    v = solve("optimal", list(range(n_chunks)) + last)
    random = solve("random", first + last)
    return {"zero_shot": v[:n_chunks].reshape(s, t, c)[:, :, 0], "adaptation": v[:n_chunks].reshape(s, t, c).mean(axis=-1),
            "adapted": v[n_chunks:].reshape(s, t), "random_zero_shot": random[:s * t].reshape(s, t),
            "random_adapted": random[s * t:].reshape(s, t)}
