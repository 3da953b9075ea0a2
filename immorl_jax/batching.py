"""One function over several argument sets, as one ``vmap`` per group of alike ones.

A program that runs the same traced function for several members (a bundle's methods:
``experiments.program.run_methods``) would otherwise trace, lower and compile it once per
member. Members whose arguments have one structure, shapes and dtypes, and one static
argument, are stacked and run as one ``vmap``: one copy in the program however many there
are. Rows of a ``vmap`` are independent, so each member's numbers are those of its own call
(``tests/test_pinned_grid.py`` checks a bundle's bit for bit).
"""

from __future__ import annotations

from typing import Callable, Dict, Hashable, List, Sequence

import jax
import jax.numpy as jnp


def signature(tree) -> tuple:
    """A pytree's structure and its leaves' shapes and dtypes (what ``vmap`` needs to stack)."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((jnp.shape(x), jnp.asarray(x).dtype) for x in leaves)


def map_alike(fn: Callable, args: Sequence[tuple], statics: Sequence[Hashable]) -> List:
    """``[fn(statics[i], *args[i]) for i]``: the members with one ``static`` and one
    ``signature`` of their ``args`` as one ``vmap`` of ``fn`` over them (a group of one is a
    plain call). ``static`` is hashable and not batched."""
    if len(args) != len(statics):
        raise ValueError(f"args and statics must have one entry per member, got {len(args)} and {len(statics)}")
    groups: Dict[tuple, list] = {}
    for i, (a, s) in enumerate(zip(args, statics)):
        groups.setdefault((s, signature(a)), []).append(i)
    out: List = [None] * len(args)
    for (static, _), idx in groups.items():
        if len(idx) == 1:
            out[idx[0]] = fn(static, *args[idx[0]])
            continue
        stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *(args[i] for i in idx))
        both = jax.vmap(lambda *a: fn(static, *a))(*stacked)
        for j, i in enumerate(idx):
            out[i] = jax.tree_util.tree_map(lambda x: x[j], both)
    return out
