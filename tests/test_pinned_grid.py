"""Refactors keep the numbers: a small grid's per-seed results, pinned from the code before the
method-registry refactor (``tests/data/make_pinned_grid.py`` wrote ``pinned_grid.json`` with
that code, commit ca1e75b), must come out bit for bit: every env x method x condition, 3
seeds, on one device.

Compared: the per-seed metrics (sum of medians, hypervolume, expected utility and, for IM-MORL
and RM-MORL, prediction error), the per-preference medians, the test phase's mean vector
returns and a digest of every training and test record field. The budget is
test_experiment2's. ``jobs.run`` runs an env's methods as one bundle
(``program.bundle_program``), so the grid is pinned on the path studies take; null, added since,
runs in it too (the bundle is the suite's shared program, ``test_experiment2.GRID_METHODS``),
and the invariants test below reads the same bundle's runs.
"""

import hashlib
import json
import os

import pytest

from immorl_jax.experiments import config as C
from immorl_jax.experiments import jobs

PINNED = os.path.join(os.path.dirname(__file__), "data", "pinned_grid.json")
# Every method of the bundle (null and the peers too) and every record field, pinned at commit
# 89fe7b6 by tests/data/make_full_grid.py, before the test phase and OLS's and TLO's solver
# calls became segments of one S-QL engine (learners.engine). The peers' entries (mpmoql-ols,
# gpi-ls) moved once, on 2026-12-25, pinned again by the same script: their set's update became
# morl-baselines' LinearSupport.add_solution (docs/decisions.md, "the peers' set"), a change of
# their algorithm, not a refactor; every other entry is still 89fe7b6's.
FULL_GRID = os.path.join(os.path.dirname(__file__), "data", "full_grid.json")
SMALL = dict(
    n_episodes=200, episodes_per_proposal=25, warmup_proposals=2, predictor_fit_steps=20,
    predictor_steps_per_sample=2, explorer_updates_per_proposal=2, explorer_batch_size=4,
    episodes_per_weight=50, tlo_preferences=4, test_preferences=3, test_episodes_per_preference=100,
    eval_episodes=2,
    # The defaults of the code the grid was pinned with (issue 16 changed them: SPEC 3, 4, 7):
    # every choice it made is still an option, and keeps its numbers.
    layout="canonical", q_init="zeros", robustness_returns="raw", test_preference_draw="per-run",
)
METHODS = ("ols", "tlo", "im-morl", "rm-morl")  # the methods that existed when the grid was pinned
ISA_ROUNDED_METRICS = ("prediction_error",)  # see the comment in the test
# the predictor's numbers (IM-MORL, RM-MORL) and OLS's corner weights and their bounds (SAR)
ISA_ROUNDED_RECORDS = ("prediction", "error", "intrinsic_reward", "weight", "priority", "improvement")


def _digest(v) -> str:
    return hashlib.sha256(json.dumps(v).encode()).hexdigest()[:16]


@pytest.fixture(scope="module")
def pinned():
    with open(PINNED) as f:
        return json.load(f)


@pytest.mark.parametrize("env", ["dst", "rg", "sar"])
def test_the_grid_keeps_its_numbers_bit_for_bit(env, pinned):
    from test_experiment2 import GRID_METHODS, grid_lock

    # Every method (null too, whose numbers were not pinned) as jobs.run bundles them: the
    # suite's shared program of the env (test_experiment2.GRID_METHODS).
    assert GRID_METHODS[:len(METHODS)] == METHODS
    js = [jobs.Job(env, C.preset("default", method=m, condition=c, **SMALL), seeds=3, key=0)
          for m in GRID_METHODS for c in C.CONDITIONS]
    with grid_lock(env):
        results = jobs.run(js, devices=1)
    assert [(r["method"], r["condition"]) for r in results] == [(j.config.method, j.config.condition) for j in js]
    for r in results[:2 * len(METHODS)]:
        want = pinned[f"{env} {r['method']} {r['condition']}"]
        where = f"{env} {r['method']} {r['condition']}"
        # XLA:CPU compiles for the CPU it runs on, and two kinds of numbers round differently
        # from one instruction set to another (measured: HEAD before issue 16, on an AMD EPYC
        # without AVX-512, against the machine that pinned the grid): the reward predictor's
        # outputs (its sigmoid and exp; ~1e-7 relative) and OLS's 3-objective corner weights
        # (a linear solve; 1 ulp). Nothing downstream of them moved. Those are compared to
        # 1e-6 (metrics) or left out (record digests, ISA_ROUNDED_RECORDS); the rest bit for bit.
        for k, v in want["metrics"].items():
            if k in ISA_ROUNDED_METRICS:
                assert r["metrics"][k] == pytest.approx(v, rel=1e-6), (where, k)
            else:
                assert r["metrics"][k] == v, (where, k)
        assert r["per_preference_median"] == want["per_preference_median"], where
        assert r["records"]["test"]["vector_return"] == want["test_vector_return"], where
        for part in ("train", "test"):
            # the fields pinned (records added since, e.g. the zero-shot values, are new)
            pinned_fields = {f: h for f, h in want["records_sha256"][part].items() if f not in ISA_ROUNDED_RECORDS}
            got = {f: _digest(r["records"][part][f]) for f in pinned_fields}
            assert got == pinned_fields, (where, part)
    with open(FULL_GRID) as f:
        full = json.load(f)
    for r in results:
        where = f"{env} {r['method']} {r['condition']}"
        want = full[where]
        assert set(r["metrics"]) == set(want["metrics"]), where
        for k, v in want["metrics"].items():
            assert r["metrics"][k] == (pytest.approx(v, rel=1e-6) if k in ISA_ROUNDED_METRICS else v), (where, k)
        for part in ("train", "test"):
            assert set(r["records"][part]) == set(want["records_sha256"][part]), (where, part)
            pinned_fields = {f: h for f, h in want["records_sha256"][part].items() if f not in ISA_ROUNDED_RECORDS}
            got = {f: _digest(r["records"][part][f]) for f in pinned_fields}
            assert got == pinned_fields, (where, part)


