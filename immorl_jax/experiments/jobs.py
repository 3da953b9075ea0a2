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
numbers do not depend on the company it ran in (tests/test_jobs.py checks this). Run in this
process, the groups of one env go further: up to ``BUNDLE`` of them run as one program
(``program.bundle_program``), which XLA compiles in less time than their programs one by one,
and least when they share most code: a method's groups that differ in budget only (the paper's
grid and its comparison at equal experience) are kept in one bundle (``_units``).

With ``out_dir``, each finished job is written by ``store.save`` as soon as its group returns,
and a job whose result already exists there (same ``store.config_hash``) is loaded, not rerun.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

import jax
import numpy as np

from immorl_jax import envs, parallel, validation
from immorl_jax.experiments import layouts
from immorl_jax.experiments import program, store
from immorl_jax.experiments.config import IMMORLConfig, field_names, preset
from immorl_jax.experiments.results import records_arrays, summarize

__all__ = ["Job", "Part", "Task", "check", "groups", "records_arrays", "run", "run_bundle", "run_task", "summarize",
           "sweep", "tasks"]


@dataclasses.dataclass(frozen=True)
class Job:
    """One configuration: ``seeds`` runs of ``config`` on ``env``, keys ``split(key(key), seeds)``
    (SPEC 7: 15 runs, run i of every method on the same key)."""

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
        validation.check_int_seed("key", self.key)

    @property
    def hash(self) -> str:
        return store.config_hash(self.env, self.seeds, self.key, self.config)

    @property
    def name(self) -> str:
        return f"{self.env} {self.config.method} {self.config.condition}" + (f" [{self.label}]" if self.label else "")

    def program_key(self):
        """Jobs with equal keys run through one compiled program (SPEC 1)."""
        return (self.env, self.config.layout, self.config.static, self.seeds)


def check(jobs: Sequence[Job]) -> None:
    """The checks a job's run makes before compiling (errors name the field), for every job."""
    for j in jobs:
        env, _ = envs.make(j.env, layout=j.config.layout)
        program.check(env, j.config)


@dataclasses.dataclass(frozen=True)
class Part:
    """Seeds ``first .. stop - 1`` of a job (its keys ``split(key(key), seeds)[first:stop]``)."""

    config: IMMORLConfig
    key: int
    seeds: int
    first: int
    stop: int


@dataclasses.dataclass(frozen=True)
class Task:
    """The unit of work: rows of jobs that share one compiled program, run as one call.

    Picklable, so an executor can run it in another process or on another host
    (``run_task``); it returns numbers only, and the caller writes the results.
    """

    env: str
    parts: Tuple[Part, ...]
    devices: Union[str, int] = "all"
    cache_dir: Optional[str] = None  # a compile-cache folder the worker shares, if any
    cache_root: Optional[str] = None  # the on-disk cache (immorl_jax.disk_cache) the worker shares, if on

    @property
    def rows(self) -> int:
        return sum(p.stop - p.first for p in self.parts)


def run_task(task: Task):
    """Runs ``task``'s rows through their compiled program; ``(MethodRun as numpy, seconds)``.

    In a worker process it first makes the host's devices and the shared caches explicit, as
    the CLI does in its own process.
    """
    import warnings

    import immorl_jax
    from immorl_jax import disk_cache

    with warnings.catch_warnings():  # a worker that ran a task before has started JAX already
        warnings.simplefilter("ignore", RuntimeWarning)
        immorl_jax.use_host_devices()
    if task.cache_root and disk_cache.root() is None:
        disk_cache.enable(task.cache_root)
    if task.cache_dir and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", task.cache_dir)
    return _timed(*_call_of(task))


def _timed(fn, args):
    """``(fn(*args) as numpy, seconds)``: a compiled call and its wall time."""
    start = time.perf_counter()
    out = jax.tree_util.tree_map(np.asarray, fn(*args))
    return out, time.perf_counter() - start


def _call_of(task: Task):
    """``(fn, args)``: the compiled batch program of ``task``'s rows and its host inputs."""
    env, args = _inputs_of(task)
    return program.program(env, task.parts[0].config, task.devices), args


def _inputs_of(task: Task):
    """``(env, (keys, params, numbers))``: ``task``'s env and its rows' host inputs."""
    first = task.parts[0].config
    env, params = envs.make(task.env, layout=first.layout)
    # The rows are put together on the host: cutting and joining device arrays would compile
    # an XLA program per leaf shape.
    keys = parallel.concatenate_host(
        [parallel.to_host(jax.random.split(jax.random.key(int(p.key)), p.seeds))[p.first:p.stop] for p in task.parts])
    # each run's initial layout, drawn (and screened) for a job's whole batch of seeds at once,
    # so a job split between tasks draws the same layouts
    params_b = parallel.concatenate_host([jax.tree_util.tree_map(
        lambda x, p=p: x[p.first:p.stop],
        layouts.run_layouts(env, jax.random.split(jax.random.key(int(p.key)), p.seeds), params)) for p in task.parts])
    numbers = parallel.concatenate_host(
        [parallel.broadcast_host(program.traced_numbers(p.config), p.stop - p.first) for p in task.parts])
    return env, (keys, params_b, numbers)


