"""The one results schema: what a finished job leaves, in memory and on disk (``summarize``).

``experiments.jobs.run`` hands every finished job's rows here; ``store`` writes the dict this
makes, and a loaded file reads back equal to it. The metrics are SPEC 7's (``protocol.score``),
beside the oracle's exact values on the same layouts (``protocol.oracle_values``) and the
method's own records.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Dict, Optional

import jax
import numpy as np

from immorl_jax import parallel
from immorl_jax.experiments import program, protocol, store


def _aslist(x) -> list:
    """``x`` as nested lists; float32 values as their shortest decimal (which reads back as the
    same float32), so a results file holds no float64 noise digits."""
    x = np.asarray(x)
    if x.dtype == np.float32:
        short = [float(str(v)) for v in x.ravel()]  # str of a numpy float32: its shortest repr
        return np.array(short, dtype=object).reshape(x.shape).tolist()
    return x.tolist()


def records_arrays(result: dict) -> Dict[str, Dict[str, np.ndarray]]:
    """A result's ``records`` as numpy arrays, floats as the float32 they were computed in
    (their stored shortest decimals read back exactly): ``{"train" | "test" | "held": {field:
    array}}``."""
    def array(v):
        a = np.asarray(v)
        return a.astype(np.float32) if a.dtype.kind == "f" else a

    return {part: {f: array(v) for f, v in fields.items()} for part, fields in result["records"].items()}


def _tolists(tree) -> Dict[str, list]:
    return {f.name: _aslist(getattr(tree, f.name)) for f in dataclasses.fields(tree)}


_COVERAGE_MEMO: Dict[tuple, list] = {}  # (env, params, layouts) -> coverage sets: every method of the runs shares them


def _coverage_sets(env, params, cfg, test) -> Optional[list]:
    """Per run the exact coverage set (``oracle.coverage_sets``, through ``oracle_store``'s
    cache; as (k, M) lists) of the layout
    its first test preference is played on, for the utility losses (SPEC 7); None in the
    non-stationary condition, whose layouts move during the test phase."""
    if cfg.condition != "stationary":
        return None
    from immorl_jax import oracle_store

    first = np.ascontiguousarray(np.asarray(test.layout)[:, 0])
    memo = (env, tuple(np.asarray(x).tobytes() for x in jax.tree_util.tree_leaves(params)), first.tobytes())
    if memo not in _COVERAGE_MEMO:
        stack = parallel.broadcast_host(params, len(first)).replace(obj_pos=first)
        _COVERAGE_MEMO[memo] = [c.tolist() for c in oracle_store.coverage_sets(env, stack)]
    return _COVERAGE_MEMO[memo]


def summarize(job, env, params, out: program.MethodRun, seconds: float, group_size: int) -> dict:
    """A JSON-ready result of one job (an ``experiments.jobs.Job``) from its rows of ``MethodRun`` (numpy, leading seed axis):
    the one results schema, in memory and on disk, with SPEC 7's metrics and oracle values.

    Keys: ``schema``, ``hash``, ``label``, ``env``, ``method``, ``condition``, ``seeds``,
    ``key``, ``config`` (``IMMORLConfig.as_dict``: the method, the shared fields and the
    method's own; a file that holds every method's fields reads the same), ``objective_names``,
    ``objective_bounds`` (from the env's params), ``versions``, ``seconds`` (``group``: the wall
    time of the compiled call the job ran in, compilation included; ``group_size``: the
    configurations in it), ``metrics``
    (per-seed lists: the test phase's ``protocol.METRICS`` and the method's own, e.g.
    ``prediction_error``), ``mean`` and ``std`` of each (std with ddof 1; None for one seed),
    ``per_preference_median``, ``per_preference_early`` (the mean of the first 25 episodes) and
    ``per_preference_zero_shot`` (the start policy's greedy value), each (seeds, T);
    ``test_preferences`` ((T, M) for the fixed set, else (seeds, T, M)); ``oracle``
    (``protocol.oracle_values``: per test preference ``zero_shot`` and ``adaptation``, (seeds,
    T), and their per-seed sums ``zero_shot_sum``, ``adaptation_sum``); ``random`` (the
    uniform random policy's exact value on each zero-shot layout, ``zero_shot`` (seeds, T) and
    its per-seed sum ``zero_shot_sum``, and ``adapted`` on the layouts where the preferences'
    episodes end; None, like ``oracle``, for an env without a model); ``adapted``
    (``value`` (seeds, T) and ``vector`` (seeds, T, M): the greedy value of each preference's
    table after its adaptation episodes; the oracle's ``adapted`` is the optimum on the same
    layout); ``coverage_set`` (per seed the exact coverage set, (k, M), of the first test
    layout; stationary only, else None);
    ``episodes`` (per seed,
    the training's ``learning`` episodes and ``evaluation`` rollouts: ``Method.experience``;
    None for a method that does not report them); ``env_steps`` (the same, in environment
    steps: ``Method.env_steps``); ``records`` (``train``: the method's training
    records; ``test``: the test records but the per-episode returns; ``held``: the arrays the
    method keeps of what it holds) and the method's extra fields (``Method.summarize``: e.g.
    ``error_curve``, ``solver_calls``).
    """
    cfg = job.config
    method = cfg.method_object
    bounds = env.objective_bounds(params)
    s = protocol.score(out.test, bounds, env.n_objectives)
    per_seed = {m: s[m].tolist() for m in protocol.METRICS}
    own_metrics, extras = method.summarize(out.train)
    per_seed.update({k: _aslist(v) for k, v in own_metrics.items()})
    std = lambda v: float(np.std(v, ddof=1)) if len(v) > 1 else None  # noqa: E731
    keys = jax.random.split(jax.random.key(int(job.key)), job.seeds)
    # the oracle needs the env's own model (envs.dp); an env without one has no scores
    best = protocol.oracle_values(env, params, keys, cfg, out.test) if hasattr(env, "dp_model") else None
    used = method.experience(cfg.static, out.train)
    steps = method.env_steps(cfg.static, out.train)
    prefs = np.asarray(out.test.preference)
    if cfg.test_preference_draw == "fixed":
        prefs = prefs[0]
    result = {
        "schema": store.SCHEMA, "hash": job.hash, "label": job.label,
        "env": env.name, "method": cfg.method, "condition": cfg.condition,
        "seeds": job.seeds, "key": int(job.key), "config": cfg.as_dict(),
        "objective_names": list(env.objective_names),
        "objective_bounds": np.asarray(bounds, np.float64).tolist(),
        "versions": store.versions(),
        # One compiled program ran the whole group (with the other groups of its bundle, if it
        # ran in one: jobs.BUNDLE): that call's wall time, compilation included.
        "seconds": {"group": seconds, "group_size": group_size},
        "metrics": per_seed,
        "mean": {m: float(np.mean(v)) for m, v in per_seed.items()},
        "std": {m: std(v) for m, v in per_seed.items()},
        "per_preference_median": s["per_preference_median"].tolist(),
        "per_preference_early": s["per_preference_early"].tolist(),
        "per_preference_zero_shot": s["per_preference_zero_shot"].tolist(),
        "test_preferences": _aslist(prefs),
        # the environment episodes the training used, per seed (Method.experience)
        "episodes": None if used is None else {k: _aslist(np.asarray(v, np.int64)) for k, v in used.items()},
        # and their environment steps, per seed (Method.env_steps)
        "env_steps": None if steps is None else {k: _aslist(np.asarray(v, np.int64)) for k, v in steps.items()},
        # the greedy value of each preference's table after its adaptation episodes (SPEC 7)
        "adapted": {"value": _aslist(np.asarray(out.test.adapted, np.float64)),
                    "vector": _aslist(np.asarray(out.test.adapted_vector, np.float64))},
        "oracle": None if best is None else {
            "zero_shot": best["zero_shot"].tolist(), "adaptation": best["adaptation"].tolist(),
            "adapted": best["adapted"].tolist(),
            "zero_shot_sum": best["zero_shot"].sum(-1).tolist(), "adaptation_sum": best["adaptation"].sum(-1).tolist()},
        # the uniform random policy's exact value on the same layouts (SPEC 7's random reference)
        "random": None if best is None else {
            "zero_shot": best["random_zero_shot"].tolist(), "adapted": best["random_adapted"].tolist(),
            "zero_shot_sum": best["random_zero_shot"].sum(-1).tolist()},
        "coverage_set": None if best is None else _coverage_sets(env, params, cfg, out.test),
        "records": {
            "train": _tolists(out.train),
            # Every test field but the per-episode returns (10 x 250 a seed, most of a file's
            # size); their per-preference medians, all the metrics use of them, are above.
            # (and the layouts, kept as the oracle's values above)
            "test": {k: v for k, v in _tolists(out.test).items() if k not in ("scalar_return", "layout", "adapted_layout")},
            "held": {f: _aslist(v) for f, v in method.held_record(out.held).items()},
        },
    }
    for k, v in extras.items():
        if k in result:
            raise ValueError(f"method {method.name!r}: summarize's extra field {k!r} clashes with a results key")
        result[k] = _aslist(v) if isinstance(v, (np.ndarray, np.generic)) else v
    # As it will read back from its file (tuples as lists): a fresh result equals a loaded one.
    return json.loads(json.dumps(result))
