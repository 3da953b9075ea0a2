"""N copies of a grid world stepped by one ``jit(vmap(step))`` call, with Gymnasium's vector API.

Auto-reset follows Gymnasium's default (``AutoresetMode.NEXT_STEP``, as MO-Gymnasium's
``MOSyncVectorEnv``): a copy that terminated or truncated at one ``step`` is reset by the next,
which ignores that copy's action and returns its first observation with a zero reward.
Copy ``i`` after ``reset(seed=s)`` behaves exactly as ``GridWorldEnv`` after ``reset(seed=s + i)``
(Gymnasium's seeding of vector copies), reset by hand whenever an episode ends.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from immorl_jax import envs, validation
from immorl_jax.interop import draws, spaces
from immorl_jax.interop.gym_env import check_seed


class _Packer:
    """Packs a batch of (stream, env state, auto-reset flag) into one (N, W) int32 array and back.

    Every leaf of our env states is int32 or bool (and the streams uint32), so each becomes
    int32 columns exactly. One array in and one out per call instead of a dozen, since each
    array passed costs a dispatch of its own.
    """

    def __init__(self, state_template):
        leaves, self.treedef = jax.tree_util.tree_flatten(state_template)
        self.shapes = [tuple(x.shape) for x in leaves]
        self.dtypes = [x.dtype for x in leaves]
        self.sizes = [int(np.prod(sh)) for sh in self.shapes]

    def pack(self, stream, state, autoreset):
        n = stream.shape[0]
        cols = [jax.lax.bitcast_convert_type(stream, jnp.int32)]
        cols += [x.reshape(n, -1).astype(jnp.int32) for x in jax.tree_util.tree_leaves(state)]
        cols.append(autoreset[:, None].astype(jnp.int32))
        return jnp.concatenate(cols, axis=1)

    def unpack(self, packed):
        n = packed.shape[0]
        stream = jax.lax.bitcast_convert_type(packed[:, :2], jnp.uint32)
        leaves, i = [], 2
        for shape, dtype, size in zip(self.shapes, self.dtypes, self.sizes):
            leaves.append(packed[:, i:i + size].reshape((n,) + shape).astype(dtype))
            i += size
        return stream, jax.tree_util.tree_unflatten(self.treedef, leaves), packed[:, i] > 0


def _compiled(env, params):
    """The jitted batch reset and auto-resetting batch step of ``env`` on layout ``params``.

    At a few hundred copies a call costs mostly fixed overhead, so: a counter-based hash for
    the randomness (``interop.draws``), the layout a compile-time constant, the copies'
    streams, states and auto-reset flags kept on the device between calls as one packed int32
    array (``_Packer``), the lookup tables built once per adapter, and
    the outputs returned in one float32 array (observations are small integers, exact in
    float32).
    """
    packer = _Packer(jax.eval_shape(lambda: env.reset(jax.random.key(0), params)[1]))
    # The layout is fixed for the adapter's life: its lookup tables are built once, here,
    # and enter the compiled step as constants.
    tables = env.tables(params)

    def reset_one(stream):
        stream, u_reset, _ = draws.draw(stream, env)
        obs, state = env.reset_from_uniforms(u_reset, params)
        return stream, obs, state

    def step_one(stream, state, action, autoreset, tables):
        stream, u_reset, u_step = draws.draw(stream, env)
        # Both branches are cheap; a select keeps the batch in lock-step.
        obs_r, state_r = env.reset_from_uniforms(u_reset, params)
        obs_s, state_s, reward, terminated, truncated = env.step_from_uniforms(u_step, state, action, params, tables)
        pick = lambda a, b: jnp.where(autoreset, a, b)  # noqa: E731
        state = jax.tree_util.tree_map(pick, state_r, state_s)
        return stream, pick(obs_r, obs_s), state, pick(jnp.zeros_like(reward), reward), \
            pick(False, terminated), pick(False, truncated)

    def reset(streams):
        streams, obs, state = jax.vmap(reset_one)(streams)
        return packer.pack(streams, state, jnp.zeros(streams.shape[:1], bool)), obs

    def step(carry, actions):
        streams, state, autoreset = packer.unpack(carry)
        streams, obs, state, reward, term, trunc = jax.vmap(step_one, in_axes=(0, 0, 0, 0, None))(
            streams, state, actions, autoreset, tables
        )
        out = jnp.concatenate(
            [obs.astype(jnp.float32), reward, term[:, None].astype(jnp.float32), trunc[:, None].astype(jnp.float32)],
            axis=1,
        )
        return packer.pack(streams, state, term | trunc), out

    # The carry is consumed by each call: donating it lets XLA write the new one in place.
    return jax.jit(reset), jax.jit(step, donate_argnums=0)


class GridWorldVectorEnv(VectorEnv):
    """``num_envs`` copies of our ``env_name`` world (a registered env name,
    ``immorl_jax.envs.names()``, or an alias; default ``immorl_jax.envs.DEFAULT``), numpy in,
    numpy out."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, env_name: str = envs.DEFAULT, num_envs: int = 16, seed: Optional[int] = None, params=None,
                 **make_kwargs):
        self.num_envs = validation.check_positive_int("num_envs", num_envs)
        self.env, default_params = envs.make(env_name, **make_kwargs)
        draws.n_uniforms(self.env)  # an env needing more uniforms than a draw gives: refused now
        self.params = default_params if params is None else params
        self._reset_fn, self._step_fn = _compiled(self.env, self.params)
        self.single_observation_space = spaces.observation_space(self.env, self.params)
        self.single_action_space = spaces.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.reward_space = spaces.reward_space(self.env, self.params)
        self.objective_names = self.env.objective_names
        self._streams = self._seed_streams(0 if seed is None else check_seed(seed))
        self._carry = None  # the copies' streams, states and auto-reset flags, packed, on the device
        self._obs_len = self.single_observation_space.shape[0]

    def _seed_streams(self, seed: int):
        return jax.vmap(draws.seed_data)(jnp.arange(seed, seed + self.num_envs, dtype=jnp.uint32))

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            self._streams = self._seed_streams(check_seed(seed))
        elif self._carry is not None:
            # continue each copy's stream (the packed carry's first two columns)
            self._streams = jax.lax.bitcast_convert_type(self._carry[:, :2], jnp.uint32)
        self._carry, obs = self._reset_fn(self._streams)
        return np.asarray(obs, np.int32), {}

    def step(self, actions):
        if self._carry is None:
            raise RuntimeError("call reset() before step()")
        a = spaces.check_actions(actions, self.num_envs)
        self._carry, packed = self._step_fn(self._carry, a)
        packed = np.asarray(packed)
        k = self._obs_len
        obs = packed[:, :k].astype(np.int32)
        reward = np.ascontiguousarray(packed[:, k:-2])
        return obs, reward, packed[:, -2] > 0.5, packed[:, -1] > 0.5, {}
