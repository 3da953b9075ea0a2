"""Jobs, sweeps, the results store, presets and ablations (experiments.jobs, .store, .reproduce,
.ablations).

Expected values: a sweep's rows must equal the runs made alone (the definition of a sweep), and
Table 4's runs must equal ``training.run_seeds``'s (what reproduce's docs promise); no number
here comes from the code under test alone.
"""

import copy
import csv
import dataclasses
import os

import jax
import numpy as np
import pytest

import immorl_jax
from immorl_jax.experiments import ablations, jobs, program, reproduce, store, training
from immorl_jax.experiments import config as C

# The budgets of test_experiment2.SMALL, so the in-session compile cache serves both.
TINY = dict(
    n_episodes=200, episodes_per_proposal=25, warmup_proposals=2, predictor_fit_steps=20,
    predictor_steps_per_sample=2, explorer_updates_per_proposal=2, explorer_batch_size=4,
    episodes_per_weight=50, tlo_preferences=4, test_preferences=3, test_episodes_per_preference=100,
    eval_episodes=2, layout="canonical", q_init="zeros", robustness_returns="raw", test_preference_draw="per-run",
)
ALPHAS = (0.1, 0.3, 0.5)


@pytest.fixture(scope="module")
def sweep():
    """A TLO sweep over alpha on DST (3 seeds each), counting how often the program is traced."""
    traces = []
    real = program.run_method

    def counting(*args):
        traces.append(args[-1].method)
        return real(*args)

    base = C.preset("default", method="tlo", **TINY)
    js = [jobs.Job("dst", base.replace(alpha=a), seeds=3, key=7, label=f"alpha={a}") for a in ALPHAS]
    from immorl_jax import program_cache

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(program, "run_method", counting)
        program.clear_cache()
        with program_cache.retracing():  # traced here, not read from disk
            results = jobs.run(js)
        n_traces = len(traces)
        alone = [jobs.run([j])[0] for j in js]
    program.clear_cache()
    return js, results, alone, n_traces


def test_a_sweep_of_traced_values_compiles_once(sweep):
    js, results, _, n_traces = sweep
    assert len(jobs.groups(js)) == 1
    assert n_traces == 1


def test_a_sweep_equals_its_settings_run_alone(sweep):
    _, results, alone, _ = sweep
    for r, a in zip(results, alone):
        assert r["metrics"] == a["metrics"]
        assert r["records"] == a["records"]
    # and the settings did differ: alpha changes the numbers
    assert results[0]["records"]["train"]["scalar_return"] != results[2]["records"]["train"]["scalar_return"]


def test_table4_runs_are_the_runs_of_experiment1():
    """reproduce takes Table 4 from Experiment 2's stationary IM-MORL runs: their training
    phase must be the very run training.run_seeds (experiment1's program) makes."""
    env, params = immorl_jax.make("dst")
    keys = jax.random.split(jax.random.key(7), 3)
    cfg = C.preset("default", method="im-morl", **TINY)
    _, exp1 = training.run_seeds(keys, env, params, cfg, devices=1)
    # Experiment 2's rows as jobs.run makes them (both conditions in one call; test_pinned_grid's
    # program); the stationary rows are Table 4's
    from test_experiment2 import SMALL, grid_conditions

    assert SMALL == TINY
    exp2 = grid_conditions("dst", "im-morl", key=7)["stationary"].train
    for f in dataclasses.fields(exp1):
        np.testing.assert_array_equal(np.asarray(getattr(exp1, f.name)), np.asarray(getattr(exp2, f.name)), err_msg=f.name)


