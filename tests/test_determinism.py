"""Determinism: the same config and seed give bit-identical results in a fresh process, on 1 or
2 devices, and in a sweep or alone; every result file records its versions and config hash.

- A fresh Python process (its own XLA client, programs loaded from the compile cache or
  compiled again) writes RM-MORL's results in both conditions; they must equal, number for
  number, the results this process computes. The file carries the versions and the hash a
  ``Job`` gives.
- ``tests/test_jobs.py`` already shows, for TLO in the default suite, that a sweep equals its
  settings run alone and that 2 host devices give the 1-device numbers (chunked and padded
  calls included); the sharding and the sweep stacking are the same code for every method.
  Behind ``--slow`` the same two checks run for every method.

Expected values: the definition of determinism (equal to another run of the same thing); no
number comes from the code under test alone.
"""

import json
import os
import subprocess
import sys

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
jax.config.update("jax_compilation_cache_dir", os.environ["IMMORL_JAX_CACHE_DIR"])  # the session's (conftest)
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
print(json.dumps({"devices": two == one, "sweep": one == alone}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("method", C.METHODS)
def test_two_devices_and_a_sweep_change_no_number(method):
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    spec = {"method": method, "small": SMALL}
    p = subprocess.run([sys.executable, "-c", TWO_DEVICES, json.dumps(spec)], capture_output=True, text=True,
                       timeout=1200, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    assert json.loads(p.stdout.strip().splitlines()[-1]) == {"devices": True, "sweep": True}
