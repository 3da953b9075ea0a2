"""The env registry (``immorl_jax.envs``): an env from outside the library, declared in the
``immorl_jax.envs`` entry-point group of a package made here in a temporary folder, runs through
``jobs.run``, the oracle and the report, with no file of ``immorl_jax`` touched.

- the outside env: a 1 x 4 corridor, start at column 1, two exits that end the episode and trade
  the objectives off (left, one step: ``[1, 0]``; right, two steps: ``[0, 2]``), with its
  ``dp_model``; its oracle value at ``w`` is ``max(w0, 2 w1)``, by hand;
- the registry's refusals: a taken name, alias or Gymnasium id, an unknown name (the allowed
  names and the closest in the error), a builder that builds another env;
- a broken entry point warns and is skipped;
- the report's env order and oracle labels come from the registry (an env a results folder
  holds but the registry does not know still renders, after the registered ones).
"""

import os
import sys

import jax
import numpy as np
import pytest

import immorl_jax
from immorl_jax import envs
from immorl_jax.envs import dst
from immorl_jax.experiments import config as C
from immorl_jax.experiments import jobs, store
from immorl_jax.report import tables

from outside_packages import write_plugin

# The outside package's one module: a GridEnv subclass, its builder and its EnvSpec.
CORRIDOR = '''
"""A toy env from outside immorl_jax: a 1 x 4 corridor with two exits."""

import dataclasses
from typing import ClassVar, Tuple

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax import envs
from immorl_jax.envs import dp
from immorl_jax.envs.base import N_ACTIONS, GridEnv


@struct.dataclass
class CorridorParams:
    obj_pos: chex.Array  # (2, 2) int32: the left exit, the right exit
    values: chex.Array  # (2, 2) float32: each exit's reward vector
    terrain: chex.Array  # (1, 4) bool, all False
    start: chex.Array  # (2,) int32


@struct.dataclass
class CorridorState:
    pos: chex.Array  # (2,) int32
    t: chex.Array  # () int32
    terminated: chex.Array  # () bool
    truncated: chex.Array  # () bool


@dataclasses.dataclass(frozen=True)
class Corridor(GridEnv):
    name: ClassVar[str] = "corridor"
    params_type: ClassVar[type] = CorridorParams
    objective_names: ClassVar[Tuple[str, ...]] = ("left", "right")
    goal_slots: ClassVar[Tuple[int, ...]] = (0, 1)
    stop_slots: ClassVar[Tuple[int, ...]] = (0, 1)

    @property
    def n_states(self):
        return self.n_cells

    def objective_bounds(self, params):
        return jnp.zeros((2,), jnp.float32), jnp.max(params.values, axis=0).astype(jnp.float32)

    def initial_state(self, u, params):
        return CorridorState(pos=params.start, t=jnp.int32(0), terminated=jnp.bool_(False),
                             truncated=jnp.bool_(False))

    def outcome(self, u, state, pos, slot, t, params):
        found = slot < 2
        reward = jnp.where(found, params.values[jnp.minimum(slot, 1)], 0.0).astype(jnp.float32)
        return state.replace(pos=pos), reward, found

    def obs(self, state):
        return state.pos

    def state_index(self, obs):
        return obs[0] * self.cols + obs[1]

    def dp_model(self, params):
        # deterministic: one outcome per move, from every cell, by the env's own step
        lead = (self.n_cells, N_ACTIONS, 1)
        _, start = self.reset_from_uniforms(jnp.zeros((1,)), params)
        cells = jnp.arange(self.n_cells, dtype=jnp.int32)
        pos = jnp.stack([cells // self.cols, cells % self.cols], axis=-1)
        states = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, lead + jnp.shape(x)), start)
        states = states.replace(pos=jnp.broadcast_to(pos[:, None, None, :], lead + (2,)))
        nxt, reward, ends = dp.step_outcomes(self, params, states, jnp.zeros(lead + (1,)),
                                             lambda s, new, obs: self.state_index(obs))
        return dp.DPModel(next_state=nxt, reward=reward, ends=ends, prob_class=jnp.zeros(lead, jnp.int32),
                          prob_table=jnp.ones((1, 1), dp.probability_dtype()),
                          start=self.state_index(self.obs(start)).astype(jnp.int32))


def build(*, max_steps: int = 100, layout: str = "canonical"):
    params = CorridorParams(
        obj_pos=jnp.asarray([[0, 0], [0, 3]], jnp.int32),
        values=jnp.asarray([[1.0, 0.0], [0.0, 2.0]], jnp.float32),
        terrain=jnp.zeros((1, 4), bool),
        start=jnp.asarray([0, 1], jnp.int32),
    )
    return Corridor(rows=1, cols=4, max_steps=max_steps, layout=layout), params


# between DST (20) and RG (30) in tables; Gymnasium id from the alias: immorl/toy-corridor-v0
SPEC = envs.EnvSpec(name="corridor", builder=build, aliases=("toy-corridor",), order=25)
'''


