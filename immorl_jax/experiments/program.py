"""One run of any method as a compiled program: training, then the shared test phase (paper
section 5.1.2; SPEC sections 6 and 7).

``run_method(key, env, params, numbers, static)`` is one seed, traced: the registered method
``static.method`` (``immorl_jax.methods``) trains for ``n_episodes`` episodes
(``Method.train``), then ``experiments.protocol.test_phase`` holds each test preference, the
method picking its starting policy (``Method.start``) and revising what it holds
(``Method.finish``).

Every method of run i draws its initial layout, its moves and its test preferences from the
same streams of the run's key (``envs.layouts.run_layouts`` from the key's first split, on the host;
``learners.nonstationary``; ``protocol``), so methods are compared on the same worlds and the
same questions.

``program`` is ``run_method`` for a batch of seeds in one compiled program, split over the
local cores (``immorl_jax.parallel``); the condition is traced (``RunNumbers.nonstationary``),
so one compilation per (env, static config) serves both conditions. ``run`` is one seed, ``run_seeds`` a batch; a
study of many configurations runs through ``experiments.jobs.run``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, NamedTuple, Optional, Union

import chex
import jax
import jax.numpy as jnp

from immorl_jax import host, methods, parallel, validation
from immorl_jax.envs.base import GridEnv, check_inputs
from immorl_jax.envs.layouts import run_layouts
from immorl_jax.experiments import protocol
from immorl_jax.experiments.config import TRACED_CHOICES, IMMORLConfig, RunNumbers, RunStatic
from immorl_jax.learners import nonstationary, sql
from immorl_jax.methods.base import NoNumbers


class MethodRun(NamedTuple):
    """What one run of a method leaves (a leading seed axis from ``run_seeds``): its training and
    its test phase (SPEC 7)."""

    train: object  # the method's training records (ProposalRecords, OLSRecords, ...)
    test: protocol.TestRecords
    held: object  # what the method holds at the end (its bank, its coverage set, ...)


def train_method(key: chex.PRNGKey, env: GridEnv, params, numbers: RunNumbers, static: RunStatic):
    """One seed of ``static.method``'s training, ``n_episodes`` episodes on the run's clock
    (``Method.train``; SPEC 7's training phase): a ``methods.base.Trained``."""
    method = methods.get(static.method)
    static = static.traced(numbers.choices)  # the traced choices as their indices
    clk = nonstationary.clock(key, numbers.nonstationary, static)
    return method.train(key, env, clk, params, static, numbers)


def test_method(key: chex.PRNGKey, env: GridEnv, params, held, numbers: RunNumbers, static: RunStatic):
    """One seed's test phase (SPEC 7; paper section 5.1.2) from what its training left (the
    layout ``params`` in force and what the method ``held``), played by ``static.own`` (a
    ``methods.base.TestPlay``; ``test_static``): ``(TestRecords, held at the end)``.

    It depends on the method only through the play, so every method with an equal play (and
    equal shapes of what it holds) runs this one compiled program. The run's clock is the
    training's, rebuilt from the same key."""
    static = static.traced(numbers.choices)
    play = static.own
    clk = nonstationary.clock(key, numbers.nonstationary, static)

    def start(held, w, params_now):
        return play.start(env, static, params_now, held, w)

    def finish(held, w, q, returns, params_now):
        return play.finish(env, static, params_now, held, w, q, returns)

    def acting(w, params_now):
        return play.acting(env, static, params_now, w)

    _, held, test_rec = protocol.test_phase(env, clk, key, params, held, start, finish, numbers.sql, static, acting)
    return test_rec, held


def run_method(key: chex.PRNGKey, env: GridEnv, params, numbers: RunNumbers, static: RunStatic) -> MethodRun:
    """One seed of ``static.method`` in one traced function: train for ``n_episodes``, then the
    test phase with the method's own ``start``, ``finish`` and ``acting`` (SPEC 7; paper section
    5.1.2). The program of a method without a ``TestPlay``; one with a play runs
    ``train_method`` and ``test_method`` as two programs."""
    method = methods.get(static.method)
    static = static.traced(numbers.choices)  # the traced choices as their indices
    hp = numbers.sql
    clk = nonstationary.clock(key, numbers.nonstationary, static)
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


def test_static(static: RunStatic) -> Optional[RunStatic]:
    """The static config of ``static``'s test program: the shared fields, the method's
    ``TestPlay`` as ``own`` and no method name, so methods with equal plays have equal keys
    (SPEC 1). None for a method without a play."""
    play = methods.get(static.method).test_play(static)
    if play is None:
        return None
    return dataclasses.replace(static, method="", own=play)


def test_numbers(numbers: RunNumbers, static: RunStatic) -> RunNumbers:
    """``numbers`` as the test program (``test_static(static)``) takes them: the shared numbers
    and the traced choices the shared fields and the play read; no method's own numbers, whose
    tree differs between methods (host arrays in, host arrays out: nothing is compiled)."""
    play_fields = {f.name for f in dataclasses.fields(static.own)}
    kept = {f: v for f, v in (numbers.choices or {}).items() if f in TRACED_CHOICES or f in play_fields}
    return numbers.replace(own=NoNumbers(), choices=kept)


def run_layout(env: GridEnv, key: chex.PRNGKey, params):
    """One run's initial layout (``envs.layouts.run_layouts`` for one key, typed or legacy)."""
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


@functools.partial(jax.jit, static_argnames=("env", "static"))
def _train_jit(key, env, params, numbers, static):
    return train_method(key, env, params, numbers, static)


@functools.partial(jax.jit, static_argnames=("env", "static"))
def _test_jit(key, env, params, held, numbers, static):
    return test_method(key, env, params, held, numbers, static)


def run(key: chex.PRNGKey, env: GridEnv, params, config: IMMORLConfig) -> MethodRun:
    """One seed of ``config.method`` (training then test), compiled once per (env, static config;
    SPEC 1): as ``run_seeds``, one program, or two (training, then the test phase its
    ``TestPlay`` shares with other methods).

    The same numbers as that seed's row of ``run_seeds``; for a batch of seeds use
    ``run_seeds``, which is one program for all of them.
    """
    check(env, config)
    validation.check_key("key", key)
    env.check_params(params)
    numbers = traced_numbers(config)
    tested = test_static(config.static)
    with host.rng_mode():  # the same random streams as run_seeds
        layout = run_layout(env, key, params)
        if tested is None:
            return _run_jit(key, env, layout, numbers, config.static)
        trained = _train_jit(key, env, layout, numbers, config.static)
        rec, held = _test_jit(key, env, trained.params, trained.held, test_numbers(numbers, tested), tested)
    return MethodRun(train=trained.records, test=rec, held=held)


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


class TwoPrograms:
    """A method's batch program as two compiled programs (SPEC 1): its training
    (``train_method``), then the test phase (``test_method``) that every method with an equal
    ``TestPlay`` shares. Called and prepared like the ``parallel.sharded`` of a one-program
    method: ``f(keys, params, numbers) -> MethodRun``."""

    def __init__(self, train: parallel.sharded, test: parallel.sharded, tested: RunStatic):
        self.train, self.test, self.tested = train, test, tested

    @property
    def compilations(self) -> int:
        """Programs compiled for this method: its training's and (shared) its test phase's."""
        return self.train.compilations + self.test.compilations

    def __call__(self, keys, params, numbers) -> MethodRun:
        trained = self.train(keys, params, numbers)
        rec, held = self.test(keys, trained.params, trained.held, test_numbers(numbers, self.tested))
        return MethodRun(train=trained.records, test=rec, held=held)

    def prepare(self, keys, params, numbers) -> Optional[Callable[[], None]]:
        """Both programs traced and lowered here, their compilation returned (None: both
        compiled, or being compiled, already): ``parallel.sharded.prepare``. The test program
        is lowered for the shapes the training's outputs will have."""
        steps = [self.train.prepare(keys, params, numbers)]
        trained = self.train.output_like(keys, params, numbers)
        steps.append(self.test.prepare(keys, trained.params, trained.held, test_numbers(numbers, self.tested)))
        steps = [s for s in steps if s is not None]
        if not steps:
            return None
        return lambda: [s() for s in steps]


def _sharded(fn, n_devices: int) -> parallel.sharded:
    return parallel.sharded_vmap(fn, n_devices, MAX_ROWS_PER_DEVICE if n_devices > 1 else None)


@functools.lru_cache(maxsize=PROGRAMS_KEPT)
def _test_program(env: GridEnv, tested: RunStatic, n_devices: int) -> parallel.sharded:
    def one(key, params, held, numbers):
        return test_method(key, env, params, held, numbers, tested)

    return _sharded(one, n_devices)


@functools.lru_cache(maxsize=PROGRAMS_KEPT)
def _program(env: GridEnv, static: RunStatic, n_devices: int):
    tested = test_static(static)
    if tested is None:
        def one(key, params, numbers):
            return run_method(key, env, params, numbers, static)

        return _sharded(one, n_devices)

    def train_one(key, params, numbers):
        return train_method(key, env, params, numbers, static)

    return TwoPrograms(_sharded(train_one, n_devices), _test_program(env, tested, n_devices), tested)


def program(env: GridEnv, config: IMMORLConfig, devices: Union[str, int] = "all"):
    """The compiled batch program ``f(keys, params, numbers) -> MethodRun`` (leading seed axis;
    SPEC 1: every seed of a configuration in one program; for a method with a ``TestPlay``,
    ``TwoPrograms``: its training's and the test phase it shares with other methods).

    Every argument has a leading seed axis; ``numbers`` is a ``RunNumbers`` of (n,) arrays, so
    one compilation also serves a sweep over any traced number.
    """
    check(env, config)
    return _program(env, config.static, len(parallel.resolve_devices(devices)))


def clear_cache() -> None:
    """Forgets the compiled programs (a test that counts traces starts from none)."""
    _program.cache_clear()
    _test_program.cache_clear()


def call_seeds(fn, env: GridEnv, keys, params, config: IMMORLConfig):
    """Calls a batch program ``fn(keys, params, numbers)`` (a ``parallel.sharded``, which takes
    host arrays) with each run's initial layout (``envs.layouts.run_layouts``: ``params``, or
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
