"""The method registry (``immorl_jax.methods``): one module and one ``register`` call make a
method, and every layer above it (config, jobs, the report) picks it up.

- the registry's names, order, lookups and refusals;
- outside packages' methods through the ``immorl_jax.methods`` entry-point group;
- a throwaway method defined in this file runs through ``jobs.run`` and appears in the
  report's tables and figures;
- the null method trains nothing, starts every test preference from a fresh table, and meets
  the same layouts as the other methods of its run;
- a method's program depends on its own fields only (a trace counter);
- the env's bounds follow a reward changed in params, through every consumer.

Expected values are worked by hand in each test.
"""

import dataclasses
import importlib.metadata
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax import methods
from immorl_jax.experiments import config as C
from immorl_jax.experiments import jobs, program, store
from immorl_jax.learners import nonstationary, sql
from immorl_jax.learners import tlo as tlo_learner
from immorl_jax.methods.base import OTHER, Method, NoNumbers, Trained
from immorl_jax.settings import setting

from test_experiment2 import SMALL, both_conditions, grid_conditions

# ----------------------------------------------------------------------------- a throwaway method


@dataclasses.dataclass(frozen=True)
class OneWeightSettings:
    # a field OLS declares too: two methods may share a setting's name
    episodes_per_weight: int = setting(250, "read only to show that two methods may share a field", positive=True)


@dataclasses.dataclass(frozen=True)
class OneWeightStatic:
    episodes_per_weight: int


class OneWeight(Method):
    """Learns one policy with S-QL at the uniform preference for the whole budget; every test
    preference starts from it (a method no paper proposes, defined here to test the seams)."""

    name = "one-weight"
    label = "One-Weight"
    doc = "S-QL at the uniform preference, reused everywhere"
    order = 50
    colour = "tab:purple"
    role = OTHER
    Settings = OneWeightSettings
    Static = OneWeightStatic
    Numbers = NoNumbers

    def train(self, key, env, clk, params, run, numbers):
        hp = numbers.sql
        w = jnp.full((env.n_objectives,), 1.0 / env.n_objectives, jnp.float32)
        q0 = sql.initial_q(env, run.q_kind, w, run.q_init, params)
        params, q, stats, _ = nonstationary.segment(env, clk, key, params, w, q0, hp, 0, run.n_episodes)
        return Trained(records=stats, held=q, params=params)

    def start(self, env, run, params, held, w):
        return held, jnp.int32(0)

    def summarize(self, train_records):
        return {"training_return": np.asarray(train_records.scalar_return).mean(axis=-1)}, {}


@pytest.fixture
def one_weight():
    methods.register(OneWeight())
    yield methods.get("one-weight")
    methods.unregister("one-weight")


# ----------------------------------------------------------------------------- the registry


def test_the_builtin_methods_in_table_order():
    assert methods.names()[:5] == ("ols", "tlo", "im-morl", "rm-morl", "null")
    assert methods.paper_methods() == ("ols", "tlo", "im-morl", "rm-morl")  # SPEC 8 has numbers for these
    assert [m.name for m in methods.with_role("baseline")] == ["ols", "tlo"]
    assert methods.get("im-morl").label == "IM-MORL" and methods.get("im-morl").predicts_rewards
    assert C.IMMORLConfig().method == methods.DEFAULT == "im-morl"


def test_an_unknown_name_is_refused_with_the_closest():
    with pytest.raises(ValueError, match=r"method='ol' is not known.*'ols'"):
        methods.get("ol")
    with pytest.raises(ValueError, match="null"):  # the allowed list names every method
        C.preset("default", method="moead")