@pytest.fixture
def corridor(tmp_path_factory, monkeypatch):
    """The corridor package on ``sys.path`` and loaded through the entry-point group; removed
    again afterwards (registry, module, Gymnasium id)."""
    root = write_plugin(tmp_path_factory.mktemp("site"), "immorl_corridor",
                        f"[{envs.ENTRY_POINT_GROUP}]\ncorridor = immorl_corridor:SPEC\n",
                        {"immorl_corridor.py": CORRIDOR})
    monkeypatch.syspath_prepend(root)
    try:
        added = envs.load_entry_points()
        yield added
    finally:
        if "corridor" in envs.names():
            envs.unregister("corridor")
        sys.modules.pop("immorl_corridor", None)
        gymnasium = sys.modules.get("gymnasium")
        if gymnasium is not None:
            gymnasium.registry.pop("immorl/toy-corridor-v0", None)


def test_an_outside_env_registers_through_the_entry_point_group(corridor):
    assert corridor == ("corridor",)
    assert envs.names() == ("sar", "dst", "corridor", "rg")  # by order: 10, 20, 25, 30
    assert "corridor" in envs.ENV_NAMES and "corridor" in immorl_jax.envs.registry.ENV_NAMES
    s = envs.spec("toy-corridor")  # the alias
    assert s.name == "corridor" and s.aliases == ("toy-corridor",) and s.order == 25
    assert s.gym_id == "immorl/toy-corridor-v0"  # derived from the alias
    env, params = immorl_jax.make("toy-corridor", max_steps=7)
    assert env.name == "corridor" and env.max_steps == 7 and env.n_objectives == 2
    assert s.env_type is type(env) and s.oracle_exact and s.oracle_bound_reason == ""
    module = sys.modules["immorl_corridor"]
    assert not os.path.abspath(module.__file__).startswith(os.path.dirname(os.path.abspath(immorl_jax.__file__)))
    with pytest.raises(ValueError, match="override for env 'corridor'='columns' is not known"):
        envs.make("corridor", columns=3)
    # random layouts need no hook of their own: of the three free cells (columns 0, 2, 3) the
    # draws keep both exits reachable, so never both on columns 2 and 3
    env_r, params = immorl_jax.make("corridor", layout="random")
    keys = jax.random.split(jax.random.key(0), 64)
    drawn = np.asarray(jax.vmap(lambda k: envs.initial_layout(env_r, k, params).obj_pos)(keys))
    exits = {tuple(sorted(row[:, 1])) for row in drawn}
    assert exits == {(0, 2), (0, 3)}, exits
    # loading again adds nothing and warns of nothing: the same spec is already there
    assert envs.load_entry_points() == ("corridor",) and envs.names().count("corridor") == 1

    # the Gymnasium adapters take it by its id: right twice from column 1 is the right exit
    gymnasium = pytest.importorskip("gymnasium")
    from immorl_jax import interop

    assert interop.env_ids()["immorl/toy-corridor-v0"] == "corridor"
    assert interop.env_ids()["immorl/search-rescue-v0"] == "sar"
    interop.register_envs()
    g = gymnasium.make("immorl/toy-corridor-v0")
    obs, _ = g.reset(seed=0)
    assert obs.tolist() == [0, 1]
    _, r1, term1, _, _ = g.step(3)
    _, r2, term2, _, _ = g.step(3)
    assert r1.tolist() == [0.0, 0.0] and not term1 and r2.tolist() == [0.0, 2.0] and term2


def test_an_outside_env_runs_through_jobs_the_oracle_and_the_report(corridor, tmp_path):
    from immorl_jax import report

    cfg = C.preset("default", method="null", n_episodes=10, test_preferences=2, test_episodes_per_preference=5,
                   eval_episodes=2, layout="canonical")
    job_list = [jobs.Job("toy-corridor", cfg.replace(condition=c), seeds=2, key=3) for c in C.CONDITIONS]
    assert {j.env for j in job_list} == {"corridor"}  # the canonical name
    out = str(tmp_path)
    store.record_study(out, "paper", job_list, {})
    results = jobs.run(job_list, out, devices=1)
    for job, result in zip(job_list, results):
        assert result["env"] == "corridor" and result["objective_names"] == ["left", "right"]
        assert len(result["metrics"]["sum_of_medians"]) == 2
        # the oracle, by hand: the left exit gives w0 * 1, the right w1 * 2 (no time cost);
        # the non-stationary moves keep both exits reachable, so they change no optimum
        # (one exit moves to column 2, the only free cell, beside the start)
        w = np.asarray(result["test_preferences"], np.float64)
        best = np.maximum(w[..., 0], 2.0 * w[..., 1])
        for kind in ("zero_shot", "adaptation"):
            got = np.asarray(result["oracle"][kind], np.float64)
            assert got.shape == (2, 2)
            np.testing.assert_allclose(got, np.broadcast_to(best, got.shape), rtol=1e-6)  # w: float32
        assert f"corridor-null-{job.config.condition}-{job.hash}.json" in os.listdir(store.runs_dir(out))

    text = open(report.render(out)).read()
    for condition in C.CONDITIONS:
        assert f"| CORRIDOR | {condition} | null |" in text
        assert f"| CORRIDOR | {condition} | oracle |" in text  # an exact oracle: no "a bound"
    for table in ("Table 5", "Table 6", "Table 7", "Table 8"):
        assert "| CORRIDOR |" in text.split(table, 1)[1].split("###", 1)[0], table


