"""Gymnasium ids of our grid worlds, MO-Gymnasium style."""

from __future__ import annotations

import gymnasium

ENV_IDS = {
    "immorl/deep-sea-treasure-v0": "dst",
    "immorl/resource-gathering-v0": "rg",
    "immorl/search-rescue-v0": "sar",
}


def register_envs() -> None:
    """Registers every id (single env and ``make_vec``'s vector entry point); idempotent."""
    for env_id, name in ENV_IDS.items():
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
