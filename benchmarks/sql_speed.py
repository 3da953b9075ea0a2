"""S-QL speed: immorl_jax against MO-Gymnasium, a sequential numpy twin of our envs, and numba.

The workload is the paper's S-QL protocol (SPEC section 3): for every agent, 2,500 training
episodes of scalarized tabular Q-learning from a zero table, then 2,500 greedy episodes
(epsilon 0, no update); alpha 0.1, epsilon 0.1, gamma 0.99, at most 100 steps an episode. It is
run for 15 agents (15 seeds, the uniform preference 1/M), 150 agents (15 seeds x 10 preferences)
and 1,000 agents (the 10 preferences cycled), on DST, RG and SAR, by:

- ``jax``: ours, ``sql.train_batch`` + ``sql.evaluate_batch``, every agent in one compiled
  program sharded over the local devices (one XLA CPU device per core, set up by
  ``immorl_jax.use_host_devices()``);
- ``numba`` / ``numba-par``: ``_reference_numpy``'s sequential env and Q-learning compiled with
  ``numba.njit``, one thread / ``prange`` over agents on ``numba.get_num_threads()`` threads
  (agents are independent and each runs whole on one thread, so both give identical results;
  ``tests/test_bench_references.py`` checks it);
- ``numpy``: the same source run by CPython (our env, SPEC section 2, our default params);
- ``mo-gymnasium``: MO-Gymnasium's ``deep-sea-treasure-concave-v0`` / ``resource-gathering-v0``
  (its TimeLimit of 100 steps), driven by the same CPython Q-learning loop. Its RG has other
  attack semantics (an attack or reaching home ends the episode) and its DST an 11th column; it
  is the reference as it is. It has no SAR.

Every implementation learns from its own random numbers, so each counts the env steps it really
took; the table shows them, the seconds, and steps per second. Speed-ups are ratios of steps per
second. ``ret`` is the mean scalarized return of the greedy episodes: a check that the
implementations learn the same thing (for MO-Gymnasium's RG it need not).

Timing: JAX's compile time is the wall time spent tracing, lowering and compiling during the
first call (JAX's monitoring events); the first call is not a timed run. Numba's compile time is
a first call on a tiny input (numba compiles once per env, for every size). A run is
``--repeats`` timed calls at most, fewer once an implementation has spent ``--budget-s`` on the
(env, agents) cell; the table gives the median and how many runs it is of.

The CPython references (``numpy``, ``mo-gymnasium``) are slow (one step at a time in the
interpreter): at each (env, agents) cell they run only when their estimated time, their steps per
second at a smaller size of the same env times JAX's step count here, is within
``--max-reference-s``; at the smallest size they always run. A reference not run shows "-" in the
table and null in the JSON, with the reason printed; nothing is extrapolated into the results.

Every timing assumes the machine is ours: the JAX run and ``numba-par`` use all cores. The
script measures how many cores other processes kept busy during each cell and warns when it is
more than 0.2 (JSON key ``other_processes_cores``).

Usage::

    python benchmarks/sql_speed.py [--envs dst,rg,sar] [--agents 15,150,1000] [--repeats 3]
        [--budget-s 30] [--max-reference-s 30] [--skip-slow] [--impls ...] [--json]

``--json`` also prints one JSON object per (env, agents) on its own line (lines start with "{").
"""

from __future__ import annotations

import immorl_jax

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import jax
import jax.numpy as jnp
import numpy as np

from immorl_jax.learners import sql

import _reference_numpy as refnp
from _common import CompileTimer, OtherLoad, is_shared, machine_info

try:
    import _reference_numba as refnb
except ImportError:  # numba not installed: its rows show "-"
    refnb = None

IMPLS = ("jax", "numba", "numba-par", "numpy", "mo-gymnasium")
SLOW = ("numpy", "mo-gymnasium")
JSON_NAME = {  # impl -> prefix of its JSON keys
    "jax": "jax",
    "numba": "numba",
    "numba-par": "numba_parallel",
    "numpy": "numpy",
    "mo-gymnasium": "mo_gymnasium",
}
N_PREFERENCES = 10
HP = refnp.Hyper(alpha=0.1, epsilon=0.1, gamma=0.99)


