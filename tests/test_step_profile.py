"""``benchmarks/step_profile.py`` traces XLA's kernels back to our source lines: a small run
must find the S-QL step's own lines (the Q update, the row gather, the env step), and the kernels
its trace names must be the dumped program's, or its attribution table in
``benchmarks/README.md`` means nothing."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "step_profile.py"


def test_a_small_profile_names_the_step_lines():
    out = subprocess.run([sys.executable, str(SCRIPT), "--envs", "dst", "--agents", "16", "--episodes", "5",
                          "--json"], capture_output=True, text=True, check=True)
    (record,) = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    assert record["launches"] > 0 and record["step_iterations"] > 0
    # the trace's kernels are the dumped program's: were its events named otherwise (thunk
    # names, another module's kernels), most of the time would be unmatched and the attribution
    # below meaningless (at this size the lane report's own small program is about 4 %)
    assert record["unmatched_s"] < 0.25 * record["kernels_s"], record["unmatched_s"]
    functions = set(record["by_function"])
    for expected in ("immorl_jax/learners/sql.py:_block.<locals>.one_step",
                     "immorl_jax/envs/base.py:GridEnv.step_from_uniforms",
                     "immorl_jax/learners/sql.py:greedy_action"):
        assert expected in functions, sorted(functions)
    sourced = sum(s for fn, s in record["by_function"].items() if not fn.startswith("(no source line"))
    assert sourced > 0.5 * record["kernels_s"]
    lines = {(e["file"], e["source"].split("#")[0].strip()) for e in record["by_line"]}
    assert any(f == "sql.py" and "td * _per_row(active, td)" in src for f, src in lines), lines