# ----------------------------------------------------------------------------- refusals


def test_a_taken_name_alias_or_gym_id_is_refused():
    with pytest.raises(ValueError, match="env name 'dst' is already registered; pass replace=True"):
        envs.register("dst", dst.build)
    with pytest.raises(ValueError, match="'deep-sea-treasure' already names the env 'dst'"):
        envs.register("my-dst", dst.build, aliases=("deep-sea-treasure",))
    with pytest.raises(ValueError, match="'rg' already names the env 'rg'"):
        envs.register("my-dst", dst.build, aliases=("rg",))
    with pytest.raises(ValueError, match="Gymnasium id 'immorl/search-rescue-v0' is already the env 'sar'"):
        envs.register("my-dst", dst.build, gym_id="immorl/search-rescue-v0")
    with pytest.raises(ValueError, match="builder must be callable"):
        envs.register("my-dst", "dst.build")
    with pytest.raises(ValueError, match="env_class DeepSeaTreasure.name is 'dst'"):
        envs.register("my-dst", dst.build, env_class=dst.DeepSeaTreasure)
    assert "my-dst" not in envs.names() and envs.names() == ("sar", "dst", "rg")

    # a name of one's own: registering the same spec again is a no-op, another needs replace
    try:
        first = envs.register("my-dst", dst.build, aliases=("my-deep-sea",))
        assert envs.register("my-dst", dst.build, aliases=("my-deep-sea",)) == first
        assert first.gym_id == "immorl/my-deep-sea-v0" and first.order == envs.registry.DEFAULT_ORDER
        with pytest.raises(ValueError, match="'my-dst' is already registered"):
            envs.register("my-dst", lambda **kw: dst.build(**kw))
        envs.register("my-dst", dst.build, replace=True)  # its old alias goes with it
        assert "my-deep-sea" not in envs.aliases()
        # the builder builds DST, whose name is not the registered one: make refuses it
        with pytest.raises(ValueError, match="env 'my-dst' must return .* whose name is 'my-dst'; "
                                             "it returned an env called 'dst'"):
            envs.make("my-dst")
        assert envs.names()[-1] == "my-dst"  # order 100: after the paper's three
    finally:
        envs.unregister("my-dst")
    assert envs.names() == ("sar", "dst", "rg")


def test_an_unknown_env_name_lists_the_allowed_names_and_the_closest():
    for call in (lambda: envs.make("dsx"), lambda: envs.spec("dsx"), lambda: envs.unregister("dsx"),
                 lambda: jobs.Job("dsx", C.preset("default"))):
        with pytest.raises(ValueError) as err:
            call()
        message = str(err.value)
        assert "env name='dsx' is not known" in message and "did you mean 'dst'" in message
        assert "'sar', 'dst', 'rg'" in message
    with pytest.raises(ValueError, match="'search-and-rescue', 'deep-sea-treasure', 'resource-gathering'"):
        envs.make("deep-sea")


def test_a_broken_entry_point_warns_and_is_skipped(tmp_path, monkeypatch):
    root = write_plugin(tmp_path, "broken_plugin", f"""
        [{envs.ENTRY_POINT_GROUP}]
        missing = no_such_module_here:SPEC
        not-callable = broken_plugin_module:NOT_A_BUILDER
        taken = broken_plugin_module:TAKEN
        """, {"broken_plugin_module.py": "from immorl_jax.envs import dst, EnvSpec\n"
                                         "NOT_A_BUILDER = 3\n"
                                         "TAKEN = EnvSpec(name='dst', builder=dst.build)\n"})
    monkeypatch.syspath_prepend(root)
    try:
        with pytest.warns(RuntimeWarning) as caught:
            assert envs.load_entry_points() == ()
        messages = [str(w.message) for w in caught]
        assert len(messages) == 3, messages
        assert "env plugin 'missing' (no_such_module_here:SPEC) was not loaded" in messages[0]
        assert "'not-callable'" in messages[1] and "builder must be callable" in messages[1]
        assert "'taken'" in messages[2] and "'dst' is already registered" in messages[2]
        assert envs.names() == ("sar", "dst", "rg")
        assert envs.make("dst")[0].name == "dst"
    finally:
        sys.modules.pop("broken_plugin_module", None)


# ----------------------------------------------------------------------------- what the report reads


def test_the_report_reads_env_order_and_oracle_bounds_from_the_registry():
    assert envs.DEFAULT == "dst" and envs.DEFAULT in envs.names()
    assert tables.env_order({"zeta", "rg", "alpha", "sar"}) == ["sar", "rg", "alpha", "zeta"]
    assert not envs.spec("sar").oracle_exact and envs.spec("dst").oracle_exact and envs.spec("rg").oracle_exact
    assert tables.oracle_label("sar") == "oracle (a bound: it sees the step count)"
    assert tables.oracle_label("dst") == "oracle" and tables.oracle_label("rg") == "oracle"
    assert tables.oracle_label("an-env-of-old-results") == "oracle"  # not registered: no claim made
