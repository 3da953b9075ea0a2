"""The grid worlds of paper section 5.2 as pure JAX functions (SPEC section 2).

``make(name, **overrides) -> (env, params)``; see ``immorl_jax.envs.base`` for the API.
"""

from immorl_jax.envs.base import ACTION_NAMES, MOVES, N_ACTIONS, GridEnv
from immorl_jax.envs.dst import DeepSeaTreasure
from immorl_jax.envs.layouts import initial_layout, random_layout, reachable_cells, relocate
from immorl_jax.envs.registry import ENV_NAMES, make
from immorl_jax.envs.rg import ResourceGathering
from immorl_jax.envs.sar import SearchAndRescue

__all__ = [
    "ACTION_NAMES",
    "ENV_NAMES",
    "MOVES",
    "N_ACTIONS",
    "DeepSeaTreasure",
    "GridEnv",
    "ResourceGathering",
    "SearchAndRescue",
    "initial_layout",
    "make",
    "random_layout",
    "reachable_cells",
    "relocate",
]
