"""The paper-budget preset's accounting, the claims' verdicts, and the robustness study.

Expected values are by hand: the episodes a budget buys (arithmetic on the config), and the
verdicts of hand-made results whose outcome the data decide (a difference far outside the
noise, or none at all).
"""

import json
import os

import numpy as np
import pytest

from immorl_jax import methods
from immorl_jax.experiments import claims, jobs, robustness, store
from immorl_jax.experiments import config as C

from test_experiment2 import SMALL, both_conditions, grid_conditions


# --- the budget: what each method really used ------------------------------------------------


def _experience(method, run, **changes):
    cfg = C.preset("default", method=method, **{**SMALL, **changes})
    return methods.get(method).experience(cfg.static, run.train)


def test_a_warmup_outside_the_budget_comes_before_the_clock():
    # SMALL: 200 episodes of 25 per proposal, 2 warm-up proposals. Outside the budget the run
    # makes 2 + 200 / 25 = 10 proposals, 250 episodes, by hand.
    runs = both_conditions("dst", "im-morl", key=0, warmup_budget="outside")
    null = grid_conditions("dst", "null", key=0)
    for cond, run in runs.items():
        tr = run.train
        assert tr.warmup.shape == (3, 10) and np.all(tr.warmup[:, :2]) and not np.any(tr.warmup[:, 2:])
        used = _experience("im-morl", run, warmup_budget="outside")
        assert used["learning"].tolist() == [250] * 3 and used["evaluation"].tolist() == [0] * 3
        # The clock starts after the warm-up: no object moves during it, and the one move
        # point of the 200 training episodes (before episode 100) falls in proposal 2 + 4 = 6.
        moves = tr.moved if cond == "non-stationary" else np.zeros_like(tr.moved)
        want = np.zeros((3, 10), int)
        if cond == "non-stationary":
            want[:, 6] = 1  # ceil(0.25 x 10 treasures) = 3 objects move; count moves, not objects
        assert ((moves > 0).astype(int) == want).all(), cond
        # so the test phase meets the very layouts of the runs' other methods
        np.testing.assert_array_equal(run.test.layout, null[cond].test.layout)
        np.testing.assert_array_equal(run.test.moved, null[cond].test.moved)


def test_inside_the_budget_the_warmup_takes_its_proposals():
    run = grid_conditions("dst", "rm-morl", key=0)["stationary"]
    assert run.train.warmup.shape == (3, 8)  # 200 / 25, the warm-up's 2 among them
    assert _experience("rm-morl", run)["learning"].tolist() == [200] * 3


def test_ols_refine_spends_the_budget_its_queue_leaves_and_stop_does_not():
    # 200 / 50 = 4 solver calls of 50 episodes, 2 greedy rollouts each (SMALL).
    stop = grid_conditions("dst", "ols", key=0)["stationary"]
    refine = grid_conditions("dst", "ols", key=0, ols_remainder="refine")["stationary"]
    calls = stop.train.active.sum(-1)
    assert np.all(calls >= 2)  # the two extrema at least
    assert _experience("ols", stop)["learning"].tolist() == (calls * 50).tolist()
    assert _experience("ols", stop)["evaluation"].tolist() == (calls * 2).tolist()
    used = _experience("ols", refine, ols_remainder="refine")
    assert used["learning"].tolist() == [200] * 3 and used["evaluation"].tolist() == [8] * 3
    tr = refine.train
    assert np.all(tr.active | tr.refine) and not np.any(tr.active & tr.refine)
    # the refine calls re-solve the solved weights in turn, in the order they were solved
    for s in range(3):
        solved = tr.weight[s][tr.active[s]]
        redo = tr.weight[s][tr.refine[s]]
        np.testing.assert_array_equal(redo, solved[np.arange(len(redo)) % len(solved)])
    # OLS's own calls are the same either way: the choice is the remainder's only
    np.testing.assert_array_equal(tr.active, stop.train.active)
    np.testing.assert_array_equal(tr.weight[tr.active], stop.train.weight[stop.train.active])


def test_tlo_and_null_use_what_their_budget_says():
    tlo = grid_conditions("dst", "tlo", key=0)["stationary"]
    assert _experience("tlo", tlo) == {"learning": pytest.approx([200] * 3), "evaluation": pytest.approx([8] * 3)}
    null = grid_conditions("dst", "null", key=0)["stationary"]
    assert _experience("null", null)["learning"].tolist() == [0] * 3


