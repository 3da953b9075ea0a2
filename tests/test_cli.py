"""The ``immorl-jax`` command line, run as a user runs it: in a subprocess.

Every run shares the session's compile cache (conftest), and the runs that compile use one
small grid (DST, TLO and RM-MORL, the quick preset, 3 seeds), so each program compiles once.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

# Two programs (one per env), so the kill after the first one's files leaves work to resume:
# two methods of one env share a bundle, whose four files are written within milliseconds
SMALL = ["--quick", "--seeds", "3", "--envs", "dst", "rg", "--methods", "tlo"]


def _command():
    script = os.path.join(os.path.dirname(sys.executable), "immorl-jax")
    if os.path.exists(script):  # the console script pyproject.toml declares
        return [script]
    return [sys.executable, "-m", "immorl_jax.cli"]  # a checkout run without installing


def cli(*args, timeout=600, cwd=None):
    return subprocess.run([*_command(), *args], capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})


def test_the_console_script_is_installed():
    if not os.path.exists(_command()[0]):
        pytest.skip("package not installed (pip install .): the console script is absent")
    assert "reproduce" in cli("--help").stdout


# One of each kind of error (argparse's, the config's, a command's own), as a user's shell sees
# them; tests/test_bad_inputs.py checks many more messages through cli.main, in this process.
ERRORS = [
    (["run", "--env", "dsx"], "--env"),
    (["reproduce", "--set", "gamma=1.5"], "--set gamma"),
    (["report", "/no/such/folder"], "DIR"),
]


@pytest.fixture(scope="module")
def error_runs():
    """Every bad command line of ERRORS, started at once (each is a jax start-up, ~3 s)."""
    procs = [subprocess.Popen([*_command(), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for args, _ in ERRORS]
    return [(p.wait(timeout=300), p.stderr.read()) for p in procs]


@pytest.mark.parametrize("case", range(len(ERRORS)), ids=[" ".join(a) for a, _ in ERRORS])
def test_a_bad_option_is_one_line_and_exit_code_2(error_runs, case):
    code, stderr = error_runs[case]
    option = ERRORS[case][1]
    assert code == 2, stderr
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and option in lines[0], lines


def test_report_refuses_a_folder_without_results(tmp_path):
    p = cli("report", str(tmp_path), timeout=120)
    assert p.returncode == 2 and "holds no results" in p.stderr and "Traceback" not in p.stderr


def test_run_prints_its_metrics(tmp_path):
    # 6 seeds of one condition: the same program (and batch) as reproduce's two conditions x 3
    p = cli("run", "--env", "dst", "--method", "tlo", "--preset", "quick", "--seeds", "6", "--quiet",
            "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "dst tlo stationary: 6 seeds, 250 training episodes" in p.stdout
    assert "sum of median rewards" in p.stdout and "hypervolume" in p.stdout
    (saved,) = [f for f in os.listdir(tmp_path / "runs") if f.endswith(".json")]
    with open(tmp_path / "runs" / saved) as f:
        result = json.load(f)
    assert result["seeds"] == 6 and len(result["metrics"]["hypervolume"]) == 6


def test_reproduce_survives_sigkill_resumes_and_reports(tmp_path):
    """reproduce is killed (SIGKILL) as soon as its first configuration is saved; every file
    left is whole; the same command then reuses those files unchanged, runs the rest and writes
    the report; `report` renders it again from the folder alone."""
    out = tmp_path / "paper"
    runs = out / "runs"
    proc = subprocess.Popen([*_command(), "reproduce", *SMALL, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = None
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        done = sorted(f for f in os.listdir(runs) if f.endswith(".json")) if runs.exists() else []
        if done:
            first = done[0]
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert first is not None, "no configuration finished before the deadline"
    kept = {f: (runs / f).read_bytes() for f in os.listdir(runs) if f.endswith(".json")}
    for data in kept.values():
        json.loads(data)  # every file left behind is whole
    # the first program's configurations: its env's two conditions and its run at equal steps
    # (one bundle: jobs._units keeps a method's groups together)
    assert 1 <= len(kept) <= 3
    stamps = {f: os.stat(runs / f).st_mtime_ns for f in kept}

    p = cli("reproduce", *SMALL, "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert p.stderr.count(": reused") == len(kept)
    assert f"report: {out / 'report.md'}" in p.stdout
    final = sorted(f for f in os.listdir(runs) if f.endswith(".json"))
    assert len(final) == 6  # 2 envs x 2 conditions, and each env's run at equal steps
    for f, data in kept.items():  # reused unchanged
        assert (runs / f).read_bytes() == data and os.stat(runs / f).st_mtime_ns == stamps[f]
    assert not [f for f in os.listdir(runs) if ".tmp" in f]

    text = (out / "report.md").read_text()
    for n in (5, 6, 7, 8):
        assert f"### Table {n}:" in text
    assert "## At equal experience" in text and "| TLO | epsilon 0.1 |" in text
    assert os.listdir(out / "figures") and all(f.endswith(".png") for f in os.listdir(out / "figures"))
    os.remove(out / "report.md")
    shutil.rmtree(out / "figures")
    p = cli("report", str(out))
    assert p.returncode == 0, p.stderr
    assert (out / "report.md").read_text().count("### Table") == 4 and os.listdir(out / "figures")
