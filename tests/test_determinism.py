"""Determinism: the same config and seed give bit-identical results in a fresh process, on 1 or
2 devices, and in a sweep or alone; every result file records its versions and config hash.

- A fresh Python process (its own XLA client, programs loaded from the compile cache or
  compiled again) writes RM-MORL's results in both conditions; they must equal, number for
  number, the results this process computes. The file carries the versions and the hash a
  ``Job`` gives.
- Every method gives the same numbers, bit for bit, on 1 and 2 host devices (in the default
  run: 3 seeds of each condition, every method in one bundle; behind ``--slow``: 18 rows of a sweep, which
  run as chunked and padded calls). ``tests/test_jobs.py`` shows the same for TLO's chunking
  in the default suite. Behind ``--slow`` a sweep also equals its settings run alone, for
  every method.

Expected values: the definition of determinism (equal to another run of the same thing); no
number comes from the code under test alone.
"""

import json
import os
import subprocess
import sys

import immorl_jax
import pytest

from immorl_jax.experiments import jobs, reproduce, store
from immorl_jax.experiments import config as C
from test_experiment2 import SMALL

# Jobs test_cli's reproduce run makes (quick preset, DST, RM-MORL in both conditions, 3 seeds,
# key 0), so the session's compile cache serves both processes: training (the predictor, RFPB,
# S-QL while objects move) and the test phase.
SPEC = {"quick": True, "seeds": 3, "key": 0, "envs": ["dst"], "methods": ["rm-morl"]}

CHILD = """
import json, os, sys
import jax
from immorl_jax import disk_cache
disk_cache.enable()  # the session's cache, $IMMORL_JAX_CACHE_DIR (conftest)
import immorl_jax
from immorl_jax.experiments import jobs, reproduce
spec, out = json.loads(sys.argv[1]), sys.argv[2]
jobs.run(reproduce.paper_jobs(**spec), out, progress=False)
"""


def test_a_fresh_process_gives_bit_identical_results(tmp_path):
    p = subprocess.run([sys.executable, "-c", CHILD, json.dumps(SPEC), str(tmp_path)], capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    js = reproduce.paper_jobs(**SPEC)
    here = jobs.run(js)
    assert len(js) == 2
    for job, mine in zip(js, here):
        path = store.find(str(tmp_path), job.hash)
        assert path is not None, f"{job.label or job.config.method}: no result file"
        theirs = store.load(path)
        what = (job.config.method, job.config.condition)
        assert theirs["records"] == mine["records"], what
        assert theirs["metrics"] == mine["metrics"], what
        assert theirs["hash"] == job.hash == store.config_hash("dst", job.seeds, job.key, job.config)
        assert set(theirs["versions"]) >= {"immorl_jax", "jax", "jaxlib", "numpy", "python", "platform"}
        assert theirs["config"] == json.loads(json.dumps(mine["config"]))


TWO_DEVICES = """
import json, sys
import jax
import numpy as np
import immorl_jax
from immorl_jax.experiments import jobs
from immorl_jax.experiments import config as C
assert jax.local_device_count() == 2, jax.local_device_count()
spec = json.loads(sys.argv[1])
base = C.preset("default", method=spec["method"], **spec["small"])
# 9 seeds x 2 settings = 18 rows: uneven over 2 devices, and past the methods' 8 rows per device
js = [jobs.Job("dst", base.replace(alpha=a), seeds=9, key=3) for a in (0.1, 0.4)]
two = [r["records"] for r in jobs.run(js, devices=2, progress=False)]
one = [r["records"] for r in jobs.run(js, devices=1, progress=False)]
alone = [jobs.run([j], devices=1, progress=False)[0]["records"] for j in js]
# Per record field, the largest relative difference between the 2- and 1-device runs
rel = {}
for a, b in zip(two, one):
    for part in a:
        for field in a[part]:
            x, y = np.asarray(a[part][field], float), np.asarray(b[part][field], float)
            d = np.abs(x - y) / np.maximum(np.abs(y), 1.0)
            rel[f"{part}.{field}"] = max(rel.get(f"{part}.{field}", 0.0), float(np.nanmax(d, initial=0.0)))
print(json.dumps({"devices": two == one, "sweep": one == alone, "differ": {k: v for k, v in rel.items() if v}}))
"""

# Until issue 20, IM-MORL's and RM-MORL's predictor outputs, errors, intrinsic rewards and beta
# differed between 1 and 2 devices by float32 rounding: the multi-device program went through
# XLA's SPMD pipeline, which simplified some divisions differently (``immorl_jax.parallel``).
# Every slice now runs the same one-device program, so every record must be equal.


@pytest.mark.slow
@pytest.mark.parametrize("method", immorl_jax.methods.names())
def test_two_devices_and_a_sweep_change_no_number(method):
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    spec = {"method": method, "small": SMALL}
    p = subprocess.run([sys.executable, "-c", TWO_DEVICES, json.dumps(spec)], capture_output=True, text=True,
                       timeout=1200, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["sweep"], "a sweep's rows differ from the settings run alone"
    assert out["devices"] and not out["differ"], out["differ"]


@pytest.fixture(scope="module")
def one_and_two_devices():
    """``(two, one)``: every method's records, 3 seeds of each condition under SMALL on DST, on 2
    devices (each task's 6 rows as 3 + 3, each slice padded to 8: program.ROW_MULTIPLE) and on 1
    (6 rows padded to 8); as ``jobs.run`` bundles them, both run the suite's shared program
    (test_experiment2.GRID_METHODS, test_pinned_grid's), one executable for every slice."""
    import jax

    from test_experiment2 import GRID_METHODS, grid_lock

    if jax.local_device_count() < 2:
        pytest.skip("needs 2 host devices (a machine with 2 cores)")
    assert set(GRID_METHODS) >= set(immorl_jax.methods.names())
    js = [jobs.Job("dst", C.preset("default", method=m, condition=c, **SMALL), seeds=3, key=0)
          for m in GRID_METHODS for c in C.CONDITIONS]
    with grid_lock("dst"):  # on 2 devices too: the same executable
        two = {(r["method"], r["condition"]): r["records"] for r in jobs.run(js, devices=2)}
        one = {(r["method"], r["condition"]): r["records"] for r in jobs.run(js, devices=1)}
    return two, one


@pytest.mark.parametrize("method", immorl_jax.methods.names())
def test_two_devices_in_the_default_run(method, one_and_two_devices):
    # The cheap form of the --slow test above, in this process (conftest gives it one device per
    # core), bit for bit.
    import numpy as np

    two, one = one_and_two_devices
    for cond in C.CONDITIONS:
        a, b = two[method, cond], one[method, cond]
        for part in b:
            for field in b[part]:
                x, y = np.asarray(a[part][field], float), np.asarray(b[part][field], float)
                np.testing.assert_array_equal(x, y, err_msg=f"{cond} {part}.{field}")
