"""One run of Experiment 2 for any method: training, then the shared test phase (paper section
5.1.2; SPEC sections 6 and 7).

``run_method(key, env, params, numbers, static)`` is one seed, traced:

- ``"im-morl"`` / ``"rm-morl"``: the training run of ``experiments.training``; at test time the
  region bank bootstraps each test preference (explorer off) and keeps committing the policies
  S-QL learns from there (Algorithm 2 goes on).
- ``"ols"``: ``baselines.ols.train``; ``"tlo"``: ``baselines.tlo.train``. At test time each
  starts from its coverage set's policy with the highest ``w . value``; the set stays frozen.

Every method of run i draws its initial layout, its moves and its test preferences from the
same streams of the run's key (``envs.layouts.initial_layout`` from the key's first split, as
``training`` does; ``learners.nonstationary``; ``protocol``), so methods are compared on the
same worlds and the same questions.

``run_seeds`` is ``run_method`` for a batch of seeds in one compiled program, sharded over the
local devices; the condition is traced (``Numbers.nonstationary``), so one compilation per
(env, method, static config) serves both conditions.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Union

import chex
import jax
import jax.numpy as jnp

from immorl_jax import _platform, parallel, validation
from immorl_jax.baselines import coverage_set, ols, tlo
from immorl_jax.envs.base import GridEnv
from immorl_jax.envs.layouts import initial_layout
from immorl_jax.experiments import protocol, training
from immorl_jax.experiments.config import IMMORLConfig, Numbers, _Static
from immorl_jax.learners import nonstationary, sql
from immorl_jax.rfpb import bank as rfpb_bank


class MethodRun(NamedTuple):
    """What one run of a method leaves (a leading seed axis from ``run_seeds``)."""

    train: object  # ProposalRecords (IM/RM), OLSRecords or TLORecords
    test: protocol.TestRecords
    held: object  # at the end: the RegionBank (IM/RM) or the CoverageSet (OLS/TLO)


def _sql_hp(numbers: Numbers) -> sql.SQLHyperparams:
    return sql.SQLHyperparams(alpha=numbers.alpha, epsilon=numbers.epsilon, gamma=numbers.gamma)


def run_method(key: chex.PRNGKey, env: GridEnv, params, numbers: Numbers, static: _Static) -> MethodRun:
    """One seed of ``static.method``: train for ``n_episodes``, then the test phase."""
    hp = _sql_hp(numbers)
    clk = nonstationary.clock(key, numbers.nonstationary, static)
    if static.method in training.TRAINING_METHODS:
        state, train_rec = training._run(key, env, params, numbers, static)
        cfg = training.bank_config(env.n_objectives, static)

        def start(bank, w):
            return training.start_table(env, cfg, static, bank, w)

        def finish(bank, w, q, returns):
            beta = rfpb_bank.robustness(returns, jnp.ones_like(returns, bool), static.robustness)
            return rfpb_bank.commit(cfg, bank, w, q, beta)

        after, held = state.params, state.bank
    else:
        # The same layout stream as training._run (its key's first split).
        k_layout, _, _, k_method = jax.random.split(key, 4)
        layout = initial_layout(env, k_layout, params)
        if static.method == "ols":
            held, after, train_rec = ols.train(k_method, env, clk, layout, hp, static, numbers.ols_epsilon)
        else:
            held, after, train_rec = tlo.train(k_method, env, clk, layout, hp, static)

        kind = "vector" if static.method == "tlo" else static.q_kind

        def start(cs, w):
            q, slot = coverage_set.best(cs, w)
            return jnp.where(slot >= 0, q, sql.initial_q(env, kind, w, static.q_init)), slot

        def finish(cs, w, q, returns):
            return cs  # OLS and TLO do not revise their set at test time

    _, held, test_rec = protocol.test_phase(env, clk, key, after, held, start, finish, hp, static)
    return MethodRun(train=train_rec, test=test_rec, held=held)


def check(env: GridEnv, config: IMMORLConfig):
    """The checks ``run_seeds`` makes before compiling (errors name the field)."""
    training.check_env_config(env, config)
    m = env.n_objectives
    if config.method == "ols" and config.coverage_set_size < m:
        raise ValueError(
            f"coverage_set_size ({config.coverage_set_size}) must be at least the number of "
            f"objectives ({m} for {env.name!r}): OLS first solves the {m} one-hot weights"
        )
    if config.method == "ols" and config.n_episodes // config.episodes_per_weight < m:
        raise ValueError(
            f"n_episodes / episodes_per_weight = {config.n_episodes // config.episodes_per_weight} "
            f"solver calls, fewer than the {m} one-hot weights OLS must solve first; "
            "lower episodes_per_weight"
        )


@functools.partial(jax.jit, static_argnames=("env", "static"))
def _run_jit(key, env, params, numbers, static):
    return run_method(key, env, params, numbers, static)


def run(key: chex.PRNGKey, env: GridEnv, params, config: IMMORLConfig) -> MethodRun:
    """One seed of ``config.method`` (training then test), compiled once per (env, static config).

    The same numbers as that seed's row of ``run_seeds``; for a batch of seeds use
    ``run_seeds``, which is one program for all of them.
    """
    check(env, config)
    validation.check_key("key", key)
    env.check_params(params)
    with _platform.rng_mode():  # the same random streams as run_seeds
        return _run_jit(key, env, params, training._as_numbers(config), config.static)


# On several host devices, XLA:CPU (jax 0.10) hangs for good, every thread idle, on some of
# these programs past a batch size: SAR's OLS run with 10 or more rows per device, measured on
# this 2-core machine (8 rows ran; one device never hung). Larger batches on several devices
# run as calls of 8 rows per device instead, one compilation for all of them; rows are
# independent, so the numbers do not change.
MAX_ROWS_PER_DEVICE = 8


@functools.lru_cache(maxsize=None)
def _program(env: GridEnv, static: _Static, n_devices: int):
    def one(key, params, numbers):
        return run_method(key, env, params, numbers, static)

    return parallel.sharded_vmap(one, n_devices, MAX_ROWS_PER_DEVICE if n_devices > 1 else None)


def program(env: GridEnv, config: IMMORLConfig, devices: Union[str, int] = "all"):
    """The compiled batch program ``f(keys, params, numbers) -> MethodRun`` (leading seed axis)."""
    check(env, config)
    return _program(env, config.static, len(parallel.resolve_devices(devices)))


def run_seeds(keys, env: GridEnv, params, config: IMMORLConfig, devices: Union[str, int] = "all") -> MethodRun:
    """``run_method`` for every key of ``keys`` (typed, 1-D) in one compiled program."""
    fn = program(env, config, devices)
    env.check_params(params)  # one layout, shared by every seed
    return training.call_seeds(fn, keys, params, config)