@dataclass
class Measurement:
    """One implementation on one (env, agents) cell. ``runs`` empty: not run (see ``note``)."""

    impl: str
    runs: List[float] = field(default_factory=list)
    steps: Optional[int] = None
    compile_s: Optional[float] = None
    first_call_s: Optional[float] = None
    greedy_return: Optional[float] = None
    lane_utilisation: Optional[float] = None  # jax: steps over lane-steps run (train + eval)
    note: str = ""

    @property
    def run_s(self) -> Optional[float]:
        return statistics.median(self.runs) if self.runs else None

    @property
    def steps_per_s(self) -> Optional[float]:
        return self.steps / self.run_s if self.runs else None


# --------------------------------------------------------------------------- workload
def preferences(n_agents: int, n_objectives: int) -> np.ndarray:
    """(n, M) preferences: uniform for 15 agents or fewer, else a fixed 10-point simplex grid cycled.

    The grid: M = 2, (k/9, 1 - k/9) for k = 0..9; M = 3, the 10 points (i, j, k)/3 with
    i + j + k = 3. Agent j gets grid point j mod 10 (150 agents: 15 seeds of each).
    """
    if n_agents <= 15:
        return np.full((n_agents, n_objectives), 1.0 / n_objectives)
    if n_objectives == 2:
        a = np.arange(N_PREFERENCES) / (N_PREFERENCES - 1)
        grid = np.stack([a, 1.0 - a], axis=1)
    elif n_objectives == 3:
        grid = np.array([(i, j, 3 - i - j) for i in range(4) for j in range(4 - i)], dtype=np.float64) / 3.0
    else:
        raise ValueError(f"no preference grid for {n_objectives} objectives")
    return grid[np.arange(n_agents) % N_PREFERENCES]


def reference_seeds(n_agents: int, seed: int) -> np.ndarray:
    """(n, 2) stream seeds (training, evaluation) of the numpy/numba/MO-Gymnasium agents."""
    return seed * 1_000_000 + np.arange(2 * n_agents, dtype=np.int64).reshape(n_agents, 2)


# --------------------------------------------------------------------------- timing helpers
def repeat(fn, repeats: int, budget_s: float, spent: float = 0.0) -> List[float]:
    """Times ``fn()`` once, then again while another run fits in ``budget_s``, up to ``repeats``."""
    runs: List[float] = []
    while len(runs) < repeats and (not runs or spent + runs[-1] <= budget_s):
        start = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - start)
        spent += runs[-1]
    return runs


# --------------------------------------------------------------------------- implementations
def measure_jax(env_name, w, n_train, n_eval, args) -> Measurement:
    env, params = immorl_jax.make(env_name)
    n = w.shape[0]
    keys = jax.random.split(jax.random.key(args.seed), n)
    eval_keys = jax.random.split(jax.random.key(args.seed + 1), n)
    # A shared (M,) preference when every agent has the same one, as a user would pass it.
    w_arg = jnp.asarray(w[0] if np.all(w == w[0]) else w, jnp.float32)
    jax.block_until_ready((keys, eval_keys, w_arg))

    def once(report=False):
        out = sql.train_batch(keys, env, params, w_arg, n_train, lanes=args.lanes, report=report)
        ev = sql.evaluate_batch(eval_keys, env, params, out[0], w_arg, n_eval, lanes=args.lanes, report=report)
        return jax.block_until_ready((out, ev))

    with CompileTimer() as timer:
        start = time.perf_counter()
        (_, stats, train_lanes), (ev, eval_lanes) = once(report=True)
        first = time.perf_counter() - start
    runs = repeat(once, args.repeats, args.budget_s, spent=first)
    lane_steps = train_lanes.lane_steps + eval_lanes.lane_steps
    steps = int(np.asarray(stats.length, np.int64).sum() + np.asarray(ev.length, np.int64).sum())
    return Measurement(
        "jax",
        runs=runs,
        steps=steps,
        compile_s=timer.seconds,
        first_call_s=first,
        greedy_return=float(np.mean(np.asarray(ev.scalar_return))),
        lane_utilisation=(train_lanes.steps + eval_lanes.steps) / lane_steps,
    )