def _bundle_call_of(bundle: Sequence[Task]):
    """``(fn, args)``: the one compiled program of a bundle's tasks (``program.bundle_program``)
    and its inputs, a tuple per argument with one entry per task, each padded to the largest
    task's rows by repeating its first row (rows are independent; ``run_bundle`` drops them)."""
    inputs = [_inputs_of(t) for t in bundle]
    rows = max(t.rows for t in bundle)

    def padded(args, n: int):
        if n == rows:
            return args
        first = jax.tree_util.tree_map(lambda x: x[:1], args)
        return parallel.concatenate_host([args] + [first] * (rows - n))

    fn = program.bundle_program(inputs[0][0], [t.parts[0].config for t in bundle], bundle[0].devices)
    return fn, tuple(zip(*[padded(args, t.rows) for (_, args), t in zip(inputs, bundle)]))


def run_bundle(bundle: Sequence[Task]):
    """Runs tasks of one env through one compiled program (``program.bundle_program``);
    ``[(MethodRun as numpy, seconds)]`` per task, the numbers ``run_task`` gives each, the
    seconds those of the one call."""
    outs, seconds = _timed(*_bundle_call_of(bundle))
    return [(jax.tree_util.tree_map(lambda x, n=t.rows: x[:n], out), seconds) for out, t in zip(outs, bundle)]


def tasks(group: Sequence[Job], devices: Union[str, int] = "all", rows: Optional[int] = None,
          cache_dir: Optional[str] = None, cache_root: Optional[str] = None) -> List[Task]:
    """``group`` (jobs of one program) as tasks of at most ``rows`` rows each (None: one task);
    a job's seeds may be split between tasks, and join back exactly (rows are independent)."""
    if rows is not None:
        validation.check_positive_int("task_rows", rows)
    out, current, size = [], [], 0
    for j in group:
        first = 0
        while first < j.seeds:
            stop = j.seeds if rows is None else min(j.seeds, first + rows - size)
            current.append(Part(j.config, int(j.key), j.seeds, first, stop))
            size += stop - first
            first = stop
            if rows is not None and size == rows:
                out.append(Task(group[0].env, tuple(current), devices, cache_dir, cache_root))
                current, size = [], 0
    if current:
        out.append(Task(group[0].env, tuple(current), devices, cache_dir, cache_root))
    return out


