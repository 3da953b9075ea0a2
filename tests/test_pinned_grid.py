"""Refactors keep the numbers: a small grid's per-seed results, pinned from the code before the
method-registry refactor (``tests/data/make_pinned_grid.py`` wrote ``pinned_grid.json`` with
that code, commit ca1e75b), must come out bit for bit: every env x method x condition, 3
seeds, on one device.

Compared: the per-seed metrics (sum of medians, hypervolume, expected utility and, for IM-MORL
and RM-MORL, prediction error), the per-preference medians, the test phase's mean vector
returns and a digest of every training and test record field. The budget is
test_experiment2's, so its DST programs are the session cache's.
"""

import hashlib
import json
import os

import pytest

from immorl_jax.experiments import config as C
from immorl_jax.experiments import jobs

PINNED = os.path.join(os.path.dirname(__file__), "data", "pinned_grid.json")
SMALL = dict(
    n_episodes=200, episodes_per_proposal=25, warmup_proposals=2, predictor_fit_steps=20,
    predictor_steps_per_sample=2, explorer_updates_per_proposal=2, explorer_batch_size=4,
    episodes_per_weight=50, tlo_preferences=4, test_preferences=3, test_episodes_per_preference=100,
    eval_episodes=2,
)
METHODS = ("ols", "tlo", "im-morl", "rm-morl")  # the methods that existed when the grid was pinned


def _digest(v) -> str:
    return hashlib.sha256(json.dumps(v).encode()).hexdigest()[:16]


@pytest.fixture(scope="module")
def pinned():
    with open(PINNED) as f:
        return json.load(f)


@pytest.mark.parametrize("env", ["dst", "rg", "sar"])
def test_the_grid_keeps_its_numbers_bit_for_bit(env, pinned):
    js = [jobs.Job(env, C.preset("default", method=m, condition=c, **SMALL), seeds=3, key=0)
          for m in METHODS for c in C.CONDITIONS]
    for r in jobs.run(js, devices=1):
        want = pinned[f"{env} {r['method']} {r['condition']}"]
        where = f"{env} {r['method']} {r['condition']}"
        assert r["metrics"] == want["metrics"], where
        assert r["per_preference_median"] == want["per_preference_median"], where
        assert r["records"]["test"]["vector_return"] == want["test_vector_return"], where
        for part in ("train", "test"):
            got = {f: _digest(v) for f, v in r["records"][part].items()}
            assert got == want["records_sha256"][part], (where, part)
