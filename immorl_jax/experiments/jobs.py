"""Configurations as jobs: run many of them, as few compiled programs as their shapes allow,
and keep every finished one on disk.

``run`` is the one way a study runs: ``experiment1``, ``experiment2``, ``reproduce``, the
ablations and the CLI all build jobs and hand them to it, and every result it returns or saves
has one schema (``summarize``), the same in memory and on disk.

A ``Job`` is one configuration: an env, a full ``IMMORLConfig`` (method and condition
included), a seed count and a master key. ``run(jobs)`` groups the jobs whose programs are the
same (same env, layout, seed count and static config: they differ only in traced numbers such
as alpha, a learning rate or the condition) and runs each group through **one compiled
program** (``program.program``), the group's seeds stacked on its batch axis. So the two
conditions of an (env, method) share one program, and a sweep over K values of a traced
hyperparameter is one compilation for K x seeds rows (run in calls of at most
``program.MAX_ROWS_PER_DEVICE`` rows per device). Every row is an independent run, so a job's
numbers do not depend on the company it ran in (tests/test_jobs.py checks this).

With ``out_dir``, each finished job is written by ``store.save`` as soon as its group returns,
and a job whose result already exists there (same ``store.config_hash``) is loaded, not rerun.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Callable, Dict, List, Optional, Sequence, Union

import jax
import jax.numpy as jnp
import numpy as np

from immorl_jax import envs, validation
from immorl_jax.experiments import program, protocol, store
from immorl_jax.experiments.config import FIELDS, IMMORLConfig, preset


@dataclasses.dataclass(frozen=True)
class Job:
    """One configuration: ``seeds`` runs of ``config`` on ``env``, keys ``split(key(key), seeds)``."""

    env: str
    config: IMMORLConfig
    seeds: int = 15
    key: int = 0
    label: str = ""  # a name for reports, e.g. "robustness=mean-std" (not hashed)

    def __post_init__(self):
        object.__setattr__(self, "env", envs.make(self.env)[0].name)  # canonical name; checks it
        if not isinstance(self.config, IMMORLConfig):
            raise ValueError(f"config must be an IMMORLConfig, got {type(self.config).__name__}")
        validation.check_positive_int("seeds", self.seeds)
        if isinstance(self.key, bool) or not isinstance(self.key, (int, np.integer)):
            raise ValueError(f"key must be an integer seed, got {self.key!r}")

    @property
    def hash(self) -> str:
        return store.config_hash(self.env, self.seeds, self.key, self.config)

    @property
    def name(self) -> str:
        return f"{self.env} {self.config.method} {self.config.condition}" + (f" [{self.label}]" if self.label else "")

    def program_key(self):
        """Jobs with equal keys run through one compiled program."""
        return (self.env, self.config.layout, self.config.static, self.seeds)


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


def summarize(job: Job, env, params, out: program.MethodRun, seconds: float, group_size: int) -> dict:
    """A JSON-ready result of one job from its rows of ``MethodRun`` (numpy, leading seed axis):
    the one results schema, in memory and on disk.

    Keys: ``schema``, ``hash``, ``label``, ``env``, ``method``, ``condition``, ``seeds``,
    ``key``, ``config`` (every field), ``objective_names``, ``objective_bounds`` (from the
    env's params), ``versions``, ``seconds`` (``group``: the wall time of the compiled call the
    job ran in, compilation included; ``group_size``: the configurations in it), ``metrics``
    (per-seed lists: the test phase's ``protocol.METRICS`` and the method's own, e.g.
    ``prediction_error``), ``mean`` and ``std`` of each (std with ddof 1; None for one seed),
    ``per_preference_median`` ((seeds, T)), ``records`` (``train``: the method's training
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
    result = {
        "schema": store.SCHEMA, "hash": job.hash, "label": job.label,
        "env": env.name, "method": cfg.method, "condition": cfg.condition,
        "seeds": job.seeds, "key": int(job.key), "config": dataclasses.asdict(cfg),
        "objective_names": list(env.objective_names),
        "objective_bounds": np.asarray(bounds, np.float64).tolist(),
        "versions": store.versions(),
        # One compiled program ran the whole group: its wall time, compilation included.
        "seconds": {"group": seconds, "group_size": group_size},
        "metrics": per_seed,
        "mean": {m: float(np.mean(v)) for m, v in per_seed.items()},
        "std": {m: std(v) for m, v in per_seed.items()},
        "per_preference_median": s["per_preference_median"].tolist(),
        "records": {
            "train": _tolists(out.train),
            # Every test field but the per-episode returns (10 x 250 a seed, most of a file's
            # size); their per-preference medians, all the metrics use of them, are above.
            "test": {k: v for k, v in _tolists(out.test).items() if k != "scalar_return"},
            "held": {f: _aslist(v) for f, v in method.held_record(out.held).items()},
        },
    }
    for k, v in extras.items():
        if k in result:
            raise ValueError(f"method {method.name!r}: summarize's extra field {k!r} clashes with a results key")
        result[k] = _aslist(v) if isinstance(v, (np.ndarray, np.generic)) else v
    # As it will read back from its file (tuples as lists): a fresh result equals a loaded one.
    return json.loads(json.dumps(result))


def _stack_numbers(group: Sequence[Job]):
    rows = [
        jax.tree_util.tree_map(lambda x, n=j.seeds: jnp.broadcast_to(x, (n,)), program.traced_numbers(j.config))
        for j in group
    ]
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *rows)


