"""Gymnasium spaces of our envs, and the checks on actions coming from numpy code."""

from __future__ import annotations

import jax
import numpy as np
from gymnasium import spaces

from immorl_jax.envs.base import N_ACTIONS, GridEnv


def observation_space(env: GridEnv, params) -> spaces.Box:
    """``[row, col, flags...]`` as int32: rows and cols of the grid, then 0/1 flags (RG's carried
    resources, SAR's rescued victims). The length is read from the env's shape-only reset."""
    obs_shape = jax.eval_shape(lambda: env.reset(jax.random.key(0), params)[0]).shape
    obs_len = obs_shape[0]
    high = np.array([env.rows - 1, env.cols - 1] + [1] * (obs_len - 2), np.int32)
    return spaces.Box(low=np.zeros(obs_len, np.int32), high=high, dtype=np.int32)


def reward_space(env: GridEnv, params) -> spaces.Box:
    """One entry per objective, within ``env.objective_bounds(params)`` (every step's reward lies
    in the bounds of its objective's episode return)."""
    lo, hi = (np.asarray(b, np.float32) for b in env.objective_bounds(params))
    return spaces.Box(low=lo, high=hi, dtype=np.float32)


def action_space() -> spaces.Discrete:
    return spaces.Discrete(N_ACTIONS)  # 0 up, 1 down, 2 left, 3 right (MO-Gymnasium's order)


def check_action(action) -> int:
    """One action as an int in 0..3, or a ``ValueError`` naming it."""
    a = np.asarray(action)
    if a.shape != () or not (np.issubdtype(a.dtype, np.integer) or a.dtype == bool):
        raise ValueError(f"action must be one integer in 0..{N_ACTIONS - 1}, got {action!r}")
    if not 0 <= int(a) < N_ACTIONS:
        raise ValueError(f"action must be in 0..{N_ACTIONS - 1} (0 up, 1 down, 2 left, 3 right), got {int(a)}")
    return int(a)


def check_actions(actions, n: int) -> np.ndarray:
    """``n`` actions as an int32 array, or a ``ValueError`` naming them."""
    a = np.asarray(actions)
    if a.shape != (n,) or a.dtype.kind not in "iu":
        raise ValueError(f"actions must be {n} integers (one per copy) in 0..{N_ACTIONS - 1}, got shape {a.shape} and dtype {a.dtype}")
    if a.min() < 0 or a.max() >= N_ACTIONS:
        raise ValueError(f"actions must lie in 0..{N_ACTIONS - 1}, got {a[(a < 0) | (a >= N_ACTIONS)][:5].tolist()}")
    return a if a.dtype == np.int32 else a.astype(np.int32)
