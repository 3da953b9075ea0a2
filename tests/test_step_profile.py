"""``benchmarks/step_profile.py`` traces XLA's kernels back to our source lines: a small run
must find the S-QL step's own lines (the Q update, the row gather, the env step), and the kernels
its trace names must be the dumped program's, or its attribution table in
``benchmarks/README.md`` means nothing."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "step_profile.py"


EXPECTED_FUNCTIONS = ("immorl_jax/learners/loop.py:_block.<locals>.one_step",
                      "immorl_jax/envs/base.py:GridEnv.step_from_uniforms",
                      "immorl_jax/learners/qtable.py:greedy_action")


def _small_profile():
    out = subprocess.run([sys.executable, str(SCRIPT), "--envs", "dst", "--agents", "16", "--episodes", "5",
                          "--json"], capture_output=True, text=True, check=True)
    (record,) = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    return record


UPDATE_LINE = "td * _per_row(active, td)"  # the Q update's line in loop.py


def _lines(record) -> set:
    return {(e["file"], e["source"].split("#")[0].strip()) for e in record["by_line"]}


def _names_the_update(record) -> bool:
    return any(f == "loop.py" and UPDATE_LINE in src for f, src in _lines(record))


def test_a_small_profile_names_the_step_lines():
    record = _small_profile()
    # On a loaded machine the profiler's trace has missed a function's kernels, or the update
    # line's (its events, not the program: the same run passes alone); one second profile,
    # then the same checks.
    if not (set(EXPECTED_FUNCTIONS) <= set(record["by_function"]) and _names_the_update(record)):
        record = _small_profile()
    assert record["launches"] > 0 and record["step_iterations"] > 0
    # the trace's kernels are the dumped program's: were its events named otherwise (thunk
    # names, another module's kernels), most of the time would be unmatched and the attribution
    # below meaningless (at this size the lane report's own small program is about 4 %)
    assert record["unmatched_s"] < 0.25 * record["kernels_s"], record["unmatched_s"]
    functions = set(record["by_function"])
    for expected in EXPECTED_FUNCTIONS:
        assert expected in functions, sorted(functions)
    # Most kernel launches trace back to a source line (here about 63 %; the rest are XLA's
    # copies). Counted in launches, not seconds: the counts are the program's, where the time
    # shares move with the machine's load (on a busy CI machine the copies once took 66 % of
    # the kernel time).
    launches = record["launches_by_function"]
    sourced = sum(n for fn, n in launches.items() if not fn.startswith("(no source line"))
    assert sourced > 0.5 * sum(launches.values()), launches
    assert _names_the_update(record), _lines(record)


def test_hlo_kernels_counts_the_kernels_of_a_hand_written_module():
    # By hand: the entry's fusion and copy are kernels; the fused computation's sine runs
    # inside the fusion, and parameters, tuples and the while loop itself are no kernels; the
    # loop body's add is one (a kernel per iteration).
    from _common import hlo_kernels

    text = """HloModule jit_f

%fused_computation (p: f32[4]) -> f32[4] {
  %p = f32[4]{0} parameter(0)
  ROOT %sine.1 = f32[4]{0} sine(%p)
}

%body (s: (f32[4])) -> (f32[4]) {
  %s = (f32[4]{0}) parameter(0)
  %v = f32[4]{0} get-tuple-element(%s), index=0
  %add.2 = f32[4]{0} add(%v, %v)
  ROOT %t = (f32[4]{0}) tuple(%add.2)
}

ENTRY %main (x: f32[4]) -> f32[4] {
  %x = f32[4]{0} parameter(0)
  %fusion = f32[4]{0} fusion(%x), kind=kLoop, calls=%fused_computation
  %init = (f32[4]{0}) tuple(%fusion)
  %loop = (f32[4]{0}) while(%init), condition=%cond, body=%body
  %out = f32[4]{0} get-tuple-element(%loop), index=0
  ROOT %copy.3 = f32[4]{0} copy(%out)
}
"""
    assert hlo_kernels(text) == [("add.2", "add"), ("fusion", "fusion"), ("copy.3", "copy")]