def test_a_result_round_trips_through_its_files(sweep, tmp_path):
    _, results, _, _ = sweep
    path = store.save(str(tmp_path), results[0])
    assert store.load(path) == results[0]
    with open(path[:-5] + ".csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["seed"]) for r in rows] == [0, 1, 2]
    assert [float(r["hypervolume"]) for r in rows] == results[0]["metrics"]["hypervolume"]
    assert not [p for p in os.listdir(tmp_path / "runs") if ".tmp" in p]  # no temporary left behind


def test_finished_jobs_are_loaded_not_rerun(sweep, tmp_path, monkeypatch):
    js, results, _, _ = sweep
    for r in results[:2]:
        store.save(str(tmp_path), r)
    ran = []
    real = jobs.run_task
    monkeypatch.setattr(jobs, "run_task", lambda task: ran.append(task) or real(task))
    seen = []
    out = jobs.run(js, str(tmp_path), on_result=lambda j, r, reused: seen.append((j.label, reused)))
    assert [(p.config, p.first, p.stop) for t in ran for p in t.parts] == [(js[2].config, 0, js[2].seeds)]  # only the missing one ran
    assert seen == [("alpha=0.1", True), ("alpha=0.3", True), ("alpha=0.5", False)]
    assert out[:2] == results[:2] and out[2]["metrics"] == results[2]["metrics"]


def test_the_hash_follows_the_numbers_not_the_label():
    cfg = C.preset("quick")
    h = jobs.Job("dst", cfg).hash
    assert jobs.Job("deep-sea-treasure", cfg, label="x").hash == h  # alias and label: same run
    for other in (jobs.Job("rg", cfg), jobs.Job("dst", cfg, seeds=14), jobs.Job("dst", cfg, key=1),
                  jobs.Job("dst", cfg.replace(alpha=0.2)), jobs.Job("dst", cfg.replace(condition="non-stationary"))):
        assert other.hash != h


def test_presets_build_without_mutating_their_input():
    before = copy.deepcopy(C.PRESETS)
    for name in C.PRESETS:
        cfg = C.preset(name)
        for k, v in C.PRESETS[name].items():
            assert getattr(cfg, k) == v
        changed = C.preset(name, alpha=0.5, n_episodes=5000)
        assert changed.alpha == 0.5 and cfg.alpha == C.default("alpha")
        assert cfg.replace(epsilon=0.3) != cfg and cfg.epsilon == C.default("epsilon")
    assert C.PRESETS == before


@pytest.mark.parametrize("quick", [True, False])
@pytest.mark.parametrize("name", sorted(ablations.ABLATIONS))
def test_every_ablation_builds_its_variants(name, quick):
    ab = ablations.ABLATIONS[name]
    readers = C.methods_reading(ab.field)  # a method's own setting is swept on that method
    js = ablations.ablation_jobs(name, quick=quick, seeds=3, **({"method": readers[0]} if readers else {}))
    assert len({j.label for j in js}) == len(js) >= 2
    values = [getattr(j.config, ab.field) for j in js]
    assert len({repr(v) for v in values}) == len(js)  # each variant changes the field
    if ab.traced:
        assert len(jobs.groups(js)) == 1  # the whole sweep is one program


def test_an_ablation_of_another_methods_setting_is_refused():
    # peer-q-init sweeps the peers' own mpmoql_q_init: on IM-MORL both variants would be one run
    with pytest.raises(ValueError, match=r"mpmoql_q_init.*method='im-morl'.*one of mpmoql-ols, gpi-ls"):
        ablations.ablation_jobs("peer-q-init", method="im-morl")
    js = ablations.ablation_jobs("peer-q-init", method="gpi-ls", quick=True, seeds=2)
    assert [j.config.mpmoql_q_init for j in js] == ["zeros", "optimistic"] and len({j.hash for j in js}) == 2


def test_episodes_per_proposal_keeps_the_warm_up_share():
    js = ablations.ablation_jobs("episodes-per-proposal")  # default budget: 2,500 episodes, 20 x 25 warm-up
    warm = {j.config.episodes_per_proposal: j.config.warmup_proposals * j.config.episodes_per_proposal for j in js}
    assert warm == {5: 500, 25: 500, 50: 500, 100: 500}
    quick = ablations.ablation_jobs("episodes-per-proposal", quick=True)  # 250 episodes: 100 does not divide
    assert [j.config.episodes_per_proposal for j in quick] == [5, 25, 50]


def test_paper_jobs_cover_the_grid():
    js = reproduce.paper_jobs(quick=True)
    # every env x (OLS, TLO, IM-MORL, RM-MORL, null (the scores' reference), and today's peers
    # MPMOQL-OLS and GPI-LS) x condition
    assert len(js) == 3 * 7 * 2 and len({j.hash for j in js}) == len(js)
    assert {j.config.method for j in js} == {"ols", "tlo", "im-morl", "rm-morl", "null", "mpmoql-ols", "gpi-ls"}
    assert len(jobs.groups(js)) == 21  # both conditions of an (env, method) share a program


@pytest.mark.parametrize("call, field", [
    (lambda: ablations.ablation_jobs("robustnes"), "ablation"),
    (lambda: reproduce.paper_jobs(envs=["dsx"]), "env"),
    (lambda: reproduce.paper_jobs(methods=["moead"]), "method"),
    (lambda: reproduce.paper_jobs(conditions="stationary"), "conditions"),
    (lambda: jobs.Job("dst", C.preset("quick"), seeds=0), "seeds"),
    (lambda: jobs.Job("dst", C.preset("quick"), key=1.5), "key"),
    (lambda: jobs.run([]), "jobs"),
])
def test_bad_job_inputs_name_the_field(call, field):
    with pytest.raises(ValueError, match=field):
        call()


SHARDING_PROBE = """
import json, sys
import jax
import immorl_jax
from immorl_jax.experiments import jobs
from immorl_jax.experiments import config as C
assert jax.local_device_count() == 2, jax.local_device_count()
base = C.preset("default", method="tlo", **json.loads(sys.argv[1]))
# 9 seeds x 2 settings = 18 rows: on 2 devices a call of 16 rows, then one of 2 rows padded
# to 16, and 9 rows per job, not a multiple of the devices
sweep = [jobs.Job("dst", base.replace(alpha=a), seeds=9, key=3) for a in (0.1, 0.4)]
out = {d: [r["records"] for r in jobs.run(sweep, devices=d)] for d in (2, 1)}
print(json.dumps(out[2] == out[1]))
"""


def test_sharded_and_unsharded_runs_are_identical():
    """On 2 host devices (forced by XLA_FLAGS, in a fresh process) every per-seed record equals
    the 1-device run's, with chunked calls and a padded last call."""
    import json
    import subprocess
    import sys

    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    p = subprocess.run([sys.executable, "-c", SHARDING_PROBE, json.dumps(TINY)], capture_output=True,
                       text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip().splitlines()[-1] == "true"


def test_sweep_sets_one_field_and_checks_it():
    with pytest.raises(ValueError, match="sweep field"):
        jobs.sweep("dst", "alpah", [0.1])
    with pytest.raises(ValueError, match="values"):
        jobs.sweep("dst", "alpha", [])


def test_a_task_compiles_its_programs_only():
    """Putting a task's rows together (keys, broadcast params, numbers), cutting them into
    slices and scoring them with the oracle is done on the host: the programs compiled are
    the run's, the oracle's layouts and DPs, and the key split, none per array shape (before,
    a DST null group of ``reproduce --quick`` compiled 105 programs, 89 of them slices,
    broadcasts, joins and copies). 11 seeds, a row count no other test uses, so no small op of
    these shapes is in JAX's in-process caches already (emptying those caches would not do:
    the programs ``parallel.sharded`` holds would not compile again, and the env's would)."""
    from compiles import Compiled

    job = jobs.Job("dst", C.preset("default", method="null", **TINY), seeds=11, key=5)
    with Compiled() as compiled:
        jobs.run([job])
    program.clear_cache()
    # every program once (the run's, the oracle's three: the layouts, the optimum and the
    # random reference; the key split, the env's bounds), and
    # nothing that cuts, pads, broadcasts or joins arrays
    assert len(compiled.names) == len(set(compiled.names)), compiled.names
    assert not {"jit(dynamic_slice)", "jit(concatenate)", "jit(broadcast_in_dim)", "jit(reshape)"} & set(compiled.names)
    # the run's program once: traced and compiled (the cache off); or, the cache on (as here,
    # conftest), traced and exported as "one" and compiled from the stored program, "one_loaded"
    runs = [n for n in compiled.names if n in ("jit(one)", "jit(one_loaded)")]
    assert runs in (["jit(one)"], ["jit(one)", "jit(one_loaded)"], ["jit(one_loaded)"]), compiled.names


def test_the_next_programs_compile_ahead_once_each_and_change_no_number(sweep, monkeypatch):
    """``jobs.run`` traces and lowers the next groups' programs and compiles them in
    ``COMPILE_AHEAD`` threads while a group runs: each program is still compiled once, a later
    group's in one of those threads, and the results equal runs that compile each group at its
    turn (``COMPILE_AHEAD = 0``). The programs are those the sweep and the null task above
    compiled, so they load from the session's compile cache."""
    import threading

    js = [sweep[0][0], jobs.Job("dst", C.preset("default", method="null", **TINY), seeds=11, key=5)]
    threads = []
    real = jax.stages.Lowered.compile

    def spy(self, *args, **kwargs):
        threads.append(threading.current_thread().name)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(jax.stages.Lowered, "compile", spy)
    program.clear_cache()
    ahead = jobs.run(js)
    assert len(threads) == 2 and all(t.startswith("immorl-compile") for t in threads), threads
    monkeypatch.setattr(jobs, "COMPILE_AHEAD", 0)
    program.clear_cache()
    threads.clear()
    at_turn = jobs.run(js)
    assert threads == [threading.main_thread().name] * 2, threads
    program.clear_cache()
    for a, b in zip(ahead, at_turn):
        assert a["metrics"] == b["metrics"] and a["records"] == b["records"], a["method"]


def test_bundles_keep_a_methods_groups_together_first_fit_in_first_seen_order(monkeypatch):
    # By hand. Groups (env, method, rows): 0 DST OLS 3, 1 DST TLO 3, 2 DST OLS 3, 3 RG OLS 3,
    # 4 DST IM-MORL 3, 5 DST IM-MORL 3, 6 DST TLO 5, 7 DST null 7, 8 DST RM-MORL split into two
    # tasks (never bundled). BUNDLE = 5, rows within a factor 2: OLS [0, 2] opens a bundle,
    # TLO [1, 6] joins it (3 to 5 rows), IM-MORL [4, 5] would make it 6 and opens the next,
    # null's 7 rows are more than twice 3 and go alone, RG's group is of another env.
    def task(env, method, rows, n=1):
        part = jobs.Part(C.preset("quick", method=method), 0, rows, 0, rows)
        return [jobs.Task(env, (part,)) for _ in range(n)]

    all_tasks = [task("dst", "ols", 3), task("dst", "tlo", 3), task("dst", "ols", 3), task("rg", "ols", 3),
                 task("dst", "im-morl", 3), task("dst", "im-morl", 3), task("dst", "tlo", 5), task("dst", "null", 7),
                 task("dst", "rm-morl", 3, 2)]
    assert jobs.BUNDLE == 5 and jobs.BUNDLE_ROWS_RATIO == 2
    assert jobs._units(all_tasks) == [[0, 2, 1, 6], [3], [4, 5], [7], [8]]
    # BUNDLE = 2: TLO no longer fits beside OLS, nor null anywhere
    monkeypatch.setattr(jobs, "BUNDLE", 2)
    assert jobs._units(all_tasks) == [[0, 2], [1, 6], [3], [4, 5], [7], [8]]
    # a method's groups beyond BUNDLE are cut into bundles of BUNDLE
    assert jobs._units([task("dst", "ols", 3)] * 3) == [[0, 1], [2]]
    monkeypatch.setattr(jobs, "BUNDLE", 1)
    assert jobs._units(all_tasks) == [[g] for g in range(9)]


def test_a_bundle_is_one_program_with_each_groups_own_numbers(sweep, monkeypatch):
    """``jobs.run`` runs TLO's and null's groups (one env, 3 and 2 rows: null's padded to 3) as
    one compiled program (``program.bundle_program``), on every device; each job's results
    equal those of its group run alone, bit for bit (the sweep's TLO job ran alone above)."""
    js, _, alone, _ = sweep
    null = jobs.Job("dst", C.preset("default", method="null", **TINY), seeds=2, key=7)
    names = []
    real = jax.stages.Lowered.compile

    def spy(self, *args, **kwargs):
        names.append(self.as_text().split("\n", 1)[0])
        return real(self, *args, **kwargs)

    monkeypatch.setattr(jax.stages.Lowered, "compile", spy)
    program.clear_cache()
    bundled = jobs.run([js[0], null])
    assert len(names) == 1 and "jit_bundle" in names[0], names
    monkeypatch.setattr(jobs, "BUNDLE", 1)
    program.clear_cache()
    (null_alone,) = jobs.run([null])
    program.clear_cache()
    for got, want in zip(bundled, [alone[0], null_alone]):
        assert got["metrics"] == want["metrics"] and got["records"] == want["records"], got["method"]
        assert got["oracle"] == want["oracle"] and got["random"] == want["random"]
