"""Gymnasium ids of our grid worlds, MO-Gymnasium style: one per registered env, its
``EnvSpec.gym_id`` (``immorl/<long name>-v0``; ``immorl_jax.envs.spec``)."""

from __future__ import annotations

from typing import Dict

import gymnasium

from immorl_jax import envs


def env_ids() -> Dict[str, str]:
    """Gymnasium id -> registered env name, for every env of the registry (in table order)."""
    return {envs.spec(name).gym_id: name for name in envs.names()}


# The ids when this module was imported; ``env_ids()`` has those of envs registered since.
ENV_IDS = env_ids()


def register_envs() -> None:
    """Registers every registered env's id (single env and ``make_vec``'s vector entry point)
    with Gymnasium; idempotent. Call it again after registering an env."""
    for env_id, name in env_ids().items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="immorl_jax.interop.gym_env:GridWorldEnv",
            vector_entry_point="immorl_jax.interop.vector_env:GridWorldVectorEnv",
            kwargs={"env_name": name},
            # Our envs truncate themselves at max_steps (100, as MO-Gymnasium's).
            max_episode_steps=None,
            # Gymnasium's passive checker warns on every vector reward (it expects a scalar);
            # MO-Gymnasium's make turns it off for the same reason. check_env passes (tested).
            disable_env_checker=True,
        )
