"""Preferences drawn uniformly from the simplex (paper Definition 2.3: weights >= 0 that sum to 1).

One draw shared by three layers, so it sits below all of them: the explorers' warm-up and
RM-MORL's proposals (paper sections 4.2 and 5.1.1; SPEC 5), the test preferences of the
protocol (section 5.1.2: "we sample ten user preferences uniformly"; SPEC 7) and TLO's
training preferences (SPEC 6).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from immorl_jax import validation


def uniform_preference(key: chex.PRNGKey, n_objectives: int) -> chex.Array:
    """(M,) float32 preference drawn uniformly from the simplex (Dirichlet(1, ..., 1)): the
    uniform draws of paper sections 4.2 and 5.1.2 (SPEC 5, 6 and 7).

    Normalised i.i.d. exponentials are Dirichlet(1) distributed, i.e. uniform on the simplex.
    """
    validation.check_key("key", key)
    validation.check_positive_int("n_objectives", n_objectives)
    e = jax.random.exponential(key, (n_objectives,))
    return e / jnp.sum(e)
