"""N copies of a grid world stepped by one ``jit(vmap(step))`` call, with Gymnasium's vector API.

Auto-reset follows Gymnasium's default (``AutoresetMode.NEXT_STEP``, as MO-Gymnasium's
``MOSyncVectorEnv``): a copy that terminated or truncated at one ``step`` is reset by the next,
which ignores that copy's action and returns its first observation with a zero reward.
Copy ``i`` after ``reset(seed=s)`` behaves exactly as ``GridWorldEnv`` after ``reset(seed=s + i)``
(Gymnasium's seeding of vector copies), reset by hand whenever an episode ends.
"""

from __future__ import annotations

import functools
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from immorl_jax import envs, validation
from immorl_jax.interop import spaces
from immorl_jax.interop.gym_env import _check_seed


@functools.lru_cache(maxsize=None)
def _compiled(env):
    """The jitted batch reset and auto-resetting batch step of ``env``."""

    def reset_one(key, params):
        key, k = jax.random.split(key)
        obs, state = env.reset(k, params)
        return key, obs, state

    def step_one(key, state, action, autoreset, params):
        key, k = jax.random.split(key)
        # Both branches are cheap lookups; a select keeps the batch in lock-step.
        obs_r, state_r = env.reset(k, params)
        obs_s, state_s, reward, terminated, truncated = env.step(k, state, action, params)
        pick = lambda a, b: jnp.where(autoreset, a, b)  # noqa: E731
        state = jax.tree_util.tree_map(pick, state_r, state_s)
        return (key, pick(obs_r, obs_s), state, pick(jnp.zeros_like(reward), reward),
                pick(False, terminated), pick(False, truncated))

    reset = jax.jit(jax.vmap(reset_one, in_axes=(0, None)))
    step = jax.jit(jax.vmap(step_one, in_axes=(0, 0, 0, 0, None)))
    return reset, step


class GridWorldVectorEnv(VectorEnv):
    """``num_envs`` copies of our ``env_name`` world (numpy in, numpy out)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, env_name: str = "dst", num_envs: int = 16, seed: Optional[int] = None, params=None,
                 **make_kwargs):
        self.num_envs = validation.check_positive_int("num_envs", num_envs)
        self.env, default_params = envs.make(env_name, **make_kwargs)
        self.params = default_params if params is None else params
        self._reset_fn, self._step_fn = _compiled(self.env)
        obs_len = int(np.asarray(self.env.reset(jax.random.key(0), self.params)[0]).shape[0])
        self.single_observation_space = spaces.observation_space(self.env, obs_len)
        self.single_action_space = spaces.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.reward_space = spaces.reward_space(self.env)
        self.objective_names = self.env.objective_names
        self._keys = self._seed_keys(0 if seed is None else _check_seed(seed))
        self._state = None
        self._autoreset = np.zeros(self.num_envs, bool)

    def _seed_keys(self, seed: int):
        return jax.vmap(jax.random.key)(jnp.arange(seed, seed + self.num_envs, dtype=jnp.uint32))

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            self._keys = self._seed_keys(_check_seed(seed))
        self._keys, obs, self._state = self._reset_fn(self._keys, self.params)
        self._autoreset = np.zeros(self.num_envs, bool)
        return np.asarray(obs, np.int32), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = spaces.check_actions(actions, self.num_envs)
        self._keys, obs, self._state, reward, terminated, truncated = self._step_fn(
            self._keys, self._state, a, self._autoreset, self.params
        )
        terminated, truncated = np.asarray(terminated), np.asarray(truncated)
        self._autoreset = terminated | truncated
        return np.asarray(obs, np.int32), np.asarray(reward, np.float32), terminated, truncated, {}
