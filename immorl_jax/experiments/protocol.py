"""The train/test protocol shared by every method (paper section 5.1.2; SPEC section 7).

- ``test_preferences``: the run's ten uniform test preferences. They and the moves are drawn
  from streams folded out of the *run's* key, so every method of run i meets the same ten
  preferences and the same sequence of layouts.
- ``test_phase``: each test preference held for ``test_episodes_per_preference`` episodes; the
  method picks its starting policy (``start``), S-QL keeps learning from it, and the method may
  update what it holds (``finish``: IM-MORL's bank keeps committing; OLS and TLO keep their
  coverage set frozen). S-QL runs through ``learners.nonstationary.segment``, so the
  non-stationary condition's moves go on through the test phase.
- ``score``: the test phase's metrics per run (SPEC 7): the sum over the test preferences of
  the median scalarized episode return (Tables 5 and 7), the hypervolume of the mean vector
  returns scaled by the env's objective bounds (moocore; Tables 6 and 8), and the expected
  utility of those points over a uniform weight grid (as morl-baselines reports it; the paper
  has none).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Dict, Tuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import metrics
from immorl_jax.envs.base import GridEnv
from immorl_jax.explorers.preferences import uniform_preference
from immorl_jax.learners import sql
from immorl_jax.learners.nonstationary import Clock, segment

# Streams folded out of a run's key (as learners.nonstationary.MOVES_STREAM), so that every
# method of a run sees the same test preferences.
TEST_PREFS_STREAM = 0x74657374  # "test"
TEST_LOOP_STREAM = 0x6C6F6F70  # "loop"


def test_preferences(run_key: chex.PRNGKey, n: int, n_objectives: int) -> chex.Array:
    """(n, M) uniform test preferences of a run: the same for every method of that run."""
    keys = jax.random.split(jax.random.fold_in(run_key, TEST_PREFS_STREAM), n)
    return jax.vmap(lambda k: uniform_preference(k, n_objectives))(keys)


@struct.dataclass
class TestRecords:
    """The test phase of one run (leading axis: test preferences; seeds in front when batched)."""

    preference: chex.Array  # (T, M) the test preferences
    source: chex.Array  # (T,) int32 the starting policy (bank region or coverage-set slot; -1 zeros)
    scalar_return: chex.Array  # (T, E) undiscounted scalarized return of every test episode
    vector_return: chex.Array  # (T, M) mean vector return over the preference's episodes
    moved: chex.Array  # (T,) int32 objects moved during the preference's episodes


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
) -> Tuple[object, object, TestRecords]:
    """The test phase (SPEC 7) after ``static.n_episodes`` training episodes.

    Args:
        held: what the method holds (IM-MORL: its region bank; OLS, TLO: the coverage set).
        start: ``start(held, w, params) -> (q_init, source)``, the method's starting policy at
            ``w`` on the layout ``params`` in force.
        finish: ``finish(held, w, q, returns) -> held`` after the preference's episodes.

    Returns:
        ``(params, held, records)``: the final layout, what the method holds at the end, and
        the ``TestRecords``.
    """
    prefs = test_preferences(run_key, static.test_preferences, env.n_objectives)
    n_test = static.test_episodes_per_preference
    loop_key = jax.random.fold_in(run_key, TEST_LOOP_STREAM)

    def one(carry, t):
        params, held = carry
        w = prefs[t]
        q0, source = start(held, w, params)
        params, q, stats, moved = segment(
            env, clk, jax.random.fold_in(loop_key, t), params, w, q0, hp,
            static.n_episodes + t * n_test, n_test,
        )
        held = finish(held, w, q, stats.scalar_return)
        rec = TestRecords(
            preference=w, source=source, scalar_return=stats.scalar_return,
            vector_return=jnp.mean(stats.vector_return, axis=0), moved=moved,
        )
        return (params, held), rec

    (params, held), records = jax.lax.scan(one, (params, held), jnp.arange(static.test_preferences))
    return params, held, records


EU_DIVISIONS = 10  # expected utility over simplex_grid(M, 10): 11 weights for M=2, 66 for M=3


@dataclasses.dataclass(frozen=True)
class TestMetric:
    """A metric of the test phase: ``fn(returns, points, objective_bounds, n_objectives)`` for
    one run (``returns`` (T, E) scalarized episode returns, ``points`` (T, M) mean vector
    returns, both float64) gives a float; ``label`` is how tables print it."""

    label: str
    fn: Callable[[np.ndarray, np.ndarray, Tuple[np.ndarray, np.ndarray], int], float]


# The test phase's metrics, in table order: a new one is a function (in ``metrics``) and an
# entry here. Every result then carries it per seed, with its mean and std.
TEST_METRICS: Dict[str, TestMetric] = {
    "sum_of_medians": TestMetric("sum of median rewards", lambda r, p, b, m: float(metrics.sum_of_medians(r))),
    "hypervolume": TestMetric("hypervolume", lambda r, p, b, m: metrics.hypervolume(p, b)),
    "expected_utility": TestMetric(
        "expected utility", lambda r, p, b, m: metrics.expected_utility(p, metrics.simplex_grid(m, EU_DIVISIONS))),
}
METRICS = tuple(TEST_METRICS)


def score(test: TestRecords, objective_bounds, n_objectives: int) -> Dict[str, np.ndarray]:
    """The test phase's metrics per run from ``TestRecords`` (numpy, leading seed axis).

    ``objective_bounds`` is ``env.objective_bounds(params)`` for the run's rewards. Returns each
    of ``TEST_METRICS`` as a (seeds,) array and ``"per_preference_median"`` as (seeds, T).
    """
    returns = np.asarray(test.scalar_return, np.float64)
    points = np.asarray(test.vector_return, np.float64)
    bounds = tuple(np.asarray(b, np.float64) for b in objective_bounds)
    out = {name: np.array([m.fn(r, p, bounds, n_objectives) for r, p in zip(returns, points)])
           for name, m in TEST_METRICS.items()}
    out["per_preference_median"] = np.median(returns, axis=-1)
    return out
