"""The committed full reproduction (docs/results, `immorl-jax reproduce --out docs/results`) says
what the README says of it. Reads the results files only (no JAX work).

- The oracle is never beaten: at every run and test preference, no method's start policy has
  a greedy value above the optimum of the layout it was measured on. DST is deterministic, so
  there to float rounding; RG and SAR are stochastic (attacks; death times) and a zero-shot value
  is the mean of 10 rollouts, so there a value may exceed the expectation by chance: each is
  allowed 4 standard errors of a 10-episode mean of returns spanning the preference's return
  bounds, and on average over all of them none may lie above.
- The region bank replaces stored policies in every env (SPEC 4: its ordering is at work).
- Every method of run i met the same test preferences, the one fixed set.
"""

import glob
import json
import os

import numpy as np
import pytest

RESULTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "results", "runs")


def _results():
    out = []
    for path in sorted(glob.glob(os.path.join(RESULTS, "*.json"))):
        with open(path) as f:
            out.append(json.load(f))
    return out


ALL_RUNS = _results()
# the grid at the paper's episode budget, and the comparison at equal experience (a step budget)
RUNS = [r for r in ALL_RUNS if r["config"].get("step_budget") is None]
EQUAL_RUNS = [r for r in ALL_RUNS if r["config"].get("step_budget") is not None]
pytestmark = pytest.mark.skipif(not RUNS, reason="no committed results in docs/results/runs")


def test_the_equal_experience_budgets_are_im_morls_steps_at_the_paper_budget():
    # each env's equal_steps (experiments.reproduce.equal_steps_budget): IM-MORL's mean learning
    # steps over the 15 stationary runs at 2,500 episodes, rounded to the nearest 100
    from immorl_jax.experiments import reproduce

    for env in ("dst", "rg", "sar"):
        n = reproduce.equal_steps_budget(env)
        [r] = [r for r in RUNS if (r["env"], r["method"], r["condition"]) == (env, "im-morl", "stationary")
               and r["config"].get("step_budget") is None]
        assert n == 100 * round(np.mean(r["env_steps"]["learning"]) / 100), env


def test_the_committed_grid_is_complete_and_current():
    from immorl_jax.experiments import store

    assert {r["schema"] for r in RUNS} == {store.SCHEMA}
    got = {(r["env"], r["method"], r["condition"]) for r in RUNS}
    want = {(e, m, c) for e in ("dst", "rg", "sar")
            for m in ("ols", "tlo", "im-morl", "rm-morl", "null", "mpmoql-ols", "gpi-ls")
            for c in ("stationary", "non-stationary")}
    # one file per configuration: a rerun whose config hash moved leaves no stale file beside it
    assert got == want and len(RUNS) == len(want)
    assert all(r["seeds"] == 15 and r["config"]["n_episodes"] == 2500 for r in RUNS)


def test_the_comparison_at_equal_experience_used_exactly_its_steps():
    # every learning method, stationary, at its env's equal_steps; the peers also with epsilon
    # decayed from 1 (experiments.reproduce.equal_experience_jobs)
    from immorl_jax.experiments import reproduce

    got = sorted((r["env"], r["method"], r["label"]) for r in EQUAL_RUNS)
    want = sorted((j.env, j.config.method, j.label) for j in reproduce.equal_experience_jobs())
    assert got == want and len(EQUAL_RUNS) == len(want) == 24
    for r in EQUAL_RUNS:
        n = reproduce.equal_steps_budget(r["env"])
        assert r["condition"] == "stationary" and r["config"]["step_budget"] == n
        assert r["env_steps"]["learning"] == [n] * 15, (r["env"], r["method"], r["label"])
        # the steps finished fewer episodes than steps (each episode one step or more)
        assert all(0 < e <= n for e in r["episodes"]["learning"])