def _from_reference(impl, run, n_train, args, compile_s=None) -> Measurement:
    """Times ``run() -> (lengths, returns)`` (deterministic: same seeds every call)."""
    out = {}

    def once():
        out["lengths"], out["returns"] = run()

    runs = repeat(once, args.repeats, args.budget_s)
    return Measurement(
        impl,
        runs=runs,
        steps=int(out["lengths"].sum()),
        compile_s=compile_s,
        greedy_return=float(out["returns"][:, n_train:].mean()),
    )


def measure_numba(env_name, driver, w, n_train, n_eval, args, compile_times) -> Measurement:
    impl = "numba" if driver == "serial" else "numba-par"
    if refnb is None:
        return Measurement(impl, note="numba is not installed")
    compiled = refnb.compiled(env_name)
    if (env_name, driver) not in compile_times:
        compile_times[(env_name, driver)] = compiled.compile(driver)
    seeds = reference_seeds(w.shape[0], args.seed)
    return _from_reference(
        impl,
        lambda: compiled.run(driver, w, n_train, n_eval, seeds, HP),
        n_train,
        args,
        compile_s=compile_times[(env_name, driver)],
    )


def measure_slow(impl, env_name, w, n_train, n_eval, args, estimate_s) -> Measurement:
    """The CPython references, unless their estimated time is over ``--max-reference-s``."""
    if impl == "mo-gymnasium" and not refnp.has_mo_gymnasium(env_name):
        return Measurement(impl, note=f"MO-Gymnasium has no {env_name.upper()}")
    if estimate_s is not None and estimate_s > args.max_reference_s:
        return Measurement(
            impl,
            note=f"not run: about {estimate_s:.0f} s estimated (its steps/s at a smaller size x JAX's "
            f"steps here) > --max-reference-s {args.max_reference_s:g}",
        )
    seeds = reference_seeds(w.shape[0], args.seed)
    fn = refnp.run_numpy if impl == "numpy" else refnp.run_mo_gymnasium
    return _from_reference(impl, lambda: fn(env_name, w, n_train, n_eval, seeds, HP), n_train, args)


# --------------------------------------------------------------------------- report
def _fmt(x, spec):
    return "-" if x is None else format(x, spec)


def _ratio(a: Measurement, b: Optional[Measurement]):
    if b is None or a.steps_per_s is None or b.steps_per_s is None:
        return None
    return a.steps_per_s / b.steps_per_s


HEADER = (
    f"{'env':<4} {'agents':>6} {'impl':<13} {'runs':>4} {'env_steps':>12} {'compile_s':>9} "
    f"{'run_s':>9} {'steps/s':>11} {'x MO-Gym':>9} {'x numba':>8} {'x nb-par':>8} {'ret':>9}"
)


def table_rows(env_name, n_agents, results: Dict[str, Measurement]) -> List[str]:
    rows = []
    for impl in IMPLS:
        m = results.get(impl)
        if m is None:
            continue
        rows.append(
            f"{env_name:<4} {n_agents:>6} {impl:<13} {len(m.runs) or '-':>4} {_fmt(m.steps, ',d'):>12} "
            f"{_fmt(m.compile_s, '.2f'):>9} {_fmt(m.run_s, '.3f'):>9} {_fmt(m.steps_per_s, ',.0f'):>11} "
            f"{_fmt(_ratio(m, results.get('mo-gymnasium')), '.1f'):>9} "
            f"{_fmt(_ratio(m, results.get('numba')), '.2f'):>8} "
            f"{_fmt(_ratio(m, results.get('numba-par')), '.2f'):>8} "
            f"{_fmt(m.greedy_return, '.3f'):>9}"
        )
    return rows


