"""The numba twin of ``_reference_numpy.py``: the same env and S-QL functions, compiled with ``njit``.

Nothing is rewritten: ``_reference_numpy``'s env functions, agent loop and per-agent driver are
passed through ``numba.njit`` as they are, so the compiled code is the sequential numpy
reference, only faster. Two batch drivers run the agents:

- ``serial``: one agent after the other on one thread;
- ``parallel``: ``numba.prange`` over agents (``numba.get_num_threads()`` threads). Agents share
  nothing (each has its own Q-table, output rows and random stream) and each agent runs whole on
  one thread, so the result does not depend on how agents are spread over threads: it equals the
  serial driver's exactly (``tests/test_bench_references.py`` checks it).

Random stream: numba's own Mersenne Twister (``np.random`` inside jitted code), which keeps one
state per thread; each agent seeds its thread's state when it starts (``numba_stream``) and draws
only while it runs, which is what makes the parallel driver deterministic. The numbers differ
from the CPython reference's (a numpy PCG64 Generator), so the two learn from different draws;
given the same injected draws (``u_given``) they agree exactly.
"""

from __future__ import annotations

import time

import numba
import numpy as np

import _reference_numpy as ref


def numba_stream(seed):
    """Seeds the calling thread's numba RNG for one agent; the handle is unused."""
    np.random.seed(seed)
    return seed


def numba_draw(stream, n, k):
    return np.random.random((n, k))


_stream = numba.njit(numba_stream)
_draw = numba.njit(numba_draw)


class Compiled:
    """The jitted functions of one env: ``run_agent``, ``one_agent``, the two batch drivers."""

    def __init__(self, env_name: str):
        spec = ref.ENVS[env_name]
        self.spec = spec
        self.layout = spec.layout()
        step = numba.njit(spec.step)
        reset = numba.njit(spec.reset)
        loop = ref.make_agent_loop(
            step, reset, _stream, _draw, spec.n_state_vars, spec.n_objectives, spec.n_uniforms
        )
        self.run_agent = numba.njit(loop)
        self.one_agent = numba.njit(ref.make_one_agent(self.run_agent, spec.n_states))
        self.serial = _make_serial(self.one_agent)
        self.parallel = _make_parallel(self.one_agent)

    def run(self, driver: str, w, n_train: int, n_eval: int, seeds, hp: ref.Hyper = ref.Hyper()):
        """Runs a batch with ``driver`` ("serial" or "parallel"). Returns (lengths, returns)."""
        fn = self.serial if driver == "serial" else self.parallel
        w = np.ascontiguousarray(w, dtype=np.float64)
        seeds = np.ascontiguousarray(seeds, dtype=np.int64)
        lengths, returns = ref.new_records(w.shape[0], n_train + n_eval)
        u_none = np.zeros((0, self.spec.n_uniforms))
        fn(self.layout, w, n_train, n_eval, hp, seeds, u_none, lengths, returns)
        return lengths, returns

    def compile(self, driver: str) -> float:
        """JIT-compiles ``driver`` by running it on a tiny input (1 agent, 1 + 1 episodes).

        Returns the seconds it took, i.e. the compile time (the run itself is microseconds).
        """
        w = np.full((1, self.spec.n_objectives), 1.0 / self.spec.n_objectives)
        start = time.perf_counter()
        self.run(driver, w, 1, 1, np.zeros((1, 2), dtype=np.int64))
        return time.perf_counter() - start


def _make_serial(one_agent):
    @numba.njit
    def serial(lay, w, n_train, n_eval, hp, seeds, u_none, lengths, returns):
        for j in range(w.shape[0]):
            one_agent(lay, w[j], n_train, n_eval, hp, seeds[j], u_none, lengths[j], returns[j])

    return serial


def _make_parallel(one_agent):
    @numba.njit(parallel=True)
    def parallel(lay, w, n_train, n_eval, hp, seeds, u_none, lengths, returns):
        for j in numba.prange(w.shape[0]):
            one_agent(lay, w[j], n_train, n_eval, hp, seeds[j], u_none, lengths[j], returns[j])

    return parallel


_CACHE: dict = {}


def compiled(env_name: str) -> Compiled:
    """The (lazily built, cached) compiled reference of ``env_name``."""
    if env_name not in _CACHE:
        _CACHE[env_name] = Compiled(env_name)
    return _CACHE[env_name]
