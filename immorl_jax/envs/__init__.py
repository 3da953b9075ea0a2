"""The grid worlds of paper section 5.2 as pure JAX functions (SPEC section 2), and their registry.

``make(name, **overrides) -> (env, params)``; ``names()`` lists the registered envs in the
paper's table order and ``register`` (or the ``immorl_jax.envs`` entry-point group) adds one:
see ``immorl_jax.envs.registry``. ``immorl_jax.envs.base`` has the env API and the hooks a new
env implements.
"""

from immorl_jax.envs.base import ACTION_NAMES, MOVES, N_ACTIONS, GridEnv
from immorl_jax.envs.dst import DeepSeaTreasure
from immorl_jax.envs.layouts import initial_layout, random_layout, reachable_cells, relocate
from immorl_jax.envs.registry import (
    DEFAULT,
    ENTRY_POINT_GROUP,
    EnvSpec,
    aliases,
    canonical,
    load_entry_points,
    make,
    names,
    register,
    spec,
    unregister,
)
from immorl_jax.envs.rg import ResourceGathering
from immorl_jax.envs.sar import SearchAndRescue


def __getattr__(attr):
    # ENV_NAMES (for callers that read a constant): ``names()`` when read, so it holds envs registered later.
    if attr == "ENV_NAMES":
        return names()
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")


__all__ = [
    "ACTION_NAMES",
    "DEFAULT",
    "ENTRY_POINT_GROUP",
    "ENV_NAMES",
    "MOVES",
    "N_ACTIONS",
    "DeepSeaTreasure",
    "EnvSpec",
    "GridEnv",
    "ResourceGathering",
    "SearchAndRescue",
    "aliases",
    "canonical",
    "initial_layout",
    "load_entry_points",
    "make",
    "names",
    "random_layout",
    "reachable_cells",
    "register",
    "relocate",
    "spec",
    "unregister",
]
