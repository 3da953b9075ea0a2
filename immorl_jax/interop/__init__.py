"""Our grid worlds for the Gymnasium / MO-Gymnasium ecosystem (no JAX needed by the caller).

- ``GridWorldEnv(env_name, seed=None, render_mode=None, params=None, **make_kwargs)``: one env as
  a ``gymnasium.Env`` with MO-Gymnasium's conventions (vector reward as float32 numpy, a
  ``reward_space``, ``reset(seed=...)``, ``terminated`` / ``truncated``, ``"ansi"`` and
  ``"rgb_array"`` renders), so MO-Gymnasium's wrappers and agents written for it run on it.
- ``GridWorldVectorEnv(env_name, num_envs, seed=None, params=None, **make_kwargs)``: N copies
  stepped by one ``jit(vmap(step))`` call with auto-reset, behind Gymnasium's vector API
  (numpy in, numpy out).
- Importing this module registers a Gymnasium id for every registered env (``env_ids()``:
  ``immorl/deep-sea-treasure-v0``, ``immorl/resource-gathering-v0``,
  ``immorl/search-rescue-v0``, and an outside env's ``EnvSpec.gym_id``), for
  ``gymnasium.make`` / ``mo_gymnasium.make`` and (vector) ``gymnasium.make_vec``;
  ``register_envs()`` adds those of envs registered later.

Needs the ``gym`` extra (``pip install "immorl_jax[gym]"``: gymnasium and mo-gymnasium).
"""

try:
    import gymnasium  # noqa: F401
except ImportError as e:  # pragma: no cover - depends on the install
    raise ImportError(
        "immorl_jax.interop needs gymnasium and mo-gymnasium: pip install \"immorl_jax[gym]\""
    ) from e

from immorl_jax.interop.gym_env import GridWorldEnv
from immorl_jax.interop.registration import ENV_IDS, env_ids, register_envs
from immorl_jax.interop.vector_env import GridWorldVectorEnv

register_envs()

__all__ = ["ENV_IDS", "GridWorldEnv", "GridWorldVectorEnv", "env_ids", "register_envs"]