@pytest.mark.parametrize("env", ["dst", "rg", "sar"])
def test_no_start_policy_beats_the_oracle(env):
    excess = []
    for r in (r for r in ALL_RUNS if r["env"] == env):
        zero = np.asarray(r["per_preference_zero_shot"], float)
        best = np.asarray(r["oracle"]["zero_shot"], float)
        w = np.asarray(r["test_preferences"], float)
        lo, hi = (np.asarray(b, float) for b in r["objective_bounds"])
        span = w @ hi - w @ lo  # (T,) the range of a scalarized return at each preference
        if env == "dst":
            assert np.all(zero <= best + 1e-3), r["method"]
        else:
            se = span / np.sqrt(r["config"]["eval_episodes"])
            assert np.all(zero <= best + 4 * se), r["method"]
        excess.append(zero - best)
    assert np.mean(np.concatenate([e.ravel() for e in excess])) <= 0.0


@pytest.mark.parametrize("env", ["dst", "rg", "sar"])
def test_the_worlds_keep_a_trade_off_at_the_test_preferences(env):
    """SPEC 2: in at least 14 of the 15 stationary runs on random layouts the oracle is not
    linear in w at the 10 test preferences, so no one value vector is optimal at all of them.
    The check: fit oracle(w) ~ w . v by least squares per run; linear means every residual is
    under 1e-3 of the preference's return range. And every run's layout has at least 2 exact
    coverage-set points (``result["coverage_set"]``)."""
    for r in (r for r in RUNS if r["env"] == env and r["condition"] == "stationary"):
        assert r["config"]["layout"] == "random"
        w = np.asarray(r["test_preferences"], float)
        lo, hi = (np.asarray(b, float) for b in r["objective_bounds"])
        span = w @ hi - w @ lo
        best = np.asarray(r["oracle"]["zero_shot"], float)
        linear = 0
        for row in best:
            v, *_ = np.linalg.lstsq(w, row, rcond=None)
            linear += int(np.all(np.abs(w @ v - row) < 1e-3 * span))
        assert linear <= 1, (r["method"], linear)
        assert all(len(c) >= 2 for c in r["coverage_set"]), r["method"]