def test_bad_registrations_are_refused():
    with pytest.raises(ValueError, match="already registered"):
        methods.register(type("Again", (OneWeight,), {"name": "ols"})())
    with pytest.raises(ValueError, match="instance of immorl_jax.methods.base.Method"):
        methods.register(object())

    class NoStart(Method):  # train without start: an abstract method left out
        name, label = "no-start", "No-Start"

        def train(self, key, env, clk, params, run, numbers):
            return None

    with pytest.raises(ValueError, match="NoStart cannot be registered.*start"):
        methods.register(NoStart)

    @dataclasses.dataclass(frozen=True)
    class Bogus:
        no_such_field: int = 1

    with pytest.raises(ValueError, match="no_such_field"):
        methods.register(type("B", (OneWeight,), {"name": "bogus", "Static": Bogus})())

    @dataclasses.dataclass(frozen=True)
    class Shared:
        alpha: float = 0.1

    with pytest.raises(ValueError, match="shared config fields"):
        methods.register(type("S", (OneWeight,), {"name": "shared", "Settings": Shared, "Static": Shared})())

    @dataclasses.dataclass(frozen=True)
    class NoHelp:
        episodes_per_weight: int = 10  # no setting(...): the CLI would have no help line for it

    with pytest.raises(ValueError, match=r"declare its settings \['episodes_per_weight'\] with immorl_jax.settings.setting"):
        methods.register(type("H", (OneWeight,), {"name": "no-help", "Settings": NoHelp})())
    assert not {"bogus", "shared", "no-help"} & set(methods.names())


THROWAWAY = OneWeight()  # what the fake entry point below loads


def test_outside_packages_register_through_the_entry_point_group(monkeypatch):
    ep = importlib.metadata.EntryPoint(name="one-weight", value="test_methods:THROWAWAY",
                                       group=methods.ENTRY_POINT_GROUP)
    broken = importlib.metadata.EntryPoint(name="broken", value="no_such_module_here:X",
                                           group=methods.ENTRY_POINT_GROUP)
    asked = []

    def entry_points(**kw):
        asked.append(kw.get("group"))
        return [ep, broken]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    try:
        with pytest.warns(RuntimeWarning, match="'broken'.*not loaded"):
            methods.load_entry_points()
        assert asked == [methods.ENTRY_POINT_GROUP]
        assert methods.get("one-weight") is THROWAWAY
        assert methods.names()[-1] == "one-weight"  # order 50: after the built-ins
    finally:
        methods.unregister("one-weight")


# ----------------------------------------------------------------------------- a new method end to end


def test_a_throwaway_method_runs_through_jobs_and_reaches_the_report(one_weight, tmp_path):
    from immorl_jax import report
    from immorl_jax.report import figures

    base = C.preset("default", **SMALL)
    job_list = [jobs.Job("dst", base.replace(method=m, condition=c), seeds=3, key=7)
                for m in ("one-weight", "tlo") for c in C.CONDITIONS]
    out = str(tmp_path)
    store.record_study(out, "paper", job_list, {})
    results = jobs.run(job_list, out, devices=1)
    mine = results[0]
    assert mine["method"] == "one-weight" and len(mine["metrics"]["training_return"]) == 3
    assert mine["records"]["test"]["source"] == [[0, 0, 0]] * 3  # every test preference from its one policy
    # Its training records are S-QL's: 200 episodes of the uniform preference.
    assert np.shape(mine["records"]["train"]["scalar_return"]) == (3, 200)
    np.testing.assert_allclose(mine["metrics"]["training_return"],
                               np.mean(mine["records"]["train"]["scalar_return"], axis=1), rtol=1e-6)
    assert set(os.listdir(store.runs_dir(out))) >= {f"dst-one-weight-stationary-{job_list[0].hash}.json"}

    drawn = {}
    real_save = figures._save

    def keep(fig, path):
        # tick labels, and the figure's one legend (figures._figure_legend) or a panel's
        drawn[os.path.basename(path)] = [t.get_text() for ax in fig.axes for t in ax.get_xticklabels()] + [
            t.get_text() for lg in fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
            for t in lg.get_texts()]
        return real_save(fig, path)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "_save", keep)
        text = open(report.render(out)).read()
    for table in ("Table 5", "Table 6", "Table 7", "Table 8"):
        block = text.split(table, 1)[1].split("###", 1)[0]
        assert "One-Weight (ours)" in block and "TLO (ours)" in block, table
    assert "One-Weight" in drawn["fig12_hypervolume_stationary.png"]  # a bar of its own
    assert "One-Weight" in drawn["fig11_per_preference_medians_stationary.png"]  # in the legend


