"""One run of any method as a compiled program: training, then the shared test phase (paper
section 5.1.2; SPEC sections 6 and 7).

``run_method(key, env, params, numbers, static)`` is one seed, traced: the registered method
``static.method`` (``immorl_jax.methods``) trains for ``n_episodes`` episodes
(``Method.train``), then ``experiments.protocol.test_phase`` holds each test preference, the
method picking its starting policy (``Method.start``) and revising what it holds
(``Method.finish``).

Every method of run i draws its initial layout, its moves and its test preferences from the
same streams of the run's key (``experiments.layouts.run_layouts`` from the key's first split, on the host;
``learners.nonstationary``; ``protocol``), so methods are compared on the same worlds and the
same questions.

``program`` is ``run_method`` for a batch of seeds in one compiled program, split over the
local cores (``immorl_jax.parallel``); the condition is traced (``RunNumbers.nonstationary``),
so one compilation per (env, static config) serves both conditions. ``run`` is one seed, ``run_seeds`` a batch; a
study of many configurations runs through ``experiments.jobs.run``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Union

import chex
import jax
import jax.numpy as jnp

from immorl_jax import host, methods, parallel, program_cache, validation
from immorl_jax.envs.base import GridEnv, check_inputs
from immorl_jax.experiments.layouts import run_layouts
from immorl_jax.experiments import protocol
from immorl_jax.experiments.config import IMMORLConfig, RunNumbers, RunStatic
from immorl_jax.learners import nonstationary, sql


class MethodRun(NamedTuple):
    """What one run of a method leaves (a leading seed axis from ``run_seeds``): its training and
    its test phase (SPEC 7)."""

    train: object  # the method's training records (ProposalRecords, OLSRecords, ...)
    test: protocol.TestRecords
    held: object  # what the method holds at the end (its bank, its coverage set, ...)


def run_method(key: chex.PRNGKey, env: GridEnv, params, numbers: RunNumbers, static: RunStatic) -> MethodRun:
    """One seed of ``static.method``: train for ``n_episodes``, then the test phase (SPEC 7; paper
    section 5.1.2)."""
    method = methods.get(static.method)
    static = static.traced(numbers.choices)  # the traced choices as their indices
    hp = numbers.sql
    # every move of the run (training and test phase) made once, up front: one copy of the
    # relocation in the program (learners.nonstationary.with_moves)
    horizon = static.n_episodes + static.test_preferences * static.test_episodes_per_preference
    clk = nonstationary.with_moves(env, nonstationary.clock(key, numbers.nonstationary, static), params, horizon)
    trained = method.train(key, env, clk, params, static, numbers)

    def start(held, w, params_now):
        return method.start(env, static, params_now, held, w)

    def finish(held, w, q, returns, params_now):
        return method.finish(env, static, params_now, held, w, q, returns)

    def acting(w, params_now):
        return method.acting(env, static, params_now, w)

    _, held, test_rec = protocol.test_phase(env, clk, key, trained.params, trained.held, start, finish, hp, static,
                                            acting)
    return MethodRun(train=trained.records, test=test_rec, held=held)


def run_layout(env: GridEnv, key: chex.PRNGKey, params):
    """One run's initial layout (``experiments.layouts.run_layouts`` for one key, typed or legacy)."""
    typed = key if jnp.issubdtype(jnp.asarray(key).dtype, jax.dtypes.prng_key) else jax.random.wrap_key_data(key)
    return jax.tree_util.tree_map(lambda x: x[0], run_layouts(env, typed[None], params))


def check_env_config(env: GridEnv, config: IMMORLConfig) -> None:
    """The checks every run makes before compiling: an env from ``make`` and its config agree."""
    check_inputs(env)
    if not isinstance(config, IMMORLConfig):
        raise ValueError(f"config must be an IMMORLConfig, got {type(config).__name__}")
    if env.layout != config.layout:
        raise ValueError(
            f"config.layout={config.layout!r} but the env was made with layout={env.layout!r}; "
            "build the env with immorl_jax.make(name, layout=config.layout)"
        )


def check(env: GridEnv, config: IMMORLConfig) -> None:
    """The checks ``run_seeds`` makes before compiling (errors name the field)."""
    check_env_config(env, config)
    sql.check_actions(env)
    config.method_object.check(env, config)