def test_the_paper_budget_preset_gives_im_morl_nine_times_the_baselines_experience():
    # by hand: (200 warm-up + 2,500 / 100) proposals x 100 episodes = 22,500; OLS 2,500
    cfg = C.preset("paper-budget")
    assert (cfg.warmup_proposals + cfg.n_proposals) * cfg.episodes_per_proposal == 22500
    assert cfg.n_episodes // cfg.episodes_per_weight * cfg.episodes_per_weight == 2500


# --- traced choices: one program for the settings that differ only in them --------------------


def test_settings_that_differ_in_a_traced_choice_share_one_program():
    base = C.preset("default", method="im-morl", **SMALL)
    for field, value in (("q_init", "optimistic"), ("test_preference_draw", "fixed"), ("robustness_returns", "scaled")):
        a = jobs.Job("dst", base, seeds=3)
        b = jobs.Job("dst", base.replace(**{field: value}), seeds=3)
        assert a.program_key() == b.program_key() and a.hash != b.hash, field
    ols = C.preset("default", method="ols", **SMALL)
    assert jobs.Job("dst", ols).program_key() == jobs.Job("dst", ols.replace(ols_remainder="refine")).program_key()
    # a shape (episodes per proposal) or the layout still makes a program of its own
    assert jobs.Job("dst", base).program_key() != jobs.Job("dst", base.replace(layout="random")).program_key()
    # the full study: 2 programs for OLS, TLO and null per env (the two layouts), 7 for each of
    # IM-MORL and RM-MORL (default, canonical, warm-up outside, 100 episodes per proposal;
    # paper-budget, canonical, 25 episodes per proposal), counted by hand: 3 x (6 + 14) = 60;
    # and the vector tables (q_kind, a static field): one more for OLS, TLO and null (their
    # bases share a program) and two for each of IM-MORL and RM-MORL, and TLO's tlo_test_rule
    # one: 3 x (60 / 3 + 3 + 4 + 1) = 84; and GPI over the bank (bank_start=gpi, a static
    # field): one more for each of IM-MORL and RM-MORL in each base (the others share
    # q_kind=vector's runs): 84 + 3 x 4 = 96
    assert len(jobs.groups(list({j.hash: j for j in robustness.study_jobs()}.values()))) == 96


# --- the claims' verdicts on hand-made results -----------------------------------------------


def _result(env, method, condition, metric_values, label="s"):
    return {"env": env, "method": method, "condition": condition, "seeds": len(next(iter(metric_values.values()))),
            "key": 0, "test_preferences": [[0.5, 0.5]], "oracle": None, "label": label,
            "metrics": {k: list(map(float, v)) for k, v in metric_values.items()},
            "config": {"n_episodes": 2500, "test_preferences": 1, "test_episodes_per_preference": 250},
            "versions": {"immorl_jax": "test"}}


RNG = np.random.default_rng(0)
NOISE = RNG.normal(0.0, 1.0, 15)  # one noise per run, shared by every method: a paired design


def _runs(prediction_error_gap, env="dst", label="s"):
    """IM-MORL's prediction error ``gap`` above RM-MORL's on every run (negative: below)."""
    rm = 30.0 + NOISE + RNG.normal(0.0, 0.1, 15)
    im = rm + prediction_error_gap + RNG.normal(0.0, 0.1, 15)
    return [_result(env, "im-morl", "stationary", {"prediction_error": im}, label),
            _result(env, "rm-morl", "stationary", {"prediction_error": rm}, label)]


def test_a_claim_holds_fails_or_holds_in_part_as_the_data_decide():
    # Table 4 needs "better" (a lower error; margin 5 points): a gap of -10 +- 0.14 is "better",
    # +10 "worse", 0 "equivalent" (its 90 % interval, +-0.1 or so, inside +-5)
    t4 = claims.BY_NAME["table-4"]
    as_runs = lambda rs: {(r["env"], r["method"], r["condition"]): r for r in rs}  # noqa: E731
    j = claims.judge(t4, as_runs(_runs(-10.0)), "dst")
    assert (j.verdict, j.holds) == ("better", True)  # 10 points below: holds
    j = claims.judge(t4, as_runs(_runs(+10.0)), "dst")
    assert (j.verdict, j.holds) == ("worse", False)
    assert j.decisive == "rm-morl" and j.effect["mean_difference"] == pytest.approx(10.0, abs=0.2)
    j = claims.judge(t4, as_runs(_runs(0.0)), "dst")
    assert (j.verdict, j.holds) == ("equivalent", False)  # no difference: not below
    # a run missing: not testable
    assert claims.judge(t4, as_runs(_runs(-10.0)[:1]), "dst") is None
    # across settings and envs: holds in every setting, fails in every, holds in part, with
    # each setting's word counted
    results = (_runs(-10, "sar", "a") + _runs(-10, "sar", "b")  # SAR: holds in both settings
               + _runs(+10, "dst", "a") + _runs(+10, "dst", "b")  # DST: fails in both
               + _runs(-10, "rg", "a") + _runs(+10, "rg", "b"))  # RG: holds under a only
    judged = robustness.judge_all(results)["table-4"]
    text = robustness.verdict(judged)
    assert "SAR: holds in every setting (2: better 2)" in text
    assert "DST: fails in every setting (2: worse 2)" in text
    assert "RG: holds only under `a` (1 of 2: better 1, worse 1)" in text
    # a claim whose runs are missing everywhere (no baseline runs here)
    assert "not testable" in robustness.verdict(robustness.judge_all(results)["table-5"])