def test_the_random_walk_scores_0_and_the_oracle_1():
    """SPEC 7's reference points on the committed runs: null's zero-shot policy is the random walk
    (a fresh table's greedy ties), so its zero-shot IQM lies within 0.05 of 0 in every env and
    condition; the oracle's own values score exactly 1."""
    from immorl_jax import aggregate
    from immorl_jax.experiments import compare

    for r in (r for r in RUNS if r["method"] == "null"):
        cells = compare.cell_scores(r, "zero_shot")
        assert abs(aggregate.iqm(cells)) <= 0.05, (r["env"], r["condition"], aggregate.iqm(cells))
        oracle = dict(r, per_preference_zero_shot=r["oracle"]["zero_shot"])
        np.testing.assert_allclose(compare.cell_scores(oracle, "zero_shot"), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("env", ["dst", "rg", "sar"])
def test_the_bank_replaces_policies_in_every_env(env):
    for r in RUNS:
        if r["env"] == env and r["method"] in ("im-morl", "rm-morl"):
            assert np.mean(r["bank_replacements"]) > 0, (r["method"], r["condition"])


def test_every_method_met_the_one_fixed_set_of_test_preferences():
    from immorl_jax.experiments import protocol

    for r in RUNS:
        cfg = r["config"]
        assert cfg["test_preference_draw"] == "fixed"
        m = len(r["objective_names"])
        want = protocol.fixed_test_preferences(m, cfg["test_preferences"], cfg["test_preference_seed"])
        np.testing.assert_array_equal(np.asarray(r["test_preferences"], np.float32), want)


def test_every_result_records_the_experience_its_budget_says():
    # by hand from the defaults: 2,500 episodes; OLS 250 per solver call plus 10 greedy
    # rollouts per call, and it stops when its queue empties; TLO 10 x 250 plus 10 x 10
    for r in RUNS:
        used, cfg = r["episodes"], r["config"]
        if r["method"] in ("im-morl", "rm-morl"):
            assert used["learning"] == [2500] * 15 and used["evaluation"] == [0] * 15
        elif r["method"] == "ols":
            assert used["learning"] == [250 * c for c in r["solver_calls"]]
            assert used["evaluation"] == [10 * c for c in r["solver_calls"]]
        elif r["method"] == "tlo":
            assert used["learning"] == [2500] * 15 and used["evaluation"] == [100] * 15
        elif r["method"] in ("mpmoql-ols", "gpi-ls"):
            # every one of the 10 calls trains (a corner, or a random weight once none is left):
            # 10 x 250, and 10 rollouts of each policy, plus GPI-LS's 10 at each corner it measured
            assert used["learning"] == [2500] * 15
            corners = r["selection_evaluated"]
            assert used["evaluation"] == [100 + 10 * c for c in corners]
            assert (r["method"] == "gpi-ls") == all(c > 0 for c in corners)
        else:
            assert used["learning"] == [0] * 15, r["method"]
        # each episode is 1 to max_steps (100) steps long
        steps = r["env_steps"]
        for k in ("learning", "evaluation"):
            assert all(u <= s <= 100 * u for u, s in zip(used[k], steps[k])), (r["method"], k)


# --- the robustness study (docs/results/robustness, `immorl-jax robustness`) -------------------

STUDY = os.path.join(os.path.dirname(RESULTS), "robustness")


@pytest.fixture(scope="module")
def study():
    from immorl_jax.experiments import robustness, store

    if not os.path.isdir(os.path.join(STUDY, "runs")):
        pytest.skip("no committed robustness study")
    jobs_ = store.read_manifest(STUDY)["studies"][robustness.STUDY]["jobs"]
    results = []
    for j in jobs_:
        path = store.find(STUDY, j["hash"])
        assert path, f"{j['env']} {j['method']} {j['condition']} [{j['label']}] is missing"
        results.append({**store.load(path), "label": j["label"]})
    return results


def test_the_committed_study_is_the_whole_grid_and_its_verdicts_come_from_its_runs(study):
    from immorl_jax.experiments import robustness

    assert {r["label"] for r in study} == {s.name for s in robustness.settings()}
    assert len(study) == len(robustness.settings()) * 3 * 5 * 2
    with open(os.path.join(STUDY, robustness.SUMMARY)) as f:
        committed = json.load(f)
    # recomputed by the current code from the committed runs (NaN, a t-test of equal runs, as equal)
    again = json.loads(json.dumps(robustness.summary(study)))
    assert json.dumps(again, sort_keys=True) == json.dumps(committed, sort_keys=True)


def test_the_paper_budget_gives_im_morl_nine_times_the_experience(study):
    for r in study:
        if r["label"] != "paper-budget":
            continue
        used = r["episodes"]["learning"]
        if r["method"] in ("im-morl", "rm-morl"):
            assert used == [22500] * 15  # (200 + 25) proposals x 100 episodes
        elif r["method"] in ("ols", "tlo"):
            assert used == [2500] * 15  # OLS refines its corners with what its queue leaves


def test_the_paired_verdicts_agree_with_the_intervals_beside_them():
    # SPEC 7: the verdicts test the run score (the ratio of sums over a run's preferences). The
    # report prints beside each verdict the cells' IQM and P(X > Y) with its 95 % interval; a
    # verdict that contradicts both, or P's whole interval, says the score tested is not the one
    # the intervals describe (as the mean of cells was: 14 of 135 decisive verdicts contradicted
    # both, 5 stood against P's interval). Allowed: one mild disagreement, none against P.
    from immorl_jax.experiments import claims, compare

    checks = []
    for env in ("dst", "rg", "sar"):
        for condition in ("stationary", "non-stationary"):
            results = {r["method"]: r for r in RUNS if r["env"] == env and r["condition"] == condition}
            summary = compare.score_summary(results)  # the report's intervals: same reps and seed
            checks += [dict(c, env=env, condition=condition) for c in claims.verdict_agreement(results, summary)]
    assert len(checks) > 50  # decisive verdicts exist to check
    both = [c for c in checks if c["contradicts_both"]]
    against = [c for c in checks if c["against_interval"]]
    assert len(both) <= 1, both
    assert not against, against
