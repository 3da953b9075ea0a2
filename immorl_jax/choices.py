"""A config choice as a compiled run sees it: a traced index (SPEC 1: one compilation per
configuration's shapes).

Some of the config's named choices only pick between computations of the same shapes: a fresh
table's entries (``q_init``), how the test preferences are drawn, the returns Eq. 4 is measured
on, what OLS does with the budget its queue leaves. Those are *traced choices*: a program's key
(``experiments.config.RunStatic``) holds ``TRACED`` in their place, the run's numbers
(``RunNumbers.choices``) hold the index of the value in its allowed names, and inside the
program the run's static config carries that index (``RunStatic.traced``). So the settings of a
study that differ only in them run as one program, K settings x seeds rows, as a sweep over a
learning rate does. The code that acts on a choice asks ``is_(value, allowed, name)``: a Python
bool for a name (a direct call of a learner), a traced bool for an index; both branches are
computed and one is selected (``jnp.where``), which is exact.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp

TRACED = "traced"  # a traced choice's place in a program's static key


def index(value: str, allowed: Sequence[str]) -> float:
    """``value``'s index in ``allowed``, as the float32 number a run carries."""
    return float(tuple(allowed).index(value))


def is_(value, allowed: Sequence[str], name: str):
    """Whether the choice ``value`` (a name, or a traced index into ``allowed``) is ``name``."""
    if isinstance(value, str):
        if value == TRACED:  # a program's key, not a run's config: no answer would be right
            raise ValueError("a traced choice reached the code without its value: pass "
                             "static.traced(numbers.choices), as experiments.program.run_method does")
        return value == name
    return jnp.asarray(value) == index(name, allowed)


def where(flag, a, b):
    """``a`` where the traced ``flag`` holds, else ``b``, leaf by leaf (pytrees of one structure):
    the exact select a traced choice makes instead of a branch."""
    return jax.tree_util.tree_map(lambda x, y: jnp.where(flag, x, y), a, b)
