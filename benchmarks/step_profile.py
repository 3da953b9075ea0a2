"""Where an S-QL step's time goes: XLA:CPU's kernels of ``sql.train_batch``, timed and traced
back to the lines of our source that made them.

For each env, one warm call of ``sql.train_batch`` (``--agents`` agents, ``--episodes`` episodes
each, one device, the library's default lanes) runs under ``jax.profiler.trace``. XLA:CPU
records every kernel it launches (one event per fusion per loop iteration, on whichever
thread ran it); the events are summed per kernel name. The compiled program's HLO (dumped
with ``--xla_dump_to``, so this script sets ``XLA_FLAGS`` itself and must run in a fresh
process) gives each kernel's root op and the Python line it was traced from
(its ``stack_frame_id``: the innermost frame of our code, JAX's own frames left out, so a
random draw is the line of ours that asked for it). The kernel times are
per-thread busy time, so they can add up to more than the wall time when XLA runs kernels on
several threads; ``kernels_s`` against ``wall_s`` says how much of the call is kernels at all
(the rest: the loops' control, the thunk executor's dispatch).

With ``--program METHOD`` it times nothing: it counts the kernels of ``reproduce --quick``'s
compiled program for that method on each env (one device, the stationary condition; the same
program serves both), by the function of ours that traced them. XLA:CPU compiles every kernel
as an LLVM module of its own, so this is what a program's compile time follows.

Usage::

    python benchmarks/step_profile.py [--envs dst,rg,sar] [--agents 1000] [--episodes 200]
                                      [--top 12] [--program METHOD] [--json]

``--json`` prints one object per env: ``wall_s``, ``kernels_s``, ``unmatched_s`` (busy time of
trace events that are no kernel of the dumped program), ``launches`` (kernel
launches), ``steps`` (agent steps the call took), ``step_iterations`` (iterations of the loop
that steps every lane once), ``launches_per_iteration``, ``by_function`` ({function: busy
seconds}), ``launches_by_function`` ({function: launches per iteration}) and
``by_line`` (the ``--top`` lines: file, line, function, source text, seconds, launches).
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from _common import hlo_kernels, machine_info

DUMP = tempfile.mkdtemp(prefix="immorl_step_profile_")
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --xla_dump_to={DUMP} --xla_dump_hlo_as_text"
                           " --xla_dump_hlo_module_re=jit_batch|jit_one").strip()

import jax  # noqa: E402  (after XLA_FLAGS)
import numpy as np  # noqa: E402

import immorl_jax  # noqa: E402
from immorl_jax.learners import sql  # noqa: E402

REPO = Path(immorl_jax.__file__).resolve().parent.parent


def kernel_times(trace_dir: str):
    """{kernel name: (seconds, launches)} from a ``jax.profiler.trace`` folder: XLA:CPU's
    kernel events (the executor's own spans and the Python ones left out)."""
    (path,) = glob.glob(os.path.join(trace_dir, "**", "*.xplane.pb"), recursive=True)
    data = jax.profiler.ProfileData.from_file(path)
    seconds, launches = collections.Counter(), collections.Counter()
    for plane in data.planes:
        for line in plane.lines:
            if line.name == "python" or "PjRt" in line.name:
                continue
            for event in line.events:
                if "::" in event.name or event.name.startswith(("while", "end: ")):
                    continue  # the executor's and thread pool's own spans ("ThunkExecutor::
                    # Execute" encloses kernels counted themselves), a loop's span, or the second
                    # marker some kernels get ("end: copy.12"), which would count them twice
                seconds[event.name] += event.duration_ns * 1e-9
                launches[event.name] += 1
    return {k: (seconds[k], launches[k]) for k in seconds}


INSTRUCTION = re.compile(r"^\s*(?:ROOT\s+)?%([\w.\-]+) = .*stack_frame_id=(\d+)")
TABLE_ROW = re.compile(r'^(\d+) (.*)$')
FIELD = re.compile(r"(\w+)=(\d+)")


def kernel_sources(dump_dir: str, module: str = "jit_batch"):
    """{instruction name: (file, function, line)} from the optimized HLO of ``module`` (the
    last one compiled): an instruction's ``stack_frame_id`` names the innermost frame of the Python code
    that traced it (JAX's own frames left out), through the module's tables of frames,
    locations, functions and files."""
    (path,) = sorted(glob.glob(os.path.join(dump_dir, f"*{module}*after_optimizations.txt")))[-1:]
    tables, section, frame_of = collections.defaultdict(dict), None, {}
    for text in Path(path).read_text().splitlines():
        if text in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            section = text
            continue
        row = TABLE_ROW.match(text) if section else None
        if row:
            body = row.group(2)
            tables[section][int(row.group(1))] = body.strip('"') if body.startswith('"') else dict(
                (k, int(v)) for k, v in FIELD.findall(body))
            continue
        section = None
        m = INSTRUCTION.match(text)
        if m:
            frame_of.setdefault(m.group(1), int(m.group(2)))
    out = {}
    for name, frame in frame_of.items():
        location = tables["FileLocations"].get(tables["StackFrames"].get(frame, {}).get("file_location_id"))
        if location:
            out[name] = (tables["FileNames"][location["file_name_id"]],
                         tables["FunctionNames"][location["function_name_id"]], location["line"])
    return out


def kernel_instructions(dump_dir: str, module: str):
    """``(name, opcode)`` of the instructions of ``module``'s optimized HLO that XLA:CPU's thunk runtime compiles and
    runs as kernels of their own: fusions and unfused ops, outside fused computations (loops,
    branches and tuple plumbing are not kernels)."""
    (path,) = sorted(glob.glob(os.path.join(dump_dir, f"*{module}*after_optimizations.txt")))[-1:]
    return hlo_kernels(Path(path).read_text())


def program_kernels(env_name: str, method: str) -> dict:
    """The kernels of ``reproduce --quick``'s program for (env, method), one device, counted
    by the function of ours that traced them: what its compile time follows."""
    from immorl_jax.experiments import program, reproduce

    (job,) = [j for j in reproduce.paper_jobs(quick=True, envs=[env_name], methods=[method])
              if j.config.condition == "stationary"]
    env, params = immorl_jax.make(job.env, layout=job.config.layout)
    keys = jax.random.split(jax.random.key(0), job.seeds)
    jax.block_until_ready(program.run_seeds(keys, env, params, job.config, devices=1))
    sources = kernel_sources(DUMP, "jit_one")
    names = kernel_instructions(DUMP, "jit_one")
    by_function = collections.Counter(
        "(copies: XLA's, of loop-carried values)" if op == "copy" else
        label(*sources[n][:2]) if n in sources else "(no stack frame)" for n, op in names)
    return {"bench": "step_profile", "program": method, "env": env_name, "kernels": len(names),
            "by_function": dict(by_function.most_common())}


def label(path: str, function: str) -> str:
    """``file:function`` relative to the repository."""
    p = Path(path)
    return f"{p.relative_to(REPO) if REPO in p.parents else p.name}:{function}"


def source_text(path: str, line: int) -> str:
    try:
        return Path(path).read_text().splitlines()[line - 1].strip()
    except (OSError, IndexError):
        return ""


def profile(env_name: str, agents: int, episodes: int, top: int) -> dict:
    env, params = immorl_jax.make(env_name)
    keys = jax.random.split(jax.random.key(0), agents)
    w = np.full((agents, env.n_objectives), 1.0 / env.n_objectives, np.float32)
    run = lambda: jax.block_until_ready(sql.train_batch(keys, env, params, w, episodes, devices=1, report=True))  # noqa: E731
    run()  # compile
    start = time.perf_counter()
    run()
    wall = time.perf_counter() - start  # a warm call, untraced (tracing adds its own time)
    trace_dir = tempfile.mkdtemp(prefix="immorl_trace_")
    with jax.profiler.trace(trace_dir):
        q, stats, lanes = run()
    lane_steps = lanes.lane_steps / sql.lane_count(agents)  # iterations of the step loop
    times = kernel_times(trace_dir)
    sources = kernel_sources(DUMP)
    known = {name for name, _ in kernel_instructions(DUMP, "jit_batch")}
    by_function, launches = collections.Counter(), collections.Counter()
    by_line = collections.defaultdict(lambda: [0.0, 0])
    for name, (sec, n) in times.items():
        where = sources.get(name)
        fn = label(where[0], where[1]) if where else f"(no source line: {re.sub(r'[.0-9]+$', '', name)})"
        by_function[fn] += sec
        launches[fn] += n
        if where:
            entry = by_line[(where[0], where[2], fn)]
            entry[0] += sec
            entry[1] += n
    lines = sorted(by_line.items(), key=lambda kv: -kv[1][0])[:top]
    return {
        "bench": "step_profile", "env": env_name, "agents": agents, "episodes": episodes,
        "wall_s": wall, "kernels_s": sum(t for t, _ in times.values()),
        # busy time of trace events that name no kernel of the dumped program: the trace and
        # the HLO must speak of the same kernels, or the attribution is of something else
        "unmatched_s": sum(t for name, (t, _) in times.items() if name not in known),
        "launches": sum(n for _, n in times.values()), "kernels": len(times),
        "steps": lanes.steps, "lane_utilisation": lanes.utilisation, "step_iterations": lane_steps,
        "launches_per_iteration": sum(n for _, n in times.values()) / lane_steps,
        "by_function": dict(by_function.most_common()),
        "launches_by_function": {fn: launches[fn] / lane_steps for fn, _ in by_function.most_common()},
        "by_line": [{"file": str(Path(f).name), "line": ln, "function": fn, "source": source_text(f, ln),
                     "seconds": v[0], "launches": v[1]} for (f, ln, fn), v in lines],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", default="dst,rg,sar")
    p.add_argument("--agents", type=int, default=1000)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--top", type=int, default=12)
    p.add_argument("--program", default=None, metavar="METHOD",
                   help="instead of timing S-QL: count the kernels of reproduce --quick's program for METHOD")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    for env_name in args.envs.split(","):
        if args.program:
            shutil.rmtree(DUMP, ignore_errors=True)
            r = program_kernels(env_name, args.program)
            print(f"\n{env_name} {args.program}: {r['kernels']} kernels")
            for fn, k in r["by_function"].items():
                print(f"  {k:6d}  {100 * k / r['kernels']:5.1f} %  {fn}")
            if args.json:
                print(json.dumps({**r, **machine_info()}))
            continue
        shutil.rmtree(DUMP, ignore_errors=True)  # the next env's program is the last one dumped
        r = profile(env_name, args.agents, args.episodes, args.top)
        print(f"\n{env_name}: {r['agents']} agents x {r['episodes']} episodes, {r['steps']:,} steps, wall "
              f"{r['wall_s']:.3f} s (warm, untraced); kernels busy {r['kernels_s']:.3f} s ({r['kernels']} kernels, "
              f"{r['launches']:,} launches, {r['launches_per_iteration']:.0f} per iteration of the step loop, "
              f"{r['step_iterations']:,.0f} iterations of {sql.lane_count(r['agents'])} lanes, utilisation "
              f"{r['lane_utilisation']:.2f})")
        total = r["kernels_s"] or 1.0
        print("  busy %   busy s   launches/iteration  function")
        for fn, sec in r["by_function"].items():
            print(f"  {100 * sec / total:5.1f} %  {sec:7.3f}  {r['launches_by_function'][fn]:8.1f}            {fn}")
        print("  top lines:")
        for e in r["by_line"]:
            print(f"  {100 * e['seconds'] / total:5.1f} %  {e['file']}:{e['line']:<4} {e['function'].split(':')[-1]:<22} "
                  f"{e['source'][:70]}")
        if args.json:
            print(json.dumps({**r, **machine_info()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
