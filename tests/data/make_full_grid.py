"""Pins the bundled small grid's per-seed numbers, every method and every record field.

Run with the code to pin, from the checkout's root (``PYTHONPATH=.:tests python
tests/data/make_full_grid.py OUT``: the test modules it reads its grid from are on the path); it
wrote ``full_grid.json`` at commit 89fe7b6, before the test phase's rollouts became segments
of one engine (``learners.engine``). ``tests/test_pinned_grid.py`` reads it.
"""
import hashlib
import json
import sys

import immorl_jax
from immorl_jax.experiments import config as C
from immorl_jax.experiments import jobs

from test_pinned_grid import SMALL  # noqa: E402
from test_experiment2 import GRID_METHODS  # noqa: E402

immorl_jax.use_host_devices()
out = {}
for env in ("dst", "rg", "sar"):
    js = [jobs.Job(env, C.preset("default", method=m, condition=c, **SMALL), seeds=3, key=0)
          for m in GRID_METHODS for c in C.CONDITIONS]
    for r in jobs.run(js, devices=1):
        digest = {part: {f: hashlib.sha256(json.dumps(v).encode()).hexdigest()[:16] for f, v in r["records"][part].items()}
                  for part in ("train", "test")}
        out[f"{env} {r['method']} {r['condition']}"] = {"metrics": r["metrics"], "records_sha256": digest}
json.dump(out, open(sys.argv[1], "w"), indent=1, sort_keys=True)
