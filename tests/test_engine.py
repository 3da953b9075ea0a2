"""The S-QL engine (``learners.engine``): segments whose settings are data, through one traced
loop, with the numbers of the inlined rollouts they replace.

Expected values come from the inlined rollouts (``make_rollout`` with a static episode count, in
the chunk loop segments ran before the engine), an independent path through the same step
function: the engine must reproduce them bit for bit, and a program must hold one copy of S-QL's
loop per place it runs S-QL.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax import host
from immorl_jax.experiments import config as C
from immorl_jax.experiments import program
from immorl_jax.learners import engine, loop, nonstationary, sql


def _setup(name="dst", seeds=3):
    env, params = immorl_jax.make(name)
    keys = jax.random.split(jax.random.key(7), seeds)
    w = jnp.tile(jnp.array([0.3, 0.7] if env.n_objectives == 2 else [0.2, 0.3, 0.5]), (seeds, 1))
    q = jnp.zeros((seeds,) + sql.zero_q(env).shape, jnp.float32)
    hp = sql.as_float32(sql.SQLHyperparams(alpha=0.2, epsilon=0.3, gamma=0.95))
    return env, params, keys, w, q, hp


def _same(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("episodes", [1, 3])
def test_a_counted_rollout_is_the_static_one_with_zero_rows_after(episodes):
    env, params, keys, w, q, hp = _setup()
    rows = 5
    with host.rng_mode():
        counted = sql.make_rollout(env, rows, counted=True)
        q_c, st_c = jax.jit(jax.vmap(lambda k, w_, q_: counted(k, params, w_, q_, hp, episodes)))(keys, w, q)
        static = sql.make_rollout(env, episodes)
        q_s, st_s = jax.jit(jax.vmap(lambda k, w_, q_: static(k, params, w_, q_, hp)))(keys, w, q)
    _same(q_c, q_s)
    _same(jax.tree_util.tree_map(lambda x: x[:, :episodes], st_c), st_s)
    # rows past the count: zeros, and not episodes
    assert not np.any(np.asarray(st_c.length)[:, episodes:])
    assert np.array_equal(np.asarray(st_c.finished), np.arange(rows)[None, :].repeat(3, 0) < episodes)


def test_a_segment_of_chunks_with_moves_is_the_inlined_chunk_loop():
    """Expected: the chunk loop every segment ran before the engine, written out here with the
    static rollout (``make_rollout(env, 20)``) and the move due before each chunk; the engine's
    segment and ``nonstationary.segment`` (which the engine now runs) must equal it."""
    env, params, keys, w, q, hp = _setup()
    n_episodes, every = 40, 20  # two chunks of 20, a move due before the second (run episode 120)
    static = C.preset("default", relocate_every=every).static
    run_keys = jax.random.split(jax.random.key(3), keys.shape[0])
    rollout = sql.make_rollout(env, every)

    def inlined(rk, k, w_, q_):
        clk = nonstationary.clock(rk, 1.0, static)

        def chunk(carry, i):
            p, q__, moved = carry
            p, n = nonstationary.move_if_due(env, clk, p, 100 + i * every)
            q__, stats = rollout(jax.random.fold_in(k, i), p, w_, q__, hp)
            return (p, q__, moved + n), stats

        (p, q__, moved), stats = jax.lax.scan(chunk, (params, q_, jnp.int32(0)), jnp.arange(2))
        return p, q__, jax.tree_util.tree_map(lambda x: x.reshape((n_episodes,) + x.shape[2:]), stats), moved

    def by_engine(rk, k, w_, q_):
        clk = nonstationary.clock(rk, 1.0, static)
        shape = engine.Shape(rows=every, chunks=n_episodes // every)
        seg = engine.Segment(key=k, params=params, w=w_, q=q_, hp=hp, first_episode=jnp.int32(100),
                             episodes=jnp.int32(every), chunks=jnp.int32(2), moves=jnp.bool_(True),
                             fold=jnp.bool_(True))
        ran = engine.run_segment(env, clk, shape, seg)
        return ran.params, ran.q, engine.rows_of(ran.stats, 2, every), ran.moved

    def by_segment(rk, k, w_, q_):
        clk = nonstationary.clock(rk, 1.0, static)
        return nonstationary.segment(env, clk, k, params, w_, q_, hp, 100, n_episodes)

    with host.rng_mode():
        want = jax.jit(jax.vmap(inlined))(run_keys, keys, w, q)
        got = jax.jit(jax.vmap(by_engine))(run_keys, keys, w, q)
        seg = jax.jit(jax.vmap(by_segment))(run_keys, keys, w, q)
    assert int(np.sum(want[3])) > 0  # the move happened
    _same(got, want)
    _same(seg, want)


def test_a_segment_that_may_not_move_keeps_its_layout():
    env, params, keys, w, q, hp = _setup()
    static = C.preset("default", relocate_every=10).static
    run_keys = jax.random.split(jax.random.key(3), keys.shape[0])

    def greedy(rk, k, w_, q_):
        clk = nonstationary.clock(rk, 1.0, static)
        seg = engine.Segment(key=k, params=params, w=w_, q=q_, hp=sql.greedy_hyperparams(hp),
                             first_episode=jnp.int32(100), episodes=jnp.int32(2), chunks=jnp.int32(1),
                             moves=jnp.bool_(False), fold=jnp.bool_(False))
        return engine.run_segment(env, clk, engine.Shape(rows=4, chunks=2), seg)

    with host.rng_mode():
        ran = jax.jit(jax.vmap(greedy))(run_keys, keys, w, q)
    assert not np.any(np.asarray(ran.moved))
    _same(ran.params.obj_pos, jnp.broadcast_to(params.obj_pos, ran.params.obj_pos.shape))
    _same(ran.q, q)  # greedy: no learning
    # one chunk of two episodes: every other row is empty
    assert np.all(np.asarray(ran.stats.length)[:, 0, :2] > 0) and not np.any(np.asarray(ran.stats.length)[:, 1:])
    assert not np.any(np.asarray(ran.stats.length)[:, 0, 2:])


def _loop_copies(jaxpr) -> int:
    """Copies of S-QL's step loop in a jaxpr (nested ones too): its ``BLOCK``-step scan, what
    XLA compiles once per copy."""
    n = 0
    for eqn in jaxpr.eqns:
        n += eqn.primitive.name == "scan" and eqn.params["length"] == loop.BLOCK
        for v in eqn.params.values():
            for sub in v if isinstance(v, (tuple, list)) else (v,):
                if isinstance(sub, jax.extend.core.ClosedJaxpr):
                    n += _loop_copies(sub.jaxpr)
                elif isinstance(sub, jax.extend.core.Jaxpr):
                    n += _loop_copies(sub)
    return n


@pytest.mark.parametrize("method", ["null", "ols", "tlo", "im-morl", "gpi-ls"])
def test_the_test_phase_adds_one_copy_of_the_loop(method):
    """The zero-shot, adaptation and adapted rollouts of every test preference are segments of
    one engine: a method's program holds its training's copies of the loop and one more (at
    commit 89fe7b6, three more: the null method's program held 3, GPI-LS's 6)."""
    import jax.extend  # noqa: F401  (jax.extend.core)
    from immorl_jax import methods

    env, params = immorl_jax.make("dst")
    config = C.preset("quick", method=method)
    numbers, static = program.traced_numbers(config), config.static
    keys = jax.random.split(jax.random.key(0), 2)

    def train(k, p):
        clk = nonstationary.clock(k, numbers.nonstationary, static)
        return methods.get(method).train(k, env, clk, p, static.traced(numbers.choices), numbers)

    with host.rng_mode():
        layouts = jax.vmap(lambda k: program.run_layout(env, k, params))(keys)
        whole = jax.make_jaxpr(jax.vmap(lambda k, p: program.run_method(k, env, p, numbers, static)))(keys, layouts)
        trained = jax.make_jaxpr(jax.vmap(train))(keys, layouts)
    assert _loop_copies(whole.jaxpr) == _loop_copies(trained.jaxpr) + 1
    if method == "null":
        assert _loop_copies(trained.jaxpr) == 0


def test_moves_made_up_front_are_the_moves_made_where_due():
    """``nonstationary.with_moves`` makes a run's moves once; ``move_if_due`` then reads them.
    Expected: the same run episode by episode on a clock without the table, each move made by
    the relocation where it falls due (the path every program took before)."""
    env, params, keys, _, _, _ = _setup(seeds=2)
    static = C.preset("default", relocate_every=10).static
    episodes = jnp.arange(0, 95, 5, dtype=jnp.int32)  # due points and others, below the horizon

    def walk(rk, flag, table):
        clk = nonstationary.clock(rk, flag, static)
        if table:
            clk = nonstationary.with_moves(env, clk, params, horizon=95)

        def one(p, e):
            p, n = nonstationary.move_if_due(env, clk, p, e)
            return p, (p.obj_pos, n)

        return jax.lax.scan(one, params, episodes)[1]

    for flag in (1.0, 0.0):
        with host.rng_mode():
            want = jax.jit(jax.vmap(lambda k: walk(k, flag, False)))(keys)
            got = jax.jit(jax.vmap(lambda k: walk(k, flag, True)))(keys)
        _same(got, want)
        assert int(np.sum(want[1])) == (2 * 9 * 3 if flag else 0)  # 9 moves of 3 DST treasures per run
