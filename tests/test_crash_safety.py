"""The results store survives its writer being killed at any moment (experiments.store, .jobs).

A sweep's only record of what is finished is ``DIR/runs/<stem>.json`` (and its CSV): a resumed
run trusts every JSON it finds, so a truncated or half-old, half-new file would be reused as a
result, and so would a temporary taken for one. ``store.atomic_write`` promises that a reader
sees the old file or the whole new one. These tests SIGKILL real writer processes at random
moments and check that promise from outside, as a resumed run sees the folder:

* the store alone: a child that imports nothing but ``store.py`` (loaded from its file: the
  package's ``__init__`` starts jax, 2-3 s a process, so tens of kills would cost minutes)
  saves 3 MB results in a loop, rewriting each of three configurations again and again, and
  is killed after a random delay, 30 times in a row on one folder. Each payload is a function
  of (configuration, generation), so every file at its final name is recomputed and compared
  in full, also while the child writes; its generation must be the last one the writer
  acknowledged or the one in flight. ``load_all``/``find`` must see final names only, and the
  temporary a kill leaves must go at the next write of its path instead of piling up.
* the sweep: a child runs a small TLO sweep through ``jobs.run`` and is killed after a random
  number of saved configurations plus a random delay, twice in a row on one folder; an
  uninterrupted run then completes it, and its results (and files) must equal those of a run
  never interrupted. (tests/test_cli.py kills ``reproduce`` once, when its first result
  appears; here the moments are random, repeated, and fall inside the sweep.)

Kill moments come from fixed seeds, so a failure can be rerun; they are in the assertion
messages. ``--slow``: 400 store kills, and 8 sweep kills in a sweep of 16 configurations.
"""

import csv
import functools
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time

import pytest

from immorl_jax.experiments import store

STORE_PY = os.path.abspath(store.__file__)


def _temporaries(runs):
    return sorted(f for f in os.listdir(runs) if f.endswith(".tmp")) if os.path.isdir(runs) else []


def _owner(name):
    """``(final name, pid)`` of a temporary ``<final>.<pid>.tmp``."""
    final, pid, _ = name.rsplit(".", 2)
    return final, int(pid)


# --- the store alone ---------------------------------------------------------------------------

# Shared by the child, which writes it, and this process, which checks it: the result of
# configuration ``i`` the gen-th time it is written (gen from 0): 3 MB of JSON, most of it a
# random string (quick to encode and parse, so the writes are a good part of a save's time).
PAYLOAD = '''
def payload(i, gen, seeds=1000, size=1_500_000):
    import random
    base = i * 1_000_003 + gen * 7919
    return {"schema": 1, "hash": f"{i:012x}", "env": "dst", "method": "tlo", "condition": "stationary",
            "seeds": seeds, "index": i, "gen": gen,
            "metrics": {"gen": [gen] * seeds, "value": [((base + s) % 9973) / 7.0 for s in range(seeds)]},
            "records": {"blob": random.Random(base).randbytes(size).hex()}}
'''
_ns: dict = {}
exec(PAYLOAD, _ns)
payload = _ns["payload"]  # the very function the child runs

# argv: store.py, out_dir, first step, configurations. Step s saves configuration s % n at
# generation s // n, then prints s.
STORE_WRITER = PAYLOAD + '''
import importlib.util, itertools, sys
spec = importlib.util.spec_from_file_location("store_under_test", sys.argv[1])
store = importlib.util.module_from_spec(spec)
spec.loader.exec_module(store)
assert "jax" not in sys.modules, "store.py imported jax"
out, first, n = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
print("ready", flush=True)
for step in itertools.count(first):
    store.save(out, payload(step % n, step // n))
    print(step, flush=True)
'''

N_CONFIGS = 3


@functools.lru_cache(maxsize=4 * N_CONFIGS)
def _expected(i, gen):
    return payload(i, gen)


def _base(runs, i):
    return os.path.join(runs, store.stem("dst", "tlo", "stationary", f"{i:012x}"))