# ----------------------------------------------------------------------------- null


def test_null_trains_nothing_and_meets_the_same_layouts():
    null = grid_conditions("dst", "null", key=7)["non-stationary"]
    tlo = grid_conditions("dst", "tlo", key=7)["non-stationary"]
    assert np.all(null.test.source == -1)  # a fresh table at every test preference
    # Training is 200 episodes: one move point (before episode 100), 3 of DST's 10 treasures.
    assert null.train.moved.shape == (3, 1) and np.all(null.train.moved == 3)
    # The test phase meets the layouts TLO met (same moves, same preferences): the moves
    # before its 3 preferences (episodes 200, 300, 400) move the same count, and the greedy
    # layouts are one stream of the run's key, so its preferences equal TLO's.
    np.testing.assert_array_equal(null.test.moved, tlo.test.moved)
    np.testing.assert_array_equal(null.test.preference, tlo.test.preference)


def test_advance_makes_the_moves_segment_makes():
    env, params = immorl_jax.make("dst")
    clk = nonstationary.clock(jax.random.key(3), 1.0, C.preset("default").static)
    w = jnp.array([0.5, 0.5])
    hp = sql.SQLHyperparams()
    with immorl_jax.host.rng_mode():
        by_segment = jax.jit(lambda p: nonstationary.segment(env, clk, jax.random.key(0), p, w, sql.zero_q(env), hp, 0, 300)[0])(params)
        by_advance, moved = jax.jit(lambda p: nonstationary.advance(env, clk, p, 0, 300))(params)
    np.testing.assert_array_equal(by_advance.obj_pos, by_segment.obj_pos)
    assert moved.tolist() == [3, 3]  # before episodes 100 and 200; 300 is past the stretch
    assert not np.array_equal(by_advance.obj_pos, params.obj_pos)


# ----------------------------------------------------------------------------- programs


def test_another_methods_field_does_not_retrace_a_method():
    traced = []
    real = program.run_method

    def counting(key, env_, params_, numbers, static):
        traced.append(static.method)
        return real(key, env_, params_, numbers, static)

    from immorl_jax import program_cache

    with pytest.MonkeyPatch.context() as mp, program_cache.retracing():  # traced here, not read from disk
        mp.setattr(program, "run_method", counting)
        program.clear_cache()
        a = both_conditions("dst", "null", key=7)
        # OLS's and IM-MORL's fields: the null program is not traced again, the numbers are equal
        b = both_conditions("dst", "null", key=7, coverage_set_size=5, warmup_proposals=3, tau=0.5)
        assert traced == ["null"]
        both_conditions("dst", "ols", key=7)
        both_conditions("dst", "ols", key=7, coverage_set_size=5)  # its own field
        assert traced == ["null", "ols", "ols"]
    program.clear_cache()
    jax.tree_util.tree_map(np.testing.assert_array_equal, a, b)


# ----------------------------------------------------------------------------- bounds from params


