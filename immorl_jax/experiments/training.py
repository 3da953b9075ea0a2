"""The training run alone, without the test phase, for many seeds in one compiled program: the
IM-MORL / RM-MORL run of paper section 4 (Figure 8) behind Experiment 1's records, for a look
at what training does (the records of every proposal, the final bank, predictor and explorer).

The method itself lives in ``immorl_jax.methods.immorl`` (``training_run``); this module only
compiles it, for one seed (``run``) or a batch sharded over the local devices (``run_seeds``,
``program``). The training phase of ``experiments.program`` (train + test, what ``jobs.run``
runs) is the same computation: the same records (tests/test_jobs.py checks it).
"""

from __future__ import annotations

import functools
from typing import Optional, Tuple, Union

import chex
import jax

from immorl_jax import host, parallel, validation
from immorl_jax.envs.base import GridEnv
from immorl_jax.experiments.config import IMMORLConfig, RunStatic
from immorl_jax.experiments.program import (PROGRAMS_KEPT, cache_key, call_seeds, check_env_config, run_layout,
                                           traced_numbers)
from immorl_jax.methods.immorl import IMMORL, ProposalRecords, RunState, training_run

__all__ = ["ProposalRecords", "RunState", "program", "run", "run_seeds"]


def _check(env: GridEnv, config: IMMORLConfig) -> IMMORL:
    check_env_config(env, config)
    method = config.method_object
    if not isinstance(method, IMMORL):
        from immorl_jax import methods

        trained = ", ".join(m.name for m in methods.all_methods() if isinstance(m, IMMORL))
        raise ValueError(
            f"method={config.method!r}: this is the IM-MORL / RM-MORL training run "
            f"(methods {trained}); run the other methods through immorl_jax.experiments.jobs.run "
            "or experiments.program.run_seeds"
        )
    return method


def _one(key, env, params, numbers, static: RunStatic):
    from immorl_jax import methods

    return training_run(key, env, params, static.traced(numbers.choices), numbers, methods.get(static.method).intrinsic)


@functools.partial(jax.jit, static_argnames=("env", "static"))
def _run_jit(key, env, params, numbers, static):
    return _one(key, env, params, numbers, static)


def run(key: chex.PRNGKey, env: GridEnv, params, config: Optional[IMMORLConfig] = None):
    """One IM-MORL or RM-MORL training run (paper section 4, SPEC 5; one seed), compiled once
    per (env, static config).

    Args:
        key: the run's PRNG key (its layout, networks, proposals and S-QL all derive from it).
        env, params: from ``immorl_jax.make(name, layout=config.layout)``.
        config: the run's settings (default: ``IMMORLConfig()``); ``config.method`` picks
            IM-MORL or RM-MORL.

    Returns:
        ``(state, records)``: the final ``RunState`` (bank, predictor, explorer, ...) and the
        per-proposal ``ProposalRecords``.
    """
    config = IMMORLConfig() if config is None else config
    _check(env, config)
    validation.check_key("key", key)
    env.check_params(params)
    with host.rng_mode():  # the same random streams as run_seeds
        return _run_jit(key, env, run_layout(env, key, params), traced_numbers(config), config.static)


@functools.lru_cache(maxsize=PROGRAMS_KEPT)
def _program(env: GridEnv, static: RunStatic, n_devices: int):
    def one(key, params, numbers):
        return _one(key, env, params, numbers, static)

    return parallel.sharded_vmap(one, n_devices, cache_key=cache_key("training", env, (static,)))


def clear_cache() -> None:
    """Forgets the compiled training programs (the next call traces again)."""
    _program.cache_clear()


def program(env: GridEnv, config: IMMORLConfig, devices: Union[str, int] = "all"):
    """The compiled batch program ``f(keys, params, numbers)`` behind ``run_seeds`` (SPEC 1:
    every seed in one program).

    Every argument has a leading seed axis; ``numbers`` is a ``RunNumbers`` of (n,) arrays, so
    one compilation also serves a sweep over any traced number.
    """
    _check(env, config)
    return _program(env, config.static, len(parallel.resolve_devices(devices)))


def run_seeds(
    keys: Union[int, chex.PRNGKey],
    env: GridEnv,
    params,
    config: Optional[IMMORLConfig] = None,
    devices: Union[str, int] = "all",
) -> Tuple[RunState, ProposalRecords]:
    """``run`` for many seeds in one compiled program, sharded over ``devices`` (SPEC 1;
    Experiment 1's runs, paper section 5.1.1).

    Args:
        keys: (n,) typed PRNG keys, one per seed.
        env, params: from ``immorl_jax.make`` (one shared layout; with ``layout="random"`` each
            seed draws its own from its key).
        config: shared by every seed (default: ``IMMORLConfig()``).
        devices: ``"all"`` local devices or a count (results do not depend on it).

    Returns:
        ``(state, records)`` with a leading seed axis.
    """
    config = IMMORLConfig() if config is None else config
    fn = program(env, config, devices)
    env.check_params(params)  # one layout, shared by every seed
    return call_seeds(fn, env, keys, params, config)