def test_the_report_has_a_table_per_claim_and_the_heatmap(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from immorl_jax import report
    from immorl_jax.metrics import VERDICTS

    results = _runs(-10, "dst", "default") + _runs(+10, "dst", "default: q_init=zeros")
    out = str(tmp_path)
    fake_jobs = []
    for r in results:  # saved as a study would save them, under a hash of their own
        r = {**r, "hash": f"{len(fake_jobs):012x}", "schema": store.SCHEMA, "std": {}, "mean": {}}
        store.save(out, r)
        fake_jobs.append({"hash": r["hash"], "env": r["env"], "method": r["method"], "condition": r["condition"],
                          "label": r["label"]})
    manifest = store.read_manifest(out)
    manifest["studies"][robustness.STUDY] = {"options": {}, "jobs": fake_jobs}
    store.write_json(os.path.join(out, store.MANIFEST), manifest)
    drawn = {}
    real_save = report.figures._save

    def keep(fig, path):  # the heatmap's cells and legend, as drawn
        ax = fig.axes[0]
        drawn[os.path.basename(path)] = (ax.images[0].get_array(), [t.get_text() for t in ax.get_legend().get_texts()],
                                         [t.get_text() for t in ax.get_xticklabels()])
        return real_save(fig, path)

    monkeypatch.setattr(report.figures, "_save", keep)
    with open(report.render(out), encoding="utf-8") as f:
        text = f.read()
    assert "## Robustness" in text and text.count("| `default") == 2 * len(claims.CLAIMS)
    assert "DST: holds only under `default` (1 of 2: better 1, worse 1)" in text  # table-4's verdict
    assert "| `default` | better, **holds**: -" in text and "| `default: q_init=zeros` | worse, fails: " in text
    assert "**table-4** (margin ±5 percentage points)" in text
    assert os.path.getsize(os.path.join(out, "figures", "robustness.png")) > 1000
    with open(os.path.join(out, robustness.SUMMARY), encoding="utf-8") as f:
        data = json.load(f)
    cells = {c["setting"]: c for c in data["claims"][0]["cells"]}
    assert cells["default"]["verdict"] == "better" and cells["default"]["holds"]
    assert cells["default"]["against"] == "rm-morl" and cells["default"]["mean_difference"] < -9
    assert cells["default: q_init=zeros"]["verdict"] == "worse" and not cells["default: q_init=zeros"]["holds"]
    assert all(c["verdict"] is None and c["holds"] is None for c in data["claims"][2]["cells"])  # table-5: no baselines
    # the heatmap: one colour index per word (metrics.VERDICTS' order), masked where missing
    grid, legend, columns = drawn["robustness.png"]
    j = columns.index("table-4 · DST")
    assert grid[0, j] == VERDICTS.index("better") and grid[1, j] == VERDICTS.index("worse")
    assert grid.mask[:, columns.index("table-5 · DST")].all()
    assert legend[:4] == list(VERDICTS) and "not testable" in legend[4]


# --- the study: its settings, and a rerun that resumes -----------------------------------------


def test_the_settings_vary_one_decision_at_a_time():
    names = [s.name for s in robustness.settings()]
    assert names[0] == "default" and "paper-budget" in names
    assert "default: epsilon=0.05" in names and "default: epsilon=0.1" not in names  # the base's own value
    assert "paper-budget: warmup_budget=inside" in names and "paper-budget: predictor_lr=0.001" in names
    assert len(names) == 2 * (1 + 13)  # each base and 1 + 1 + 1 + 1 + 1 + 1 + 2 + 1 + 1 + 1 + 1 + 1 variants
    # GPI at the bank brings its vector tables: the methods without a bank run q_kind=vector's runs
    study = robustness.study_jobs(envs=["dst"], methods=["ols", "null", "im-morl"], bases=["default"],
                                  decisions=["q_kind", "bank_start"], conditions=["stationary"])
    run = {(j.label, j.config.method): j for j in study}
    gpi, vector = "default: bank_start=gpi", "default: q_kind=vector"
    assert (run[gpi, "im-morl"].config.bank_start, run[gpi, "im-morl"].config.q_kind) == ("gpi", "vector")
    assert run[gpi, "im-morl"].hash != run[vector, "im-morl"].hash
    assert all(run[gpi, m].hash == run[vector, m].hash for m in ("ols", "null"))
    # a warm-up moved inside the paper's budget becomes the paper preset's 5 of 25 proposals
    inside = robustness.vary(C.preset("paper-budget"), "warmup_budget", "inside")
    assert (inside.warmup_proposals, inside.n_proposals) == (5, 25)
    # fewer episodes per proposal keep an inside warm-up's share of the budget (500 episodes)
    short = robustness.vary(C.preset("default"), "episodes_per_proposal", 100)
    assert short.warmup_proposals * 100 == 20 * 25
    with pytest.raises(ValueError, match="epsilon is what the study varies"):
        robustness.study_jobs(epsilon=0.3)
    with pytest.raises(ValueError, match="decision"):
        robustness.study_jobs(decisions=["alpha"])


def test_an_interrupted_study_resumes_without_rerunning_finished_settings(tmp_path):
    from immorl_jax import report

    out = str(tmp_path / "study")
    # a tiny study: DST, the default base, the epsilon decision (one program per method: the
    # settings differ in a traced number), two cheap methods, SMALL's budgets
    budget = {k: v for k, v in SMALL.items() if k not in robustness.FIELDS}
    study = robustness.study_jobs(envs=["dst"], methods=["null", "tlo"], bases=["default"],
                                  decisions=["epsilon"], seeds=3, **budget)
    assert sorted({j.label for j in study}) == ["default", "default: epsilon=0.05", "default: epsilon=0.2"]
    store.record_study(out, robustness.STUDY, study, {})
    # "interrupted" once the null method's program had returned: its three settings are saved
    first = [j for j in study if j.config.method == "null"]
    jobs.run(first, out, devices=1)
    saved = {p: os.path.getmtime(os.path.join(store.runs_dir(out), p)) for p in os.listdir(store.runs_dir(out))}
    assert len(saved) == 2 * len(first)  # a JSON and a CSV each
    told = []
    jobs.run(study, out, devices=1, on_result=lambda j, r, reused: told.append((j.label, j.config.method, reused)))
    assert sorted(t for t in told if t[2]) == sorted((j.label, "null", True) for j in first)
    assert sorted(t for t in told if not t[2]) == sorted((j.label, "tlo", False) for j in study if j not in first)
    # the saved files were not written again
    assert all(os.path.getmtime(os.path.join(store.runs_dir(out), p)) == t for p, t in saved.items())
    text = open(report.render(out, draw=False)).read()
    assert "`default: epsilon=0.2`" in text and "not run yet" not in text


def test_the_command_line_refuses_what_the_study_varies(capsys):
    from immorl_jax import cli

    with pytest.raises(SystemExit) as info:
        cli.main(["robustness", "--set", "epsilon=0.3"])
    assert info.value.code == 2 and "epsilon is what the study varies" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["robustness", "--decisions", "alpha"])
    assert "invalid choice: 'alpha'" in capsys.readouterr().err