def json_record(env_name, n_agents, n_train, n_eval, results, info) -> Dict[str, object]:
    jx = results.get("jax", Measurement("jax"))
    rec: Dict[str, object] = {
        "env": env_name,
        "agents": n_agents,
        "train_episodes": n_train,
        "eval_episodes": n_eval,
        "env_steps": jx.steps,
        "compile_s": jx.compile_s,
    }
    for impl in IMPLS:
        m = results.get(impl, Measurement(impl, note="not selected (--impls)"))
        key = JSON_NAME[impl]
        rec[f"{key}_s"] = m.run_s
        rec[f"{key}_steps"] = m.steps
        rec[f"{key}_steps_per_s"] = m.steps_per_s
        rec[f"{key}_runs"] = len(m.runs)
        rec[f"{key}_greedy_return"] = m.greedy_return
        if impl != "jax" and impl not in SLOW:
            rec[f"{key}_compile_s"] = m.compile_s
        if m.note:
            rec[f"{key}_note"] = m.note
    rec["jax_first_call_s"] = jx.first_call_s
    rec["lane_utilisation"] = jx.lane_utilisation
    for ref in ("mo-gymnasium", "numba", "numba-par"):
        rec[f"speedup_vs_{JSON_NAME[ref]}"] = _ratio(jx, results.get(ref))
    rec.update(info)
    return rec


