"""A run's first layout, screened for a trade-off (SPEC 2; paper section 5.1.1: the runs
"differ in the distribution of objects").

``run_layouts`` draws each run's layout (``envs.layouts.initial_layout`` from the run key's
layout stream) and screens it by the exact coverage set (``oracle.coverage_set_sizes``, read
from ``immorl_jax.oracle_store`` when an earlier run solved the same layouts): a draw with
fewer than ``env.min_coverage_set`` points is drawn again, from a stream of the same key. The
screen runs on the host before a run's program (one DP per objective and candidate, float64),
so a run's layout stays a function of its key, and the programs carry no DP. It sits above the
envs and the oracle, as it needs both.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from immorl_jax import host, oracle_store, parallel, validation
from immorl_jax.envs.base import GridEnv, check_inputs
from immorl_jax.envs.layouts import initial_layout, run_layout_key

# The stream of a run's layout key that the trade-off screen's redraws come from, and how many
# it tries (SPEC 2). Measured share of first draws that keep a trade-off: DST 89 %, SAR 70 %,
# RG (guarded) 100 % (benchmarks/coverage_sets.py), so 64 tries fail with odds below 1e-30.
TRADE_OFF_STREAM = 0x74726164  # "trad"
MAX_TRADE_OFF_TRIES = 64


@functools.lru_cache(maxsize=None)
def _draw_program(env: GridEnv):
    def draw(run_keys, params, attempt):  # attempt 0: the first draw; k > 0: the k-th redraw
        def one(run_key):
            key = run_layout_key(run_key)
            redraw = jax.random.fold_in(jax.random.fold_in(key, TRADE_OFF_STREAM), attempt)
            return initial_layout(env, jax.lax.cond(attempt == 0, lambda: key, lambda: redraw), params).obj_pos

        return jax.vmap(one)(run_keys)

    return jax.jit(draw)


_SCREENED: dict = {}  # (env, params, keys) -> obj_pos: every method of the same runs shares them


def run_layouts(env: GridEnv, run_keys, params):
    """Every run's initial layout, as ``params`` with a leading run axis (host arrays): SPEC 2's
    per-run layouts, the first thing of a run (``experiments.program`` passes them in).

    ``layout="canonical"``: ``params`` for every run. ``"random"``: each run's draw
    (``initial_layout`` from ``run_layout_key(run_key)``), screened for a trade-off when the env
    asks for one (``env.min_coverage_set`` > 1): a draw whose exact coverage set
    (``oracle.coverage_set_sizes``; for a minimum of 2 its one-hot form, M DP solves) has fewer
    points is drawn again from the same key's ``TRADE_OFF_STREAM`` (the k-th redraw from
    ``fold_in(fold_in(key, TRADE_OFF_STREAM), k)``), up to ``MAX_TRADE_OFF_TRIES`` times. A run
    whose first draw passes keeps it, so its numbers are those of a run without the screen.

    Raises:
        ValueError: a run found no layout with enough points in ``MAX_TRADE_OFF_TRIES`` tries (an
            env whose ``min_coverage_set`` its random layouts cannot meet).
    """
    validation.check_key("run_keys", run_keys, batch=True)
    n = run_keys.shape[0]
    rows = parallel.broadcast_host(params, n)
    if env.layout != "random":
        return rows
    check_inputs(env, params=params)
    data = np.asarray(jax.random.key_data(run_keys))
    memo = (env, tuple(np.asarray(x).tobytes() for x in jax.tree_util.tree_leaves(params)), data.tobytes())
    if memo not in _SCREENED:
        draw = _draw_program(env)
        with host.rng_mode():  # the streams every run's program draws with
            obj = np.array(draw(run_keys, params, jnp.int32(0)))
        minimum = env.min_coverage_set
        weights = "extremes" if minimum == 2 else None
        if minimum > 1:
            ok = oracle_store.coverage_set_sizes(env, rows.replace(obj_pos=obj), weights) >= minimum
            for attempt in range(1, MAX_TRADE_OFF_TRIES + 1):
                if ok.all():
                    break
                with host.rng_mode():
                    cand = np.asarray(draw(run_keys, params, jnp.int32(attempt)))
                todo = np.flatnonzero(~ok)
                # every run's candidate is sized, the same batch shape as the first draws', so
                # the screen compiles one program; only the runs still to pass take theirs
                sizes = oracle_store.coverage_set_sizes(env, rows.replace(obj_pos=cand), weights)[todo]
                obj[todo] = np.where((sizes >= minimum)[:, None, None], cand[todo], obj[todo])
                ok[todo] = sizes >= minimum
            if not ok.all():
                raise ValueError(
                    f"env {env.name!r}: {int((~ok).sum())} of {n} runs found no random layout whose coverage set "
                    f"has at least min_coverage_set={minimum} points in {MAX_TRADE_OFF_TRIES} redraws; lower "
                    "the env's min_coverage_set, or give it a random_objects rule that keeps a trade-off")
        _SCREENED[memo] = obj
    return rows.replace(obj_pos=_SCREENED[memo].copy())
