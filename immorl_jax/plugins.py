"""Outside packages' additions through entry-point groups (STYLE 9: the ecosystem's plugin
convention, as pytest plugins and Gymnasium's ``gymnasium.envs`` use it).

The method registry (group ``immorl_jax.methods``) and the env registry (``immorl_jax.envs``)
load their groups through ``load``: one rule for both, so a broken outside package never
breaks the library.
"""

from __future__ import annotations

import importlib.metadata
import warnings
from typing import Any, Callable, Tuple


def entry_points(group: str):
    """The installed entry points of ``group``."""
    try:
        return importlib.metadata.entry_points(group=group)
    except TypeError:  # Python < 3.10's entry_points() takes no group
        return importlib.metadata.entry_points().get(group, ())


def load(group: str, kind: str, register: Callable[[Any, Any], str]) -> Tuple[str, ...]:
    """Loads every entry point of ``group`` and hands it to ``register(entry_point, loaded)``,
    which registers it and returns the name it took.

    One that fails to load or to register is skipped with a ``RuntimeWarning`` naming it
    ("the ``kind`` plugin NAME (VALUE) was not loaded: why"). Returns the names added.
    """
    added = []
    for ep in entry_points(group):
        try:
            added.append(register(ep, ep.load()))
        except Exception as err:  # noqa: BLE001  (any error of a plugin: report it, go on)
            warnings.warn(f"immorl_jax: the {kind} plugin {ep.name!r} ({ep.value}) was not loaded: {err}",
                          RuntimeWarning, stacklevel=3)
    return tuple(added)
