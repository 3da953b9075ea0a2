"""Tests of the training config and its presets (SPEC sections 5 and 7): defaults, eager
validation with errors that name the field, ``replace`` and the static/traced split.

Expected values are the SPEC's defaults and hand arithmetic (e.g. 2500 / 25 = 100 proposals).
"""

import dataclasses
import re

import immorl_jax  # noqa: F401

import jax
import jax.numpy as jnp
import pytest

from immorl_jax.experiments.config import PRESETS, IMMORLConfig, field_names, preset


def test_default_config_builds_with_spec_defaults():
    cfg = IMMORLConfig()
    assert cfg.method == "im-morl"
    assert cfg.n_episodes == 2500 and cfg.episodes_per_proposal == 25
    assert cfg.n_proposals == 100  # 2500 / 25, by hand
    assert cfg.warmup_proposals == 20
    # Table 3's DDPG numbers and Table 2's dropout (SPEC 5).
    assert (cfg.tau, cfg.explorer_gamma, cfg.actor_lr, cfg.critic_lr) == (0.001, 0.99, 1e-4, 1e-3)
    assert (cfg.ou_theta, cfg.ou_sigma) == (0.15, 0.2)
    assert cfg.predictor_dropout == 0.3 and cfg.predictor_lr == 1e-3 and cfg.predictor_loss == "bce"
    assert cfg.explorer_updates_per_proposal == 8
    assert preset() == cfg  # "default" is the plain defaults


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_builds(name):
    cfg = preset(name)
    assert isinstance(cfg, IMMORLConfig)
    for field, value in PRESETS[name].items():
        assert getattr(cfg, field) == value
    # some proposals come after the warm-up (one outside the budget comes before all of them)
    assert cfg.warmup_proposals < cfg.n_proposals or cfg.warmup_budget == "outside"


def test_paper_budget_preset_is_the_papers_literal_budget():
    cfg = preset("paper-budget")
    # Section 4.2: 200 warm-up samples "before the beginning of the training process", at most
    # 100 episodes each; Table 2's learning rate; then the 2,500 training episodes (5.1.1):
    # 25 proposals of 100 episodes after the warm-up.
    assert (cfg.warmup_proposals, cfg.warmup_budget, cfg.episodes_per_proposal) == (200, "outside", 100)
    assert cfg.predictor_lr == 0.09 and cfg.n_episodes == 2500 and cfg.n_proposals == 25
    assert cfg.ols_remainder == "refine" and cfg.robustness_returns == "raw"
    # inside the budget the same warm-up is refused, naming the way out
    with pytest.raises(ValueError, match="warmup_budget='outside'"):
        cfg.replace(warmup_budget="inside")


def test_paper_preset_values():
    cfg = preset("paper")
    # Paper: predictor lr 0.09, up to 100 episodes per proposal -> 2500 / 100 = 25 proposals,
    # warm-up a fifth of them = 5.
    assert cfg.predictor_lr == 0.09
    assert cfg.n_proposals == 25
    assert cfg.warmup_proposals == 5


def test_preset_overrides_apply():
    cfg = preset("paper", alpha=0.2)
    assert cfg.alpha == 0.2 and cfg.predictor_lr == 0.09


def _raises_naming(field, **kwargs):
    with pytest.raises(ValueError) as info:
        IMMORLConfig(**kwargs)
    assert re.search(rf"\b{re.escape(field)}\b", str(info.value)), str(info.value)


@pytest.mark.parametrize(
    "field, kwargs",
    [
        ("ou_sigma", dict(ou_sigma=None)),  # not a number: ValueError, not a TypeError from numpy
        ("alpha", dict(alpha="0.1")),  # a string is not silently accepted
        ("predictor_dropout", dict(predictor_dropout=None)),
        ("tau", dict(tau=float("nan"))),
        ("n_episodes", dict(n_episodes=-100)),
        ("n_episodes", dict(n_episodes=0)),
        ("n_episodes", dict(n_episodes=2500.0)),  # a float is not a count
        ("episodes_per_proposal", dict(episodes_per_proposal=0)),
        # 100 is not a multiple of 30
        ("episodes_per_proposal", dict(n_episodes=100, episodes_per_proposal=30)),
        # 100 / 25 = 4 proposals: a warm-up of 4 leaves none for the explorer
        ("warmup_proposals", dict(n_episodes=100, episodes_per_proposal=25, warmup_proposals=4)),
        ("warmup_proposals", dict(n_episodes=100, episodes_per_proposal=25, warmup_proposals=10)),
        ("warmup_proposals", dict(warmup_proposals=0)),
        ("robustness", dict(robustness="sharpe")),
        ("tau", dict(tau=0.0)),  # tau must lie in (0, 1]
        ("tau", dict(tau=1.5)),
        ("method", dict(method="dqn")),
        ("predictor_loss", dict(predictor_loss="huber")),
        ("predictor_dropout", dict(predictor_dropout=1.0)),
        ("predictor_dropout", dict(predictor_dropout=-0.1)),
        ("explorer_hidden", dict(explorer_hidden=())),
        ("explorer_hidden", dict(explorer_hidden=[64, 64])),  # a list is not hashable
        ("explorer_hidden", dict(explorer_hidden=(64, 0))),
        ("layout", dict(layout="shuffled")),
        ("q_kind", dict(q_kind="deep")),
        ("intrinsic_samples", dict(intrinsic_samples="new")),
        ("alpha", dict(alpha=1.5)),
        ("epsilon", dict(epsilon=-0.1)),
        ("actor_lr", dict(actor_lr=0.0)),
        ("ou_sigma", dict(ou_sigma=-0.2)),
        ("ou_sigma", dict(ou_sigma=float("inf"))),
        ("explorer_batch_size", dict(explorer_batch_size=0)),
    ],
)
def test_bad_values_raise_naming_the_field(field, kwargs):
    _raises_naming(field, **kwargs)