# --- every env, every method: invariants of the runs (the same program as above) --------------

# SPEC 2's bounds by hand: (lo, hi) per objective; and the objects that move (25 %, rounded up).
BOUNDS = {"dst": ([-100.0, 0.0], [-1.0, 124.0]), "rg": ([0.0, -100.0], [2.0, 0.0]),
          "sar": ([0.0, -300.0, -60.0], [12.0, 0.0, -1.0])}
MOVED = {"dst": 3, "rg": 1, "sar": 6}  # ceil(0.25 x 10), ceil(0.25 x 4), ceil(0.25 x 24)
REGIONS = {2: 5, 3: 16}  # SPEC 4: the label tuples the simplex produces


@pytest.mark.parametrize("env_name", ["dst", "rg", "sar"])
def test_every_method_on_every_env_keeps_the_invariants(env_name):
    import moocore
    import numpy as np

    import immorl_jax
    from immorl_jax.experiments import protocol
    from test_experiment2 import SMALL as MECHANICS, grid_conditions

    env, params = immorl_jax.make(env_name)
    lo, hi = (np.asarray(b) for b in BOUNDS[env_name])
    m = lo.size
    assert MECHANICS == SMALL  # so bundled_conditions runs the program the bit-for-bit test compiled
    for method in METHODS:
        runs = grid_conditions(env_name, method, key=0)
        for cond in C.CONDITIONS:
            run = runs[cond]
            where = f"{env_name} {method} {cond}"
            t = run.test
            w = t.preference.astype(np.float64)
            np.testing.assert_allclose(w.sum(-1), 1.0, rtol=1e-6)
            # Every test episode's scalarized return within [w . lo, w . hi]; each preference's
            # mean vector return within the bounds; and the mean scalar return is w . that mean.
            r = t.scalar_return.astype(np.float64)
            assert np.all(r >= (w @ lo)[..., None] - 1e-3) and np.all(r <= (w @ hi)[..., None] + 1e-3), where
            assert np.all(t.vector_return >= lo - 1e-3) and np.all(t.vector_return <= hi + 1e-3), where
            # so is the zero-shot value of each start policy (its greedy rollouts)
            z = t.zero_shot.astype(np.float64)
            assert np.all(z >= w @ lo - 1e-3) and np.all(z <= w @ hi + 1e-3), where
            np.testing.assert_allclose(z, np.einsum("stm,stm->st", w, t.zero_shot_vector), rtol=1e-5, atol=1e-3,
                                       err_msg=where)
            np.testing.assert_allclose(r.mean(-1), np.einsum("stm,stm->st", w, t.vector_return), rtol=1e-5, atol=1e-3,
                                       err_msg=where)
            # The hypervolume the results carry is moocore's on the points scaled by hand.
            scores = protocol.score(t, env.objective_bounds(params), m)
            for s, pts in enumerate(t.vector_return.astype(np.float64)):
                scaled = np.clip((pts - lo) / (hi - lo), 0.0, 1.0)
                keep = np.all(scaled > 0, axis=1)
                hv = float(moocore.hypervolume(scaled[keep], ref=np.zeros(m), maximise=True)) if keep.any() else 0.0
                assert scores["hypervolume"][s] == pytest.approx(hv, rel=1e-9, abs=1e-12), where
            # Where each test preference started: a region of the bank or a filled slot of the
            # coverage set (or a fresh table, -1).
            if method in ("im-morl", "rm-morl"):
                assert np.all((t.source >= -1) & (t.source < REGIONS[m])), where
                tr = run.train
                wl, wh = tr.preference @ lo, tr.preference @ hi
                np.testing.assert_allclose(tr.target, np.clip((tr.scalar_return - wl) / (wh - wl), 0, 1),
                                           rtol=1e-5, atol=1e-6, err_msg=where)
            else:
                filled = np.take_along_axis(run.held.mask, np.maximum(t.source, 0), axis=1)
                assert np.all((t.source >= 0) & filled), where
            # The moves: one before each test preference (episodes 200, 300, 400), of 25 % of
            # the objects, in the non-stationary condition only.
            assert np.all(t.moved == (MOVED[env_name] if cond == "non-stationary" else 0)), where