def _results(group: Sequence[Job], done: Sequence[Tuple[Task, object, float]]) -> List[dict]:
    """The group's results from its finished tasks (each ``(task, MethodRun, seconds)``): each
    job's rows joined back in seed order, then ``summarize``d; its ``seconds`` is the wall time
    of the calls its rows ran in."""
    env, params = envs.make(group[0].env, layout=group[0].config.layout)
    pieces: Dict[str, list] = {}
    for i, (task, out, seconds) in enumerate(done):
        row = 0
        for p in task.parts:
            k = p.stop - p.first
            rows = jax.tree_util.tree_map(lambda x, a=row, b=row + k: x[a:b], out)
            pieces.setdefault(store.config_hash(task.env, p.seeds, p.key, p.config), []).append((p.first, i, rows, seconds))
            row += k
    results = []
    for j in group:
        mine = sorted(pieces[j.hash], key=lambda piece: piece[0])
        rows = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *[piece[2] for piece in mine])
        seconds = sum({i: sec for _, i, _, sec in mine}.values())
        results.append(summarize(j, env, params, rows, seconds, len(group)))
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
    executor: Optional[concurrent.futures.Executor] = None,
    task_rows: Optional[int] = None,
) -> List[dict]:
    """Runs ``jobs`` (grouped into as few compiled calls as their shapes allow; SPEC 1).

    Args:
        jobs: the configurations; repeated hashes are run once.
        out_dir: a results folder: finished jobs found there are loaded, new ones are saved
            there (``store.save``) as soon as their rows are in. None: nothing is written.
        devices: ``"all"`` local devices or a count, in the process that runs a task (results
            do not depend on it, bit for bit: ``immorl_jax.parallel``).
        progress: a progress bar over the jobs (on stderr), with elapsed and remaining time.
        on_result: called as ``on_result(job, result, reused)`` for every job, in order done.
        executor: any ``concurrent.futures.Executor`` (a ``ProcessPoolExecutor`` with the
            "spawn" start method, Dask's ``Client.get_executor()``, ...) to run the tasks on;
            None runs them here, one after another. Workers only compute (``run_task``) and
            return their numbers; this process writes every file, so they need no shared
            filesystem (the compile-cache folder set here, ``jax_compilation_cache_dir``, and
            the on-disk cache, ``immorl_jax.disk_cache``, are handed to them, and used where
            they can reach them). A task that raises stops the
            study with its error, after cancelling the tasks not yet started; every result
            finished before is saved. Run here, an env's groups run in bundles
            (``BUNDLE``), and the next units' programs compile in threads while one runs
            (``COMPILE_AHEAD``).
        task_rows: split a program's rows (seeds x configurations) into tasks of at most this
            many rows; None: one task per program. Rows are independent, so the split changes
            no number.

    Returns:
        One result dict per job, in the order of ``jobs``.
    """
    jobs = list(jobs)
    if not jobs:
        raise ValueError("jobs must not be empty")
    if executor is not None and not isinstance(executor, concurrent.futures.Executor):
        raise ValueError(f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}")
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
    check(pending)
    from immorl_jax import disk_cache

    caches = (jax.config.jax_compilation_cache_dir or None, disk_cache.root())  # handed to the tasks

    def finished(group, outs):
        for j, result in zip(group, _results(group, outs)):
            if out_dir:
                store.save(out_dir, result)
            done[j.hash] = result
            if on_result:
                on_result(j, result, False)
            bar.update(1)

    bar = _bar(len(jobs), len(jobs) - len(pending), progress)
    try:
        if executor is None:
            _run_here(groups(pending), devices, task_rows, caches, finished, bar)
        else:
            _run_on(executor, groups(pending), devices, task_rows, caches, finished, bar)
    finally:
        bar.close()
    return [done[j.hash] for j in jobs]


# A study from cold is mostly compiling (benchmarks/compile_profile.py): the programs of the
# next units compile in this many threads while a unit runs (XLA:CPU parallelizes the code
# generation of one program only in part). Compiling changes no number.
COMPILE_AHEAD = 2
# Groups of one env run as bundles of up to this many, each one compiled program
# (program.bundle_program): XLA compiles the kernels the methods share once per program, so
# DST's five quick programs compile in about 30 s instead of 44 s (benchmarks/README.md). 1:
# every group its own program. Bundling changes no number.
BUNDLE = 5
# A bundle's groups are padded to its largest group's rows (the padded rows are computed and
# dropped), so a group joins a bundle only while that costs at most this factor in rows: the
# paper's grid (both conditions) and its comparison at equal experience (one) share bundles, a
# sweep of many rows runs apart.
BUNDLE_ROWS_RATIO = 2


def _units(all_tasks: List[List[Task]]) -> List[List[int]]:
    """The groups (indices into ``all_tasks``) as units of work: groups of one task each that
    share an env, its layout and the devices run as bundles of up to ``BUNDLE`` groups whose
    row counts are within ``BUNDLE_ROWS_RATIO`` of each other; every other group is a unit of
    its own.

    A method's groups stay together: they differ only in what is traced or in their budget, so
    one program of them compiles in little more than one of them (DST at the quick preset,
    IM-MORL's grid and equal-steps programs: 15.2 s of XLA as one bundle against 12.4 + 12.1 s
    apart; benchmarks/README.md). Methods are taken in first-seen order, each into the first
    bundle it fits (first fit), so a grid of single groups bundles in its own order.
    """
    units: List[List[int]] = []
    singles: Dict[tuple, Dict[str, List[int]]] = {}  # (env, layout, devices) -> method -> groups
    for g, ts in enumerate(all_tasks):
        if BUNDLE < 2 or len(ts) != 1:
            units.append([g])
            continue
        t = ts[0]
        key = (t.env, t.parts[0].config.layout, t.devices)
        singles.setdefault(key, {}).setdefault(t.parts[0].config.method, []).append(g)
    rows = {g: ts[0].rows for g, ts in enumerate(all_tasks)}

    def fits(unit: List[int], more: List[int]) -> bool:
        sizes = [rows[g] for g in unit + more]
        return len(unit) + len(more) <= BUNDLE and max(sizes) <= BUNDLE_ROWS_RATIO * min(sizes)

    for by_method in singles.values():
        bundles: List[List[int]] = []
        for groups_ in by_method.values():
            for i in range(0, len(groups_), BUNDLE):
                chunk = groups_[i:i + BUNDLE]
                unit = next((u for u in bundles if fits(u, chunk)), None)
                if unit is None:
                    unit = []
                    bundles.append(unit)
                unit.extend(chunk)
        units.extend(bundles)
    return sorted(units, key=min)


