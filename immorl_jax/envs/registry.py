"""``make(name, **overrides) -> (env, params)``: the one way to build an environment."""

from __future__ import annotations

import inspect

from immorl_jax import validation
from immorl_jax.envs import dst, rg, sar

_BUILDERS = {"dst": dst.build, "rg": rg.build, "sar": sar.build}
ALIASES = {
    "deep-sea-treasure": "dst",
    "resource-gathering": "rg",
    "search-and-rescue": "sar",
}
ENV_NAMES = tuple(_BUILDERS)


def make(name: str, **overrides):
    """Builds an environment and its canonical params.

    Args:
        name: ``"dst"``, ``"rg"`` or ``"sar"`` (or ``"deep-sea-treasure"``,
            ``"resource-gathering"``, ``"search-and-rescue"``).
        **overrides: every env accepts ``max_steps`` (default 100) and ``layout``
            (``"canonical"`` or ``"random"``). DST also takes ``columns`` (10, or 11 for
            MO-Gymnasium's map) and ``values`` (``"concave"``, ``"convex"`` or 10 numbers); RG
            ``attack_ends_episode`` and ``attack_prob``; SAR ``death_min`` and ``death_max``.

    Returns:
        ``(env, params)``: the static env (hashable, safe as a ``jit`` static argument) and its
        params pytree (traced; ``vmap`` over stacked params to batch layouts).

    Raises:
        ValueError: an unknown name or override, or an override out of range.
    """
    key = ALIASES.get(name, name)
    validation.check_choice("env name", key, ENV_NAMES + tuple(ALIASES))
    builder = _BUILDERS[key]
    allowed = tuple(inspect.signature(builder).parameters)
    validation.check_known_keys(f"override for env {key!r}", overrides, allowed)
    return builder(**overrides)
