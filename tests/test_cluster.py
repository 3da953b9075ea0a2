"""Studies on an executor (``jobs.run(..., executor=...)``): real worker processes on loopback.

- a Dask ``LocalCluster`` of 2 worker processes runs a small grid: every per-seed number equals
  the in-process run's, seed for seed, and the results folder holds the same files;
- a worker SIGKILLed while it holds a task: the study completes, with the same numbers and no
  duplicate or partial file;
- a task that raises: the study stops with that error, the finished results kept; the rerun
  completes only what is missing;
- a ``ProcessPoolExecutor`` (spawn) gives the same numbers too; ``--cluster`` on the CLI.

Runs on one device per process (``devices=1``), where a row's numbers do not depend on the
batch it ran in. Expected values: the in-process run of the same jobs (``executor=None``).
"""

import concurrent.futures
import multiprocessing
import os
import signal
import threading
import time

import pytest

distributed = pytest.importorskip("distributed")

from immorl_jax.experiments import config as C  # noqa: E402
from immorl_jax.experiments import jobs, store  # noqa: E402

import cluster_faults  # noqa: E402
from test_experiment2 import SMALL  # noqa: E402

METHODS = ("tlo", "null")  # two programs, each serving both conditions


def grid(**changes):
    return [jobs.Job("dst", C.preset("default", method=m, condition=c, **{**SMALL, **changes}), seeds=3, key=7)
            for m in METHODS for c in C.CONDITIONS]


def same(a, b):
    assert [r["hash"] for r in a] == [r["hash"] for r in b]
    for x, y in zip(a, b):
        assert x["metrics"] == y["metrics"], x["hash"]
        assert x["records"] == y["records"], x["hash"]
        assert x["per_preference_median"] == y["per_preference_median"], x["hash"]


def files(folder):
    return sorted(os.listdir(store.runs_dir(folder)))


@pytest.fixture(scope="module")
def reference():
    return jobs.run(grid(), devices=1)


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       host="127.0.0.1")  # loopback only
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_a_local_cluster_gives_the_in_process_numbers_and_files(client, reference, tmp_path):
    here, there = str(tmp_path / "here"), str(tmp_path / "there")
    jobs.run(grid(), here, devices=1)
    # task_rows=2: a job's 3 seeds are split between tasks and joined back.
    got = jobs.run(grid(), there, devices=1, executor=client.get_executor(pure=False), task_rows=2)
    same(got, reference)
    assert files(there) == files(here) and len(files(there)) == 2 * len(grid())
    for name in files(there):
        if name.endswith(".json"):
            assert store.load(os.path.join(store.runs_dir(there), name))["metrics"] == \
                store.load(os.path.join(store.runs_dir(here), name))["metrics"]


@pytest.mark.slow  # a minute of the default run; a task's failure and the numbers are checked below
def test_a_worker_killed_mid_task_loses_nothing(client, tmp_path):
    # A budget of its own, so the workers compile (seconds) and the kill lands in a task.
    job_list = grid(test_episodes_per_preference=50)
    want = jobs.run(job_list, devices=1)
    out = str(tmp_path)
    result, errors = {}, []

    def study():
        try:
            result["got"] = jobs.run(job_list, out, devices=1, executor=client.get_executor(pure=False), task_rows=3)
        except BaseException as err:  # noqa: BLE001  (reported below)
            errors.append(err)

    t = threading.Thread(target=study)
    t.start()
    deadline = time.time() + 60
    busy = {}
    while time.time() < deadline and not any(busy.values()):
        busy = client.processing()
        time.sleep(0.05)
    victim = next(w for w, keys in busy.items() if keys)
    pid = client.run(os.getpid, workers=[victim])[victim]
    os.kill(pid, signal.SIGKILL)
    t.join(240)
    assert not t.is_alive() and not errors, errors
    same(result["got"], want)
    names = files(out)
    assert len(names) == 2 * len(job_list) and not [n for n in names if n.endswith(".tmp")]


class FailingExecutor(concurrent.futures.Executor):
    """Submits to ``inner``, except the ``fail``-th task, which raises in the worker once
    ``n_saved`` results are saved in ``runs_dir``."""

    def __init__(self, inner, fail: int, runs_dir: str, n_saved: int):
        self.inner, self.fail, self.n = inner, fail, 0
        self.runs_dir, self.n_saved = runs_dir, n_saved

    def submit(self, fn, *args, **kwargs):
        self.n += 1
        if self.n == self.fail:
            return self.inner.submit(cluster_faults.fail_once_saved, *args, self.runs_dir, self.n_saved)
        return self.inner.submit(fn, *args, **kwargs)


def test_a_task_that_raises_stops_the_study_and_keeps_what_finished(client, reference, tmp_path):
    out = str(tmp_path)
    # One task per program: TLO's (both conditions) first, then null's, which fails once TLO's
    # two results have come back and been saved.
    failing = FailingExecutor(client.get_executor(pure=False), fail=2, runs_dir=store.runs_dir(out), n_saved=2)
    with pytest.raises(RuntimeError, match="failed on purpose"):
        jobs.run(grid(), out, devices=1, executor=failing)
    tlo_jobs = [j for j in grid() if j.config.method == "tlo"]
    assert sorted(n for n in files(out) if n.endswith(".json")) == sorted(
        os.path.basename(store.find(out, j.hash)) for j in tlo_jobs)
    told = []
    rerun = jobs.run(grid(), out, devices=1, on_result=lambda j, r, reused: told.append((j.config.method, reused)))
    assert sorted(told) == sorted([("tlo", True)] * 2 + [("null", False)] * 2)  # only the missing ran
    same(rerun, reference)


def test_a_process_pool_gives_the_same_numbers(reference):
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        same(jobs.run(grid(), devices=1, executor=pool), reference)


@pytest.mark.slow  # the CLI's --cluster path; the LocalCluster's numbers and files are checked above
def test_the_cli_runs_a_study_on_a_local_cluster(reference, tmp_path, capsys):
    from immorl_jax import cli

    sets = [f"{k}={v}" for k, v in SMALL.items()]
    rc = cli.main(["reproduce", "--envs", "dst", "--methods", *METHODS, "--seeds", "3", "--key", "7",
                   "--devices", "1", "--quiet", "--no-figures", "--cluster", "local:2", "--out", str(tmp_path),
                   "--set", *sets])
    assert rc == 0
    by_hash = lambda rs: sorted(rs, key=lambda r: r["hash"])  # noqa: E731
    same(by_hash(store.load_all(str(tmp_path))), by_hash(reference))


@pytest.mark.parametrize("spec", ["local:0", "local", "http//x", "8786"])
def test_a_bad_cluster_spec_is_one_clear_error(spec, capsys):
    from immorl_jax import cli

    with pytest.raises(SystemExit) as err:
        cli.main(["run", "--cluster", spec, "--seeds", "2"])
    assert err.value.code == 2
    assert "--cluster must be local:N" in capsys.readouterr().err