@pytest.mark.slow
def test_the_command_runs_a_tiny_study_end_to_end(tmp_path):
    from immorl_jax import cli

    out = str(tmp_path / "study")
    budget = [f"{k}={v}" for k, v in SMALL.items() if k not in robustness.FIELDS]
    args = ["robustness", "--envs", "dst", "--bases", "default", "--decisions", "q_init", "--seeds", "3",
            "--out", out, "--quiet", "--devices", "1", "--no-compile-cache", "--set", *budget]
    assert cli.main(args) == 0
    text = open(os.path.join(out, "report.md")).read()
    assert text.count("| `default: q_init=zeros` |") == len(claims.CLAIMS)
    assert os.path.exists(os.path.join(out, "figures", "robustness.png"))


def test_the_study_leaves_the_peers_out_unless_named():
    # no claim reads a peer's runs (methods.base.PEER): by default the study runs the paper's
    # methods and the reference; named, a peer runs like any method
    default = {j.config.method for j in robustness.study_jobs(envs=["dst"], bases=["default"], decisions=["q_init"])}
    assert default == {"ols", "tlo", "im-morl", "rm-morl", "null"}
    named = robustness.study_jobs(envs=["dst"], methods=["gpi-ls"], bases=["default"], decisions=["q_init"])
    assert {j.config.method for j in named} == {"gpi-ls"}