def test_a_changed_reward_moves_every_consumer_of_the_bounds():
    env, params = immorl_jax.make("sar")
    changed = params.replace(victim_reward=jnp.float32(10.0), fire_penalty=jnp.float32(-2.0))
    # By hand: 4 victims x 10 = 40 at best; a fire step at each of min(100, 60) = 60 steps at worst.
    lo, hi = (np.asarray(b) for b in env.objective_bounds(changed))
    np.testing.assert_array_equal(lo, [0.0, -120.0, -60.0])
    np.testing.assert_array_equal(hi, [40.0, 0.0, -1.0])
    w = jnp.array([0.5, 0.25, 0.25])
    # The optimistic initial Q: w . hi = 0.5 * 40 + 0 + 0.25 * -1.
    np.testing.assert_allclose(sql.initial_q(env, "scalar", w, "optimistic", changed)[0, 0], 19.75)
    # TLO's thresholds lo + w (hi - lo), objectives by weight: victim (0.5), fire, time.
    pref = tlo_learner.preference(w, env.objective_bounds(changed))
    np.testing.assert_allclose(pref.thresholds[:2], [0.5 * 40, -120 + 0.25 * 120])
    # The predictor's targets and the hypervolume's scaling, through a whole IM-MORL run.
    cfg = C.preset("default", method="im-morl", **SMALL)
    keys = jax.random.split(jax.random.key(0), 3)
    # 6 rows (the keys twice; rows are independent). This program is this test's own: the
    # suite's shared programs (test_experiment2.grid_conditions) are bundles of every method
    # on each env's own rewards, and this run needs changed ones.
    fn = program.program(env, cfg, devices=1)
    six = program.call_seeds(fn, env, jnp.concatenate([keys, keys]), changed, cfg)
    run = jax.tree_util.tree_map(lambda x: np.asarray(x)[:3], six)
    t = run.train
    w_lo, w_hi = t.preference @ lo, t.preference @ hi
    np.testing.assert_allclose(t.target, np.clip((t.scalar_return - w_lo) / (w_hi - w_lo), 0, 1), rtol=1e-5, atol=1e-6)
    job = jobs.Job("sar", cfg, seeds=3, key=0)
    result = jobs.summarize(job, env, changed, run, 0.0, 1)
    assert result["objective_bounds"] == [lo.tolist(), hi.tolist()]
    from immorl_jax import metrics

    want = [metrics.hypervolume(p, (lo, hi)) for p in np.asarray(run.test.vector_return, np.float64)]
    assert result["metrics"]["hypervolume"] == want
    canonical = [metrics.hypervolume(p, env.objective_bounds(params)) for p in np.asarray(run.test.vector_return, np.float64)]
    assert want != canonical  # the scaling did move


# ------------------------------------------------------------------ experience in environment steps
@pytest.mark.parametrize("method", ["ols", "tlo", "im-morl", "rm-morl", "null", "mpmoql-ols", "gpi-ls"])
def test_env_steps_match_dsts_time_objective(method):
    # On DST every step costs exactly -1 of the time objective (SPEC 2), so a rollout's steps are
    # minus its time return: the steps Method.env_steps reports must be minus the time returns the
    # records hold, episode count times mean (hand rule, independent of how the steps are summed).
    m = methods.get(method)
    run = C.preset("default", method=method, **SMALL).static
    for condition, out in grid_conditions("dst", method, key=7).items():
        rec = out.train
        steps = m.env_steps(run, rec)
        used = m.experience(run, rec)
        assert set(steps) == {"learning", "evaluation"}
        learning, evaluation = np.asarray(steps["learning"]), np.asarray(steps["evaluation"])
        # every episode takes 1 to max_steps (100) steps
        assert (learning >= used["learning"]).all() and (learning <= 100 * used["learning"]).all(), condition
        assert (evaluation >= used["evaluation"]).all() and (evaluation <= 100 * used["evaluation"]).all()
        if method in ("im-morl", "rm-morl"):  # each proposal: its episodes' mean vector return
            time = -np.asarray(rec.vector_return)[..., 0] * run.own.episodes_per_proposal
            np.testing.assert_allclose(learning, time.sum(axis=-1), rtol=1e-5)
        if method == "tlo":  # each preference's policy, measured by eval_episodes rollouts
            time = -np.asarray(rec.value)[..., 0] * run.eval_episodes
            np.testing.assert_allclose(evaluation, time.sum(axis=-1), rtol=1e-5)
        if method in ("ols", "mpmoql-ols", "gpi-ls"):  # the calls whose policy the set could keep
            kept = np.asarray(rec.active) | np.asarray(rec.refine) | np.asarray(rec.random)
            time = -np.asarray(rec.value)[..., 0] * run.eval_episodes * kept
            select = np.asarray(rec.select_steps).sum(axis=-1)  # GPI-LS's corners (0 otherwise)
            assert (select > 0).all() == (method == "gpi-ls")
            np.testing.assert_allclose(evaluation - select, time.sum(axis=-1), rtol=1e-5)
        if method == "null":
            assert (learning == 0).all() and (evaluation == 0).all()