def check(jobs: Sequence[Job]) -> None:
    """The checks a job's run makes before compiling (errors name the field), for every job."""
    for j in jobs:
        env, _ = envs.make(j.env, layout=j.config.layout)
        program.check(env, j.config)


def run_group(group: Sequence[Job], devices: Union[str, int] = "all") -> List[dict]:
    """Runs jobs that share a program (equal ``program_key``) through one compiled program."""
    first = group[0]
    if any(j.program_key() != first.program_key() for j in group):
        raise ValueError("run_group: the jobs must share env, layout, seeds and static config")
    env, params = envs.make(first.env, layout=first.config.layout)
    for j in group:
        program.check(env, j.config)
    keys = jnp.concatenate([jax.random.split(jax.random.key(int(j.key)), j.seeds) for j in group])
    n = keys.shape[0]
    params_b = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), params)
    fn = program.program(env, first.config, devices)
    start = time.perf_counter()
    out = jax.tree_util.tree_map(np.asarray, fn(keys, params_b, _stack_numbers(group)))
    seconds = time.perf_counter() - start
    results, row = [], 0
    for j in group:
        rows = jax.tree_util.tree_map(lambda x, a=row, b=row + j.seeds: x[a:b], out)
        results.append(summarize(j, env, params, rows, seconds, len(group)))
        row += j.seeds
    return results


def groups(jobs: Sequence[Job]) -> List[List[Job]]:
    """``jobs`` split into groups that share a program, in first-seen order."""
    out: Dict[object, List[Job]] = {}
    for j in jobs:
        out.setdefault(j.program_key(), []).append(j)
    return list(out.values())


def run(
    jobs: Sequence[Job],
    out_dir: Optional[str] = None,
    *,
    devices: Union[str, int] = "all",
    progress: bool = False,
    on_result: Optional[Callable[[Job, dict, bool], None]] = None,
) -> List[dict]:
    """Runs ``jobs`` (grouped into as few compiled calls as their shapes allow).

    Args:
        jobs: the configurations; repeated hashes are run once.
        out_dir: a results folder: finished jobs found there are loaded, new ones are saved
            there (``store.save``) as soon as their group returns. None: nothing is written.
        devices: ``"all"`` local devices or a count (results do not depend on it).
        progress: a progress bar over the jobs (on stderr), with elapsed and remaining time.
        on_result: called as ``on_result(job, result, reused)`` for every job, in order done.

    Returns:
        One result dict per job, in the order of ``jobs``.
    """
    jobs = list(jobs)
    if not jobs:
        raise ValueError("jobs must not be empty")
    done: Dict[str, dict] = {}
    pending = []
    for j in jobs:
        path = store.find(out_dir, j.hash) if out_dir else None
        if path:
            done[j.hash] = store.load(path)
            if on_result:
                on_result(j, done[j.hash], True)
        elif j.hash not in {p.hash for p in pending}:
            pending.append(j)
    bar = _bar(len(jobs), len(jobs) - len(pending), progress)
    try:
        for group in groups(pending):
            bar.set_description(f"{group[0].env} {group[0].config.method} x{len(group)}")
            for j, result in zip(group, run_group(group, devices)):
                if out_dir:
                    store.save(out_dir, result)
                done[j.hash] = result
                if on_result:
                    on_result(j, result, False)
                bar.update(1)
    finally:
        bar.close()
    return [done[j.hash] for j in jobs]


def _bar(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, unit="config", dynamic_ncols=True,
                bar_format="{desc}: {n_fmt}/{total_fmt} configs |{bar}| {elapsed} elapsed, {remaining} left")


def sweep(
    env: str,
    field: str,
    values: Sequence,
    *,
    seeds: int = 15,
    key: int = 0,
    preset_name: str = "default",
    out_dir: Optional[str] = None,
    devices: Union[str, int] = "all",
    progress: bool = False,
    **overrides,
) -> List[dict]:
    """``seeds`` runs of the ``preset_name`` config with ``field`` set to each of ``values``.

    A traced field (alpha, epsilon, gamma, or one of the method's ``Numbers``: the DDPG and
    predictor rates, tau, the OU noise, ``ols_epsilon``) or the condition gives one compiled
    program for the whole sweep; a field the method does not read gives one program too (and
    the same run); any other field compiles one per value. Every value's runs use the same
    keys (a paired comparison). Returns one result per value (``summarize``'s dicts).
    """
    validation.check_known_keys("sweep field", [field], FIELDS)
    if isinstance(values, str) or not len(values):
        raise ValueError(f"values must be a non-empty list of {field} values, got {values!r}")
    base = preset(preset_name, **overrides)
    js = [Job(env, base.replace(**{field: v}), seeds=seeds, key=key, label=f"{field}={v}") for v in values]
    return run(js, out_dir, devices=devices, progress=progress)