def _csv_gen(path, i, moment):
    """The generation of the CSV at ``path``, after checking every row of it."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows and rows[0] == ["env", "method", "condition", "seed", "gen", "value"], (moment, path, rows[:1])
    assert len(rows) > 1, (moment, path, "no rows")
    gen = int(rows[1][4])
    want = _expected(i, gen)["metrics"]["value"]
    assert len(rows) == 1 + len(want), (moment, path, f"{len(rows) - 1} rows of {len(want)}")
    for s, row in enumerate(rows[1:]):
        assert row == ["dst", "tlo", "stationary", str(s), str(gen), repr(want[s])], (moment, path, s, row)
    return gen


def _json_gen(path, i, moment):
    """The generation of the JSON at ``path``, after comparing all of it."""
    with open(path) as f:
        text = f.read()
    try:
        got = json.loads(text)
    except ValueError as e:
        raise AssertionError(f"{moment}: {path} does not parse ({len(text)} characters): {e}") from None
    assert got == _expected(i, got["gen"]), (moment, path, "content is not the payload of its generation")
    return got["gen"]


def _generations(runs, moment):
    """``{i: (csv gen, json gen)}`` of the files at their final names, each read and checked whole."""
    gens = {}
    for i in range(N_CONFIGS):
        base = _base(runs, i)
        j = _json_gen(base + ".json", i, moment) if os.path.exists(base + ".json") else None
        if j is not None:  # the CSV is renamed into place before the JSON is written
            assert os.path.exists(base + ".csv"), (moment, base + ".json", "has no CSV")
        c = _csv_gen(base + ".csv", i, moment) if os.path.exists(base + ".csv") else None
        gens[i] = (c, j)
    return gens


def _check_after_kill(out, acked, inflight, pid, pids, seen, moment):
    """The folder after a writer (``pid``) was killed with step ``inflight`` unacknowledged."""
    runs = store.runs_dir(out)
    gens = _generations(runs, moment)
    i_now, g_now = inflight % N_CONFIGS, inflight // N_CONFIGS
    for i, (c, j) in gens.items():
        old = acked.get(i)
        if i != i_now:  # its last save returned: exactly that one
            assert (c, j) == (old, old), (moment, f"config {i}: csv gen {c}, json gen {j}, last saved {old}")
        else:  # the old file or the whole new one; the CSV goes first
            assert c in (old, g_now) and j in (old, g_now), (
                moment, f"config {i}: csv gen {c}, json gen {j}, last saved {old}, in flight {g_now}")
            assert j != g_now or c == g_now, (moment, f"config {i}: json gen {j} is newer than its csv ({c})")
            seen["csv newer than json"] += c == g_now and j != g_now
    finals = {os.path.basename(_base(runs, i)) + ext for i in range(N_CONFIGS) for ext in (".json", ".csv")}
    listed = set(os.listdir(runs)) if os.path.isdir(runs) else set()
    assert listed - finals <= set(_temporaries(runs)), (moment, sorted(listed))
    temps = _temporaries(runs)
    owners = [_owner(t) for t in temps]
    in_flight = {os.path.basename(_base(runs, i_now)) + ext for ext in (".json", ".csv")}
    # A temporary is left only by a killed writer, and only for the step in flight: every older
    # one went when its path was next written.
    assert all(f in in_flight and p in pids for f, p in owners), (moment, temps, "stale temporaries kept")
    assert len({f for f, _ in owners}) == len(owners), (moment, temps, "two temporaries of one path")
    seen["temporary left"] += any(p == pid for _, p in owners)
    # The readers see results only: every JSON whole, no temporary.
    present = [i for i, (_, j) in gens.items() if j is not None]
    assert store.load_all(out) == [_expected(i, gens[i][1]) for i in present], moment
    for i in range(N_CONFIGS):
        assert store.find(out, f"{i:012x}") == (_base(runs, i) + ".json" if i in present else None), moment


def _store_kill_loop(tmp_path, kills, seed):
    out = str(tmp_path)
    runs = store.runs_dir(out)
    rng = random.Random(seed)
    step = 0  # where the next writer starts: the step in flight when the last one was killed
    acked, pids = {}, set()
    seen = {"temporary left": 0, "csv newer than json": 0}
    for n in range(kills):
        delay = rng.uniform(0.0, 0.25)  # a step takes 0.04-0.1 s here: every phase of it is hit
        moment = f"store kill {n + 1}/{kills} (seed {seed}): {delay * 1000:.0f} ms after a writer started at step {step}"
        proc = subprocess.Popen([sys.executable, "-c", STORE_WRITER, STORE_PY, out, str(step), str(N_CONFIGS)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        pids.add(proc.pid)
        try:
            assert proc.stdout.readline() == "ready\n", (moment, proc.stderr.read())
            deadline = time.monotonic() + delay
            while time.monotonic() < deadline:  # a reader during the writes sees whole files only
                _generations(runs, moment + " (read while it wrote)")
                time.sleep(0.005)  # and leaves the writer a core
        finally:
            proc.send_signal(signal.SIGKILL)
            lines, err = proc.communicate()  # reaped: its pid is no longer a live process
        assert proc.returncode == -signal.SIGKILL, (moment, "the writer died on its own", err[-2000:])
        done = [int(s) for s in lines.split()]
        for s in done:
            acked[s % N_CONFIGS] = s // N_CONFIGS
        inflight = done[-1] + 1 if done else step
        _check_after_kill(out, acked, inflight, proc.pid, pids, seen, f"{moment}, {len(done)} saves done")
        step = inflight
    return out, step, seen


@pytest.mark.parametrize("kills, seed", [(30, 1), pytest.param(400, 2, marks=pytest.mark.slow)])
def test_a_writer_killed_at_random_moments_leaves_only_whole_results(tmp_path, kills, seed):
    out, step, seen = _store_kill_loop(tmp_path, kills, seed)
    # the kills did land inside saves, in each of their windows
    assert seen["temporary left"] >= 1 and seen["csv newer than json"] >= 1, seen
    # one more pass, by a writer that is not killed, finishes the step in flight and the rest
    for s in range(step, step + N_CONFIGS):
        store.save(out, payload(s % N_CONFIGS, s // N_CONFIGS))
    runs = store.runs_dir(out)
    assert _temporaries(runs) == [], "temporaries outlived a rewrite of their path"
    gens = _generations(runs, "after the last pass")
    assert gens == {i: (g, g) for i in range(N_CONFIGS) for g in [(step + (i - step) % N_CONFIGS) // N_CONFIGS]}
    assert len(store.load_all(out)) == N_CONFIGS


def test_an_interrupted_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    path = str(tmp_path / "a.json")
    store.write_json(path, {"v": 1})

    def interrupted(fd):
        raise KeyboardInterrupt  # Ctrl-C between the write and the rename

    monkeypatch.setattr(os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        store.write_json(path, {"v": 2})
    monkeypatch.undo()
    assert store.load(path) == {"v": 1}
    assert os.listdir(tmp_path) == ["a.json"]


def test_a_write_removes_its_paths_temporaries_of_dead_writers_only(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # exited and reaped
    live = os.getppid()
    path = str(tmp_path / "a.json")
    planted = {f"a.json.{dead.pid}.tmp": False, f"a.json.{live}.tmp": True,  # True: must stay
               f"b.json.{dead.pid}.tmp": True, "a.json.backup.tmp": True}
    for name in planted:
        (tmp_path / name).write_text('{"partial')
    store.atomic_write(path, "{}")
    assert sorted(os.listdir(tmp_path)) == sorted(["a.json", *(n for n, keep in planted.items() if keep)])
    assert store.load(path) == {}


# --- the sweep ---------------------------------------------------------------------------------

# The sweep, built the same way by the child and by this process. TINY: the budgets of
# test_jobs.TINY, 3 seeds a configuration, so the compile cache serves both files.
SWEEP = '''
TINY = dict(
    n_episodes=200, episodes_per_proposal=25, warmup_proposals=2, predictor_fit_steps=20,
    predictor_steps_per_sample=2, explorer_updates_per_proposal=2, explorer_batch_size=4,
    episodes_per_weight=50, tlo_preferences=4, test_preferences=3, test_episodes_per_preference=100,
    eval_episodes=2,
)


def sweep_jobs(n):
    """n configurations: alpha = 0.03, 0.06, ..."""
    from immorl_jax.experiments import config as C, jobs
    base = C.preset("default", method="tlo", **TINY)
    alphas = [round(0.03 * (k + 1), 2) for k in range(n)]
    return [jobs.Job("dst", base.replace(alpha=a), seeds=3, key=7, label=f"alpha={a}") for a in alphas]


def run_sweep(js, out, on_result=None):
    """The sweep, one configuration more per jobs.run call: each call reuses what is on disk and
    runs the next one, so results land one at a time and every call runs the same program (one
    call over the whole sweep would compile a program per count of missing configurations)."""
    from immorl_jax.experiments import jobs
    for k in range(1, len(js) + 1):
        out_k = jobs.run(js[:k], out, on_result=on_result)
    return out_k
'''
exec(SWEEP, _ns)
sweep_jobs, run_sweep = _ns["sweep_jobs"], _ns["run_sweep"]  # the child's own

# argv: out_dir, configurations. Waits for a line on stdin before loading the program and before
# the sweep; prints "saved <hash>" as each new result is saved.
SWEEP_WRITER = SWEEP + '''
import os, sys
import jax
from immorl_jax import disk_cache
disk_cache.enable()  # the session's cache, $IMMORL_JAX_CACHE_DIR (conftest)
from immorl_jax.experiments import jobs
js = sweep_jobs(int(sys.argv[2]))
print("imported", flush=True)
sys.stdin.readline()
jobs.run(js[:1])  # the program, from the compile cache; nothing written
print("ready", flush=True)
sys.stdin.readline()
run_sweep(js, sys.argv[1], on_result=lambda j, r, reused: reused or print("saved", j.hash, flush=True))
print("done", flush=True)
'''


class _Writer:
    """A sweep child, started ahead of its turn (jax's import and the program load take seconds)."""

    def __init__(self, out, n_jobs, log):
        self.log = log
        with open(log, "w") as err:
            self.proc = subprocess.Popen([sys.executable, "-c", SWEEP_WRITER, out, str(n_jobs)], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=err, text=True)
        self.watchdog = threading.Timer(600, self.proc.kill)  # a hung child fails the test, not CI
        self.watchdog.start()

    def expect(self, word, moment=""):
        line = self.proc.stdout.readline()
        if not line.startswith(word):
            self.proc.kill()
            with open(self.log) as f:
                raise AssertionError(f"{moment}: the child said {line!r}, not {word!r}: {f.read()[-3000:]}")
        return line

    def send(self):
        self.proc.stdin.write("\n")
        self.proc.stdin.flush()


def _without_seconds(result):
    return {k: v for k, v in result.items() if k != "seconds"}  # wall times differ run to run


def _check_sweep_files(out, reference, ref_csv, moment):
    """Every file at a final name in ``out``: whole, and equal to the never-interrupted run's."""
    runs = store.runs_dir(out)
    names = [n for n in (os.listdir(runs) if os.path.isdir(runs) else []) if not n.endswith(".tmp")]
    finished = set()
    for n in names:
        digest = n.rsplit("-", 1)[1].split(".")[0]
        assert digest in reference, (moment, n)
        with open(os.path.join(runs, n), "rb") as f:
            data = f.read()
        if n.endswith(".json"):
            try:
                got = json.loads(data)
            except ValueError as e:
                raise AssertionError(f"{moment}: {n} does not parse ({len(data)} bytes): {e}") from None
            assert _without_seconds(got) == _without_seconds(reference[digest]), (moment, n)
            finished.add(digest)
        else:
            assert n.endswith(".csv") and data == ref_csv[digest], (moment, n, "not the whole CSV")
    for digest in finished:  # the CSV is renamed into place before the JSON is written
        r = reference[digest]
        csv_name = store.stem(r["env"], r["method"], r["condition"], digest) + ".csv"
        assert csv_name in names, (moment, digest, "JSON without CSV")
    return finished


def _sweep_kill_chain(tmp_path, kills, n_jobs, seed):
    js = sweep_jobs(n_jobs)
    out, ref_dir = str(tmp_path / "killed"), str(tmp_path / "never-killed")
    rng = random.Random(seed)
    spawned = []

    def spawn():
        spawned.append(_Writer(out, n_jobs, str(tmp_path / f"child{len(spawned)}.log")))
        return spawned[-1]

    pending = [spawn() for _ in range(min(2, kills))]  # they import jax while this process compiles
    try:
        # The reference: the same sweep, never interrupted (and the program into the compile cache).
        reference = {r["hash"]: r for r in run_sweep(js, ref_dir)}
        ref_csv = {}
        for h in reference:
            with open(store.find(ref_dir, h)[:-5] + ".csv", "rb") as f:
                ref_csv[h] = f.read()
        for w in pending:
            w.send()  # the program is in the cache now: load it
        kill_log, states, pids = [], [], set()
        for n in range(kills):
            before = _check_sweep_files(out, reference, ref_csv, f"before sweep kill {n + 1}")
            if len(before) == n_jobs:
                break  # a child finished the sweep before its kill: nothing left to interrupt
            # a configuration takes ~0.04 s to run and save here: a kill lands within the next two
            after_saves, delay = rng.randrange(min(3, n_jobs - len(before))), rng.uniform(0.0, 0.05)
            kill_log.append(f"kill {n + 1}: {delay * 1000:.0f} ms after {after_saves} new saves, {len(before)} done before")
            moment = f"sweep kill {n + 1}/{kills} (seed {seed}; {'; '.join(kill_log)})"
            w = pending.pop(0)
            if len(spawned) < kills:  # the next child loads while this one runs
                pending.append(spawn())
                pending[-1].send()
            w.expect("imported", moment)
            w.expect("ready", moment)
            pids.add(w.proc.pid)
            w.send()
            acked = {w.expect("saved", moment).split()[1] for _ in range(after_saves)}
            deadline = time.monotonic() + delay
            while time.monotonic() < deadline:  # a reader meanwhile sees whole files only
                _check_sweep_files(out, reference, ref_csv, moment + " (read while it ran)")
                time.sleep(0.005)
            w.proc.send_signal(signal.SIGKILL)
            lines, _ = w.proc.communicate()
            acked |= {ln.split()[1] for ln in lines.splitlines() if ln.startswith("saved")}
            finished = _check_sweep_files(out, reference, ref_csv, moment)
            assert before | acked <= finished, (moment, "a saved configuration is missing")
            assert len(finished - before - acked) <= 1, (moment, "more than the one in flight finished unannounced")
            # A temporary is left by a killed child, only for a configuration not finished (the
            # one it was saving): any other went when its path was written again.
            owners = [_owner(t) for t in _temporaries(store.runs_dir(out))]
            unfinished = [p in pids and f.rsplit("-", 1)[1].split(".")[0] not in finished for f, p in owners]
            assert all(unfinished), (moment, owners)
            assert len({f for f, _ in owners}) == len(owners), (moment, owners, "two temporaries of one path")
            # The readers see the finished results only.
            assert sorted(r["hash"] for r in store.load_all(out)) == sorted(finished), moment
            for h, r in reference.items():
                want = os.path.join(store.runs_dir(out), store.stem(r["env"], r["method"], r["condition"], h) + ".json")
                assert store.find(out, h) == (want if h in finished else None), (moment, h)
            states.append(len(finished))
        assert any(0 < s < n_jobs for s in states), ("no kill left a partly finished sweep", kill_log, states)

        # An uninterrupted run completes it: what the kills left is reused as it is.
        kept = {}
        for h in _check_sweep_files(out, reference, ref_csv, "after the last kill"):
            with open(store.find(out, h), "rb") as f:
                kept[h] = f.read()
        reused = {}
        final = run_sweep(js, out, on_result=lambda j, r, was_reused: reused.setdefault(j.hash, was_reused))
        assert {h for h, r in reused.items() if r} == set(kept), kill_log
        for r in final:
            assert r["metrics"] == reference[r["hash"]]["metrics"], (kill_log, r["label"])
            assert r["records"] == reference[r["hash"]]["records"], (kill_log, r["label"])
            assert _without_seconds(r) == _without_seconds(reference[r["hash"]]), (kill_log, r["label"])
        assert _check_sweep_files(out, reference, ref_csv, "after the final run") == set(reference)
        for h, data in kept.items():
            with open(store.find(out, h), "rb") as f:
                assert f.read() == data, (kill_log, h, "a finished result was rewritten")
        assert _temporaries(store.runs_dir(out)) == [], kill_log
    finally:
        for w in spawned:
            w.watchdog.cancel()
            if w.proc.poll() is None:
                w.proc.kill()
            w.proc.communicate()


@pytest.mark.parametrize("kills, n_jobs, seed", [(2, 6, 2), pytest.param(8, 16, 4, marks=pytest.mark.slow)])
def test_a_sweep_killed_at_random_moments_resumes_to_the_uninterrupted_results(tmp_path, kills, n_jobs, seed):
    import jax

    # Every compiled program into the cache, the many small ones of a run's set-up included:
    # a child then loads its program in ~3 s rather than ~7 s.
    old = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    try:
        _sweep_kill_chain(tmp_path, kills, n_jobs, seed)
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", old)
