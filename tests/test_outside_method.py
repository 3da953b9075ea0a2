"""A method from outside the package, with a setting of its own (SPEC 1: every default a named
config field; ``immorl_jax.methods``' entry-point group).

The plugin below is a real package written to a temporary folder: a module and a
``.dist-info`` whose ``entry_points.txt`` declares it in the ``immorl_jax.methods`` group. No file
of ``immorl_jax/`` knows it. Its one setting, ``focus``, is declared in its own ``Settings``;
the test checks that it reaches the config (defaults, checks, presets), ``jobs.run``, the CLI
(``--focus``, listed by ``run --method focus --help`` and not by another method's help) and the
report.

Expected values are by construction: with ``focus=0`` the plugin trains at w = (1, 0), so every
training episode's scalarized return is its time objective alone (DST's first objective).
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from immorl_jax import cli, methods
from immorl_jax.experiments import config as C
from immorl_jax.experiments import jobs, store

from outside_packages import write_plugin

PLUGIN = textwrap.dedent('''
    """An outside method: one S-QL policy, trained at one preference, starts every test preference."""

    import dataclasses

    import jax.numpy as jnp
    import numpy as np

    from immorl_jax.learners import nonstationary, sql
    from immorl_jax.methods.base import OTHER, Method, NoNumbers, Trained, run_streams
    from immorl_jax.settings import setting


    def _focus(value):
        if isinstance(value, bool) or not isinstance(value, int) or value < -1:
            raise ValueError(f"focus must be -1 or an objective's index, got {value!r}")
        return value


    @dataclasses.dataclass(frozen=True)
    class Settings:
        focus: int = setting(-1, "the objective its one policy maximises; -1: the uniform preference", check=_focus)


    @dataclasses.dataclass(frozen=True)
    class Static:
        focus: int


    class Focus(Method):
        name = "focus"
        label = "Focus"
        doc = "one S-QL policy at one preference, reused everywhere"
        order = 60
        Settings = Settings
        Static = Static
        Numbers = NoNumbers
        role = OTHER

        def check(self, env, config):
            if config.focus >= env.n_objectives:
                raise ValueError(f"focus ({config.focus}) must be below the env's {env.n_objectives} objectives")

        def train(self, key, env, clk, params, run, numbers):
            m = env.n_objectives
            w = (jnp.full((m,), 1.0 / m, jnp.float32) if run.own.focus < 0
                 else jnp.zeros((m,), jnp.float32).at[run.own.focus].set(1.0))
            layout, (k_sql, _, _) = run_streams(env, key, params)
            q0 = sql.initial_q(env, run.q_kind, w, run.q_init, layout)
            after, q, stats, _ = nonstationary.segment(env, clk, k_sql, layout, w, q0, numbers.sql, 0, run.n_episodes)
            return Trained(records=stats, held=q, params=after)

        def start(self, env, run, params, held, w):
            return held, jnp.int32(0)

        def summarize(self, train_records):
            return {"training_return": np.asarray(train_records.scalar_return).mean(axis=-1)}, {}
''')

BUDGET = dict(n_episodes=50, test_preferences=2, test_episodes_per_preference=10, eval_episodes=2,
              layout="canonical", q_init="zeros")


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """The plugin installed in a temporary folder on sys.path, registered through its entry point."""
    site = tmp_path / "site"
    site.mkdir()
    write_plugin(site, "focus_plugin", "[immorl_jax.methods]\nfocus = focus_plugin:Focus\n",
                 {"focus_plugin.py": PLUGIN})
    monkeypatch.syspath_prepend(str(site))
    assert "focus" in methods.load_entry_points()
    yield site
    methods.unregister("focus")
    sys.modules.pop("focus_plugin", None)


def test_its_setting_is_a_config_field_with_its_default_and_check(plugin):
    cfg = C.preset("quick", method="focus")
    assert cfg.focus == -1 and "focus" in cfg.used_fields() and "focus" in C.field_names()
    assert C.help_of("focus").startswith("the objective its one policy maximises")
    assert cfg.replace(focus=1).focus == 1
    with pytest.raises(ValueError, match="focus must be -1 or an objective's index"):
        cfg.replace(focus=-3)
    # it is the plugin's own: another method's run does not read it, and keeps it for a replace
    ols = C.preset("quick", method="ols", focus=1)
    assert "focus" not in ols.used_fields() and ols.replace(method="focus").focus == 1
    assert C.preset("quick", method="ols").static == ols.static


def test_it_runs_through_jobs_run_and_reaches_the_report(plugin, tmp_path):
    from immorl_jax import report

    out = str(tmp_path / "results")
    job_list = [jobs.Job("dst", C.preset("default", method=m, focus=0, **BUDGET), seeds=2, key=3)
                for m in ("focus", "null")]
    store.record_study(out, "paper", job_list, {})
    mine, null = jobs.run(job_list, out, devices=1)
    assert mine["method"] == "focus" and mine["config"]["focus"] == 0 and "focus" not in null["config"]
    # w = (1, 0): the scalarized return of every training episode is its time objective
    train = mine["records"]["train"]
    np.testing.assert_allclose(train["scalar_return"], np.asarray(train["vector_return"])[..., 0], rtol=1e-6)
    assert mine["records"]["test"]["source"] == [[0, 0]] * 2  # every test preference from its policy
    text = open(report.render(out, draw=False)).read()
    assert "Focus (ours)" in text.split("Table 5", 1)[1].split("###", 1)[0]


def test_the_cli_takes_its_setting(plugin, tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--method", "focus", "--help"])
    helped = capsys.readouterr().out
    assert "--focus" in helped and "focus's own settings" in helped and "--tau" not in helped
    with pytest.raises(SystemExit):
        cli.main(["run", "--method", "ols", "--help"])
    assert "--focus" not in capsys.readouterr().out

    out = str(tmp_path / "cli")
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in BUDGET.items()]
    rc = cli.main(["run", "--method", "focus", "--focus", "1", "--env", "dst", "--seeds", "2", "--key", "3",
                   "--devices", "1", "--quiet", "--no-compile-cache", "--out", out, *flags])
    assert rc == 0
    (path,) = [os.path.join(store.runs_dir(out), f) for f in os.listdir(store.runs_dir(out)) if f.endswith(".json")]
    saved = json.load(open(path))
    assert saved["method"] == "focus" and saved["config"]["focus"] == 1
    # an objective DST does not have: the plugin's own check, one line naming the option
    with pytest.raises(SystemExit) as info:
        cli.main(["run", "--method", "focus", "--focus", "2", "--env", "dst", "--quiet", *flags])
    assert info.value.code == 2 and "focus (2) must be below" in capsys.readouterr().err


def test_a_fresh_process_finds_it_through_the_entry_point(plugin):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin), os.environ.get("PYTHONPATH", "")])}
    helped = subprocess.run([sys.executable, "-m", "immorl_jax", "run", "--method", "focus", "--help"],
                            capture_output=True, text=True, env=env, timeout=300)
    assert helped.returncode == 0, helped.stderr
    assert "--focus" in helped.stdout
