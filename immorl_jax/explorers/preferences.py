"""Preferences on the simplex: the random explorer's proposals (RM-MORL, paper section 5.1.1)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from immorl_jax import validation


def uniform_preference(key: chex.PRNGKey, n_objectives: int) -> chex.Array:
    """(M,) float32 preference drawn uniformly from the simplex (Dirichlet(1, ..., 1)).

    Normalised i.i.d. exponentials are Dirichlet(1) distributed, i.e. uniform on the simplex.
    """
    validation.check_key("key", key)
    validation.check_positive_int("n_objectives", n_objectives)
    e = jax.random.exponential(key, (n_objectives,))
    return e / jnp.sum(e)