def test_boundary_values_are_accepted():
    # 100 / 25 = 4 proposals: a warm-up of 3 leaves one; tau = 1 is the closed end of (0, 1].
    cfg = IMMORLConfig(n_episodes=100, episodes_per_proposal=25, warmup_proposals=3, tau=1.0)
    assert cfg.n_proposals == 4
    IMMORLConfig(predictor_dropout=0.0, ou_sigma=0.0, explorer_hidden=(8,))


def test_replace_refuses_unknown_field():
    with pytest.raises(ValueError, match="unknown_field"):
        IMMORLConfig().replace(unknown_field=1)


def test_preset_refuses_unknown_field_and_name():
    with pytest.raises(ValueError, match="bogus"):
        preset("default", bogus=1)
    with pytest.raises(ValueError, match="nope"):
        preset("nope")


def test_replace_returns_new_config_and_validates():
    cfg = IMMORLConfig()
    new = cfg.replace(warmup_proposals=40, alpha=0.5)
    assert new is not cfg
    assert (new.warmup_proposals, new.alpha) == (40, 0.5)
    assert (cfg.warmup_proposals, cfg.alpha) == (20, 0.1)  # the original is unchanged
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.alpha = 0.3  # frozen
    # replace re-validates: 100 proposals, so a warm-up of 100 is refused.
    with pytest.raises(ValueError, match="warmup_proposals"):
        cfg.replace(warmup_proposals=100)


def test_field_names_are_the_shared_fields_and_every_methods_own():
    from immorl_jax import methods
    from immorl_jax.experiments.config import SharedSettings

    own = {f.name for m in methods.all_methods() for f in dataclasses.fields(m.Settings)}
    shared = {f.name for f in dataclasses.fields(SharedSettings)}
    assert set(field_names()) == {"method"} | shared | own and not shared & own
    # the built-in methods' 44 fields and the method: the namespace before settings moved
    # into the methods' modules had 44 names, TLO's tlo_test_rule (issue 28) is the 45th, the
    # peers (issue 30) add mpmoql_transfer and gpi_ls_corners (the rest of theirs are OLS's), and
    # IM-MORL's bank_start (GPI over the bank) is the 48th, the peers' own initial tables
    # (mpmoql_q_init) the 49th; the step budget and the epsilon schedule (issue 40: step_budget,
    # initial_epsilon, epsilon_decay_steps) make 52
    assert len(field_names()) == 52
    assert {"tlo_test_rule", "mpmoql_transfer", "gpi_ls_corners", "bank_start", "mpmoql_q_init",
            "step_budget", "initial_epsilon", "epsilon_decay_steps"} <= set(field_names())


def test_static_is_hashable_and_ignores_traced_numbers():
    a = IMMORLConfig()
    b = a.replace(alpha=0.5, tau=0.01, predictor_lr=0.05)  # traced numbers only
    assert hash(a.static) == hash(b.static)
    assert a.static == b.static
    c = a.replace(warmup_proposals=21)  # a static (loop-length) field
    assert a.static != c.static
    assert a.static != a.replace(explorer_hidden=(32,)).static
    assert a.static.own.warmup_proposals == 20 and a.static.n_episodes == 2500
    # numbers carry the traced part: the shared ones, and the method's own (IM-MORL's tau).
    assert a.numbers != b.numbers
    assert b.numbers.alpha == 0.5 and isinstance(b.numbers.own.tau, float)


def test_a_method_program_depends_on_its_own_fields_only():
    # coverage_set_size and tlo_preferences are OLS's and TLO's: they do not change IM-MORL's
    # program nor its results file; they change OLS's (resp. TLO's).
    im = IMMORLConfig()
    other = im.replace(coverage_set_size=5, tlo_preferences=5, episodes_per_weight=500, ols_epsilon=0.5)
    assert im.static == other.static and im.numbers == other.numbers
    assert "coverage_set_size" not in im.used_fields() and "tau" in im.used_fields()
    from immorl_jax.experiments.store import config_hash

    assert config_hash("dst", 3, 0, im) == config_hash("dst", 3, 0, other)
    ols = im.replace(method="ols")
    assert ols.static != ols.replace(coverage_set_size=5).static
    assert config_hash("dst", 3, 0, ols) != config_hash("dst", 3, 0, ols.replace(coverage_set_size=5))
    # ... and IM-MORL's fields do not reach OLS's program.
    assert ols.static == ols.replace(warmup_proposals=5, explorer_hidden=(8,)).static
    assert ols.numbers == ols.replace(tau=0.5).numbers


def test_static_as_jit_static_argument_compiles_once_per_shape():
    traces = []

    def f(x, static):
        traces.append(static)
        return x * static.own.warmup_proposals

    g = jax.jit(f, static_argnums=(1,))
    a = IMMORLConfig()
    assert float(g(jnp.float32(1.0), a.static)) == 20.0
    assert float(g(jnp.float32(1.0), a.replace(alpha=0.7).static)) == 20.0  # same compile
    assert len(traces) == 1
    assert float(g(jnp.float32(1.0), a.replace(warmup_proposals=5).static)) == 5.0
    assert len(traces) == 2