def _run_here(job_groups, devices, task_rows, caches, finished, bar) -> None:
    """Every unit (``_units``: a group, or a bundle of groups of one env) run in this process,
    in order, while the programs of the next ``COMPILE_AHEAD`` units compile in threads (traced
    and lowered here, in the caller's config; only XLA's compilation moves to a thread). A
    unit whose compiling ahead failed compiles at its turn, and raises its error there, as it
    would have without."""
    all_tasks = [tasks(group, devices, task_rows, *caches) for group in job_groups]
    units = _units(all_tasks)
    pool = concurrent.futures.ThreadPoolExecutor(COMPILE_AHEAD, thread_name_prefix="immorl-compile") \
        if COMPILE_AHEAD > 0 else None
    ahead: Dict[int, concurrent.futures.Future] = {}
    waits: Dict[int, str] = {}  # what a unit's turn waits for: "compiling" or "loading" its program
    envs_of = [job_groups[unit[0]][0].env for unit in units]
    place = [envs_of[:u + 1].count(e) for u, e in enumerate(envs_of)]  # a unit's number among its env's

    def calls(u: int):
        unit = units[u]
        if len(unit) > 1:
            return [_bundle_call_of([all_tasks[g][0] for g in unit])]
        return [_call_of(t) for t in all_tasks[unit[0]]]

    def compile_ahead(u: int) -> None:
        try:
            fns = calls(u)
            loaded = sum(fn.loaded for fn, _ in fns)
            steps = [c for c in (fn.prepare(*args) for fn, args in fns) if c is not None]
        except Exception:  # noqa: BLE001  (raised again, in order, by the unit's own run)
            return
        if steps:  # a program read from the program cache still loads XLA's code from its cache
            waits[u] = "loading" if sum(fn.loaded for fn, _ in fns) > loaded else "compiling"
        ahead[u] = pool.submit(lambda: [c() for c in steps])

    lowered = 0
    try:
        for u, unit in enumerate(units):
            while pool is not None and lowered < min(len(units), u + 1 + COMPILE_AHEAD):
                compile_ahead(lowered)
                lowered += 1
            first = job_groups[unit[0]][0]
            if u in ahead:
                of = f"({place[u]}/{envs_of.count(first.env)})"
                if waits.get(u) == "compiling":
                    bar.set_description(f"compiling {first.env} {of}")
                elif waits.get(u) == "loading":
                    bar.set_description(f"loading {first.env} from the cache {of}")
                concurrent.futures.wait([ahead.pop(u)])  # compiled, or failed: the run below raises
            names = "+".join(job_groups[g][0].config.method for g in unit)
            bar.set_description(f"{first.env} {names} x{sum(len(job_groups[g]) for g in unit)}")
            if len(unit) > 1:
                bundle = [all_tasks[g][0] for g in unit]
                for g, t, (out, seconds) in zip(unit, bundle, run_bundle(bundle)):
                    finished(job_groups[g], [(t, out, seconds)])
            else:
                g = unit[0]
                finished(job_groups[g], [(t, *run_task(t)) for t in all_tasks[g]])
    finally:
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)


def _run_on(executor, job_groups, devices, task_rows, caches, finished, bar) -> None:
    """Every group's tasks submitted at once to ``executor``; a group is finished (summarized,
    saved) as soon as its last task returns."""
    owner, left, outs = {}, {}, {}
    for g, group in enumerate(job_groups):
        ts = tasks(group, devices, task_rows, *caches)
        left[g], outs[g] = len(ts), []
        for t in ts:
            owner[executor.submit(run_task, t)] = (g, t)
    bar.set_description(f"{len(owner)} tasks on {type(executor).__name__}")
    try:
        for future in concurrent.futures.as_completed(owner):
            g, t = owner[future]
            out, seconds = future.result()  # a task's error stops the study here
            outs[g].append((t, out, seconds))
            left[g] -= 1
            if not left[g]:
                finished(job_groups[g], outs.pop(g))
    except BaseException:
        for future in owner:
            future.cancel()
        raise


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
    keys (a paired comparison, SPEC 7). Returns one result per value (``summarize``'s dicts).
    """
    validation.check_known_keys("sweep field", [field], field_names())
    if isinstance(values, str) or not len(values):
        raise ValueError(f"values must be a non-empty list of {field} values, got {values!r}")
    base = preset(preset_name, **overrides)
    js = [Job(env, base.replace(**{field: v}), seeds=seeds, key=key, label=f"{field}={v}") for v in values]
    return run(js, out_dir, devices=devices, progress=progress)
