"""One grid world as a ``gymnasium.Env`` with MO-Gymnasium's conventions."""

from __future__ import annotations

import functools
from typing import Optional

import gymnasium
import jax
import numpy as np

from immorl_jax import envs, validation
from immorl_jax.interop import draws, render, spaces


@functools.lru_cache(maxsize=None)
def _compiled(env):
    """The jitted reset and step of ``env`` (shared by every adapter of the same env)."""

    def reset(stream, params):
        stream, u_reset, _ = draws.draw(stream, env)
        obs, state = env.reset_from_uniforms(u_reset, params)
        return stream, obs, state

    def step(stream, state, action, params):
        stream, _, u_step = draws.draw(stream, env)
        obs, state, reward, terminated, truncated = env.step_from_uniforms(u_step, state, action, params)
        return stream, obs, state, reward, terminated, truncated

    return jax.jit(reset), jax.jit(step)


class GridWorldEnv(gymnasium.Env):
    """Our ``env_name`` world (a registered env name, ``immorl_jax.envs.names()``, or an alias;
    default ``immorl_jax.envs.DEFAULT``) as a Gymnasium env.

    ``step`` returns ``(obs, reward, terminated, truncated, info)`` with ``reward`` a float32
    numpy vector in the paper's objective order (``objective_names``), like MO-Gymnasium's envs.
    Randomness is a counter-based stream seeded by ``reset(seed=...)`` (or the constructor's
    ``seed``); every reset and step draws its uniforms from it (``interop.draws``) and hands
    them to ``env.reset_from_uniforms`` / ``env.step_from_uniforms``. ``params`` is the layout
    (default: ``make``'s canonical one).
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, env_name: str = envs.DEFAULT, seed: Optional[int] = None, render_mode: Optional[str] = None,
                 params=None, **make_kwargs):
        self.env, default_params = envs.make(env_name, **make_kwargs)
        draws.n_uniforms(self.env)  # an env needing more uniforms than a draw gives: refused now
        self.params = default_params if params is None else params
        if render_mode is not None:
            validation.check_choice("render_mode", render_mode, tuple(self.metadata["render_modes"]))
        self.render_mode = render_mode
        self.objective_names = self.env.objective_names
        self._reset_fn, self._step_fn = _compiled(self.env)
        self._stream = draws.seed_data(0 if seed is None else check_seed(seed))
        self.observation_space = spaces.observation_space(self.env, self.params)
        self.action_space = spaces.action_space()
        self.reward_space = spaces.reward_space(self.env, self.params)
        self.reward_dim = self.env.n_objectives
        self._state = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            self._stream = draws.seed_data(check_seed(seed))
        super().reset(seed=seed)  # seeds self.np_random (used by nothing here, kept for wrappers)
        self._stream, obs, self._state = self._reset_fn(self._stream, self.params)
        return np.asarray(obs, np.int32), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = spaces.check_action(action)
        self._stream, obs, self._state, reward, terminated, truncated = self._step_fn(
            self._stream, self._state, np.int32(a), self.params
        )
        return np.asarray(obs, np.int32), np.asarray(reward, np.float32), bool(terminated), bool(truncated), {}

    def render(self):
        if self.render_mode is None or self._state is None:
            return None
        fn = render.ansi if self.render_mode == "ansi" else render.rgb
        return fn(self.env, self.params, self._state.pos)


def check_seed(seed) -> int:
    """A Gymnasium ``reset(seed=...)`` seed as an int in [0, 2**31) (both adapters' rule)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31:
        raise ValueError(f"seed must be an integer in [0, 2**31), got {seed!r}")
    return int(seed)