def traced_numbers(config: IMMORLConfig) -> RunNumbers:
    """``config.numbers`` as float32 arrays (Python floats would trace as weak types and
    compile apart from float32 arrays): SPEC 1's traced numbers."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), config.numbers)


@functools.partial(jax.jit, static_argnames=("env", "static"))
def _run_jit(key, env, params, numbers, static):
    return run_method(key, env, params, numbers, static)


def run(key: chex.PRNGKey, env: GridEnv, params, config: IMMORLConfig) -> MethodRun:
    """One seed of ``config.method`` (training then test), compiled once per (env, static config;
    SPEC 1).

    The same numbers as that seed's row of ``run_seeds``; for a batch of seeds use
    ``run_seeds``, which is one program for all of them.
    """
    check(env, config)
    validation.check_key("key", key)
    env.check_params(params)
    with host.rng_mode():  # the same random streams as run_seeds
        return _run_jit(key, env, run_layout(env, key, params), traced_numbers(config), config.static)


# On several host devices XLA:CPU can hang for good, every thread idle, on some of these
# programs past a batch size (docs/speed.md has the cases). So larger batches on several devices
# run as calls of at most 8 rows per slice, one compilation for all of them; rows are
# independent, so the numbers do not change.
MAX_ROWS_PER_DEVICE = 8

# The compiled programs a process keeps, most recently used first. XLA:CPU maps each
# executable's code into the process (on the order of a thousand memory maps a program), and
# Linux's default limit of 65,530 maps can end a long study part-way ("LLVM compilation error:
# Cannot allocate memory", then a segfault). A program
# evicted and needed again is traced again, and loaded from the persistent compile cache where
# one is set (the CLI's default).
PROGRAMS_KEPT = 8


# A program's slice of rows is padded up to a multiple of this many (the padding repeats a
# row and is dropped; rows are independent, so no number changes). So one compiled program
# serves 1 to 8 rows a device: 3 seeds or 5, one condition or both, a test of 3 seeds on 2
# devices and on 1; on several devices every call then has 8 rows a slice. The padding costs
# run time below 8 rows only, where compiling is most of a call's time.
ROW_MULTIPLE = MAX_ROWS_PER_DEVICE


def cache_key(name: str, env: GridEnv, statics) -> str | None:
    """The program cache's name (``immorl_jax.program_cache``) of a run program: ``name``, the
    env and the static configs; None when the env or a method is not ours (its code is not in
    the cache's source hash, so its programs are not kept)."""
    if not program_cache.cacheable(env, *(methods.get(st.method) for st in statics)):
        return None
    return f"experiments.{name}|{env!r}|{statics!r}"


def _sharded(fn, n_devices: int, name: str, env: GridEnv, statics) -> parallel.sharded:
    """``fn`` (one row) as a batch program on ``n_devices``, in calls of at most
    ``MAX_ROWS_PER_DEVICE`` rows per device on several, each slice padded to a multiple of
    ``ROW_MULTIPLE`` rows; kept in the program cache (``cache_key``)."""
    return parallel.sharded_vmap(fn, n_devices, MAX_ROWS_PER_DEVICE if n_devices > 1 else None, ROW_MULTIPLE,
                                 cache_key(name, env, statics))


@functools.lru_cache(maxsize=PROGRAMS_KEPT)
def _program(env: GridEnv, static: RunStatic, n_devices: int):
    def one(key, params, numbers):
        return run_method(key, env, params, numbers, static)

    return _sharded(one, n_devices, "program.run_method", env, (static,))


def program(env: GridEnv, config: IMMORLConfig, devices: Union[str, int] = "all"):
    """The compiled batch program ``f(keys, params, numbers) -> MethodRun`` (leading seed axis;
    SPEC 1: every seed of a configuration in one program).

    Every argument has a leading seed axis; ``numbers`` is a ``RunNumbers`` of (n,) arrays, so
    one compilation also serves a sweep over any traced number.
    """
    check(env, config)
    return _program(env, config.static, len(parallel.resolve_devices(devices)))


@functools.lru_cache(maxsize=PROGRAMS_KEPT)
def _bundle(env: GridEnv, statics: tuple, n_devices: int):
    def bundle(keys, params, numbers):
        return tuple(run_method(k, env, p, nb, st) for st, k, p, nb in zip(statics, keys, params, numbers))

    return _sharded(bundle, n_devices, "program.bundle", env, statics)


def bundle_program(env: GridEnv, configs, devices: Union[str, int] = "all"):
    """One compiled program that runs the batch programs of several configurations side by side:
    ``f(keys, params, numbers) -> (MethodRun, ...)``, each argument a tuple with one entry per
    config, every entry with the same number of rows.

    Each config's rows give the numbers of ``program(env, config)``: run i of every config is
    ``run_method`` on its own inputs. XLA compiles a kernel once per program, and the methods of
    an env share most of theirs (S-QL, the rollouts, the moves, the test phase), so the five
    methods of the paper's grid compile in about two thirds of their five programs' time
    (``benchmarks/README.md``): ``experiments.jobs.run`` runs the groups of an env this way.
    """
    configs = tuple(configs)
    if not configs:
        raise ValueError("configs must not be empty")
    for c in configs:
        check(env, c)
    return _bundle(env, tuple(c.static for c in configs), len(parallel.resolve_devices(devices)))


def clear_cache() -> None:
    """Forgets the compiled programs (a test that counts traces starts from none)."""
    _program.cache_clear()
    _bundle.cache_clear()


def call_seeds(fn, env: GridEnv, keys, params, config: IMMORLConfig):
    """Calls a batch program ``fn(keys, params, numbers)`` (a ``parallel.sharded``, which takes
    host arrays) with each run's initial layout (``experiments.layouts.run_layouts``: ``params``, or
    a random layout of the run's key) and ``config``'s traced numbers, one row per key."""
    validation.check_key("keys", keys, batch=True)
    n = keys.shape[0]
    # built on the host (on the device, each leaf's shape would compile a program)
    return fn(keys, run_layouts(env, keys, params), parallel.broadcast_host(traced_numbers(config), n))


def run_seeds(keys, env: GridEnv, params, config: IMMORLConfig, devices: Union[str, int] = "all") -> MethodRun:
    """``run_method`` for every key of ``keys`` (typed, 1-D) in one compiled program (SPEC 1)."""
    fn = program(env, config, devices)
    env.check_params(params)  # one base layout; random layouts are drawn from it per seed
    return call_seeds(fn, env, keys, params, config)