# --------------------------------------------------------------------------- main
def parse_args(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--envs", default="dst,rg,sar", help="comma-separated, of dst, rg, sar")
    p.add_argument("--agents", default="15,150,1000", help="comma-separated agent counts")
    p.add_argument("--impls", default=",".join(IMPLS), help=f"comma-separated, of {', '.join(IMPLS)}")
    p.add_argument("--train-episodes", type=int, default=2500)
    p.add_argument("--eval-episodes", type=int, default=2500)
    p.add_argument("--repeats", type=int, default=3, help="timed runs per implementation and cell, at most")
    p.add_argument(
        "--budget-s", type=float, default=30.0,
        help="no further repeat once an implementation's runs on a cell took this long (default 30)",
    )
    p.add_argument(
        "--max-reference-s", type=float, default=30.0,
        help="skip a CPython reference on a cell whose estimated run is longer (default 30)",
    )
    p.add_argument("--skip-slow", action="store_true", help="never run the CPython references")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lanes", type=int, default=None, help="S-QL lanes per device (default: sql.LANES)")
    p.add_argument("--json", action="store_true", help="also print one JSON object per (env, agents)")
    args = p.parse_args(argv)
    args.envs = [e.strip() for e in args.envs.split(",") if e.strip()]
    args.agents = sorted(int(a) for a in args.agents.split(",") if a.strip())
    args.impls = [i.strip() for i in args.impls.split(",") if i.strip()]
    for e in args.envs:
        if e not in refnp.ENVS:
            p.error(f"unknown env {e!r}; choose from {', '.join(refnp.ENVS)}")
    for i in args.impls:
        if i not in IMPLS:
            p.error(f"unknown impl {i!r}; choose from {', '.join(IMPLS)}")
    if args.skip_slow:
        args.impls = [i for i in args.impls if i not in SLOW]
    if min([args.repeats, args.train_episodes, args.eval_episodes] + args.agents) < 1:
        p.error("--repeats, --agents, --train-episodes and --eval-episodes must be positive")
    return args


def measure_cell(env_name, n_agents, args, compile_times, slow_last) -> Dict[str, Measurement]:
    """Every selected implementation on one (env, agents) cell, JAX first."""
    w = preferences(n_agents, refnp.ENVS[env_name].n_objectives)
    n_train, n_eval = args.train_episodes, args.eval_episodes
    results: Dict[str, Measurement] = {}
    for impl in args.impls:
        if impl == "jax":
            m = measure_jax(env_name, w, n_train, n_eval, args)
        elif impl in ("numba", "numba-par"):
            driver = "serial" if impl == "numba" else "parallel"
            m = measure_numba(env_name, driver, w, n_train, n_eval, args, compile_times)
        else:
            estimate = None
            if impl in slow_last:
                # This cell's steps: JAX's count, else the reference's own steps per agent at
                # the last size it ran times the agents here.
                rate, per_agent = slow_last[impl]
                jax_steps = results["jax"].steps if "jax" in results else None
                estimate = (jax_steps or per_agent * n_agents) / rate
            m = measure_slow(impl, env_name, w, n_train, n_eval, args, estimate)
            if m.runs:
                slow_last[impl] = (m.steps_per_s, m.steps / n_agents)
        results[impl] = m
        print(
            f"  done {env_name} {n_agents:>5} {impl:<13} runs {len(m.runs)} median {_fmt(m.run_s, '.3f')} s "
            f"steps {_fmt(m.steps, ',d')} {m.note}",
            file=sys.stderr,
            flush=True,
        )
    return results


def main(argv=None) -> int:
    immorl_jax.use_host_devices()  # one XLA CPU device per core, before any JAX work
    args = parse_args(argv)
    info = machine_info()
    wall = time.perf_counter()
    print(
        f"machine: {info['cpu']}, {info['cores']} cores, {info['devices']} JAX {info['device_kind']} "
        f"devices, {info['numba_threads']} numba threads; load average {os.getloadavg()[0]:.2f} at start"
    )
    names = ("python", "jax", "jaxlib", "numpy", "numba", "mo_gymnasium", "gymnasium")
    print("versions: " + ", ".join(f"{k} {info[k]}" for k in names))
    print(
        f"workload: {args.train_episodes} S-QL + {args.eval_episodes} greedy episodes per agent; "
        f"alpha {HP.alpha}, epsilon {HP.epsilon}, gamma {HP.gamma}, max 100 steps; agents {args.agents}; "
        f"repeats <= {args.repeats} (budget {args.budget_s:g} s); CPython references when estimated "
        f"<= {args.max_reference_s:g} s"
    )
    print(flush=True)

    table: List[str] = []
    records: List[Dict[str, object]] = []
    notes: List[str] = []
    shared: List[str] = []  # cells during which other processes kept CPUs busy
    compile_times: Dict = {}  # (env, numba driver) -> seconds; numba compiles once per env
    for env_name in args.envs:
        # CPython reference -> (steps/s, steps per agent) at the last size it ran, for estimates.
        slow_last: Dict[str, tuple] = {}
        for n_agents in args.agents:
            other = OtherLoad()
            results = measure_cell(env_name, n_agents, args, compile_times, slow_last)
            other_cores = other.cores()
            notes += [f"{env_name} {n_agents} {m.impl}: {m.note}" for m in results.values() if m.note]
            if is_shared(other_cores):
                shared.append(f"{env_name} {n_agents}: {other_cores:.2f}")
            table.extend(table_rows(env_name, n_agents, results))
            rec = json_record(env_name, n_agents, args.train_episodes, args.eval_episodes, results, info)
            rec["other_processes_cores"] = other_cores
            records.append(rec)

    print(HEADER)
    print("-" * len(HEADER))
    print("\n".join(table))
    print()
    print("compile_s: JAX, trace + lower + compile in the first call (per env and size); numba, its first")
    print("call on a tiny input (once per env, any size). run_s: median of `runs` timed runs.")
    print("x ...: ratios of steps/s. ret: mean scalarized return of the greedy episodes.")
    if notes:
        print("not run:")
        for line in notes:
            print("  " + line)
    if shared:
        print("WARNING: other processes shared the CPUs (average cores they kept busy per cell); the")
        print("timings of those cells are low, most for jax and numba-par: " + "; ".join(shared))
    end_load = os.getloadavg()[0]
    print(f"total wall time {time.perf_counter() - wall:.0f} s; load average {end_load:.2f} at the end")
    if args.json:
        for rec in records:
            print(json.dumps(rec))
    return 0


if __name__ == "__main__":
    sys.exit(main())
