"""The results store survives its writer being killed at any moment (experiments.store, .jobs).

A sweep's only record of what is finished is ``DIR/runs/<stem>.json`` (and its CSV): resume
trusts every JSON it finds, so a truncated or mixed file would be reused as a result, and a
temporary taken for a result would be too. ``store.atomic_write`` promises that a reader sees
the old file or the whole new one; these tests SIGKILL real writer processes at random
moments and check that promise from outside, as a resumed run would see the folder:

* the store alone: a child process that imports nothing but ``store.py`` (loaded from its file,
  so no jax start-up: tens of kills cost seconds) saves large results in a loop, rewriting each
  of a few configurations again and again, and is killed at random delays. Each payload is a
  function of (configuration, generation), so every file at its final name can be recomputed
  and compared in full; its generation must be the last one acknowledged or the one in flight
  (the old file or the whole new one). ``load_all``/``find`` must see final names only, and the
  temporaries a kill leaves must be cleaned by the next write of their path, not pile up.
* the sweep: a child runs a small TLO sweep with ``jobs.run`` into a folder and is killed
  after a random number of saved configurations plus a random delay, a few times in a row on
  the same folder; an uninterrupted run then completes it, and every result must equal that of
  a run never interrupted (tests/test_cli.py kills ``reproduce`` once at a fixed moment; here
  the moments are random and repeated).

Kill moments come from a fixed seed, so a failure reproduces; they are in every assertion
message. ``--slow`` runs hundreds of store kills and more sweep kills.
"""

import csv
import functools
import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from immorl_jax.experiments import store

STORE_PY = os.path.abspath(store.__file__)

# --- the store alone ---------------------------------------------------------------------------

# Shared by the child (which writes it) and this process (which checks it): the result of
# configuration ``i`` at generation ``gen`` (the gen-th time it is written), about 1 MB of JSON.
PAYLOAD = '''
def payload(i, gen, seeds=1000, size=60_000):
    base = i * 1_000_003 + gen * 7919
    return {"schema": 1, "hash": f"{i:012x}", "env": "dst", "method": "tlo", "condition": "stationary",
            "seeds": seeds, "index": i, "gen": gen,
            "metrics": {"gen": [gen] * seeds, "value": [((base + s) % 9973) / 7.0 for s in range(seeds)]},
            "records": {"x": [((base + k) % 104729) / 3.0 for k in range(size)]}}
'''
exec(PAYLOAD)  # defines payload(i, gen) here too

# argv: store.py, out_dir, first step, configurations. Step s writes configuration s % n at
# generation s // n and prints s once save() has returned.
STORE_WRITER = PAYLOAD + '''
import importlib.util, itertools, sys
spec = importlib.util.spec_from_file_location("store_under_test", sys.argv[1])
store = importlib.util.module_from_spec(spec)
spec.loader.exec_module(store)
assert "jax" not in sys.modules, "store.py pulled in jax"
out, first, n = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
print("ready", flush=True)
for step in itertools.count(first):
    store.save(out, payload(step % n, step // n))
    print(step, flush=True)
'''

N_CONFIGS = 3


@functools.lru_cache(maxsize=2 * N_CONFIGS)
def _expected(i, gen):
    return payload(i, gen)


def _stem(i):
    return store.stem("dst", "tlo", "stationary", f"{i:012x}")


def _csv_gen(path, i, moment):
    """The generation of a CSV at its final name, after checking every row of it."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows and rows[0] == ["env", "method", "condition", "seed", "gen", "value"], (moment, path, rows[:1])
    gen = int(rows[1][4])
    want = _expected(i, gen)
    assert len(rows) == 1 + want["seeds"], (moment, path, len(rows))  # not cut short
    for s, row in enumerate(rows[1:]):
        assert row == ["dst", "tlo", "stationary", str(s), str(gen), repr(want["metrics"]["value"][s])], (moment, path, s)
    return gen


def _json_gen(path, i, moment):
    """The generation of a JSON at its final name, after comparing all of it."""
    with open(path) as f:
        got = json.load(f)  # a truncated file fails here
    assert got == _expected(i, got["gen"]), (moment, path)
    return got["gen"]


def _read_whole(out, moment):
    """Every result file at its final name, as a concurrent reader sees it: {i: (csv gen, json gen)}."""
    runs = store.runs_dir(out)
    gens = {}
    for i in range(N_CONFIGS):
        base = os.path.join(runs, _stem(i))
        j = _json_gen(base + ".json", i, moment) if os.path.exists(base + ".json") else None
        # the CSV is renamed into place before the JSON is written: a JSON never lacks its CSV
        c = _csv_gen(base + ".csv", i, moment) if j is not None or os.path.exists(base + ".csv") else None
        gens[i] = (c, j)
    return gens


def _store_kill_loop(tmp_path, kills, seed):
    out = str(tmp_path)
    runs = store.runs_dir(out)
    rng = random.Random(seed)
    step = 0  # the next step to write: the one in flight when a writer is killed
    acked = {}  # configuration -> last generation a writer saw saved
    pids = set()
    seen = {"temporary left": 0, "csv newer than json": 0, "json written, not acknowledged": 0}
    for n in range(kills):
        delay = rng.uniform(0.0, 0.3)  # a save takes ~0.05-0.1 s here: kills land in every phase
        proc = subprocess.Popen([sys.executable, "-c", STORE_WRITER, STORE_PY, out, str(step), str(N_CONFIGS)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        pids.add(proc.pid)
        assert proc.stdout.readline() == "ready\n", proc.communicate()[1]
        moment = f"kill {n + 1}/{kills} (seed {seed}): {delay * 1000:.0f} ms after start, steps from {step}"
        deadline = time.monotonic() + delay
        while time.monotonic() < deadline:
            _read_whole(out, moment + ", read while writing")
        proc.send_signal(signal.SIGKILL)
        _, err = proc.communicate()
        assert proc.returncode == -signal.SIGKILL, (moment, err[-2000:])
        done = [int(s) for s in proc.stdout_lines] if hasattr(proc, "stdout_lines") else None
        del done
        step = _after_kill(out, runs, proc, step, acked, pids, seen, moment)
    return out, step, acked, pids, seen


def _after_kill(out, runs, proc, step, acked, pids, seen, moment):
    """Checks the folder after a kill; returns the step in flight (where the next writer starts)."""
    raise NotImplementedError
